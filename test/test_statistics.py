"""The one summary helper (vsc_ros.core.statistics) against percentiles computed here by hand.

Hand rule (numpy's default, "linear"): sort the n values; percentile P sits at index h = P/100 (n - 1),
value x[floor h] + (h - floor h) (x[floor h + 1] - x[floor h]).

Run: ``cd <repo> && .venv/bin/python -m pytest test/test_statistics.py -q``
"""
from __future__ import annotations

import pytest

from vsc_ros.core.statistics import percentile_key, summary


def test_percentiles_of_four_values():
    # h(50) = 1.5 -> 2 + 0.5 (3 - 2) = 2.5; h(99) = 2.97 -> 3 + 0.97 (4 - 3) = 3.97
    got = summary([4.0, 1.0, 3.0, 2.0])
    assert list(got) == ["p50", "p99", "max"]
    assert got["p50"] == pytest.approx(2.5, abs=1e-12)
    assert got["p99"] == pytest.approx(3.97, abs=1e-12)
    assert got["max"] == 4.0


def test_min_mean_and_quantiles_of_five_values():
    # sorted 0, 10, 20, 30, 40: h(5) = 0.2 -> 2; h(50) = 2 -> 20; h(95) = 3.8 -> 38; mean 100 / 5 = 20
    got = summary([10, 0, 30, 20, 40], (5, 50, 95), mean=True, minimum=True)
    assert list(got) == ["mean", "min", "p05", "p50", "p95", "max"]
    assert got == pytest.approx({"mean": 20.0, "min": 0.0, "p05": 2.0, "p50": 20.0, "p95": 38.0, "max": 40.0},
                                abs=1e-12)


def test_suffix_and_unit():
    # microseconds 1000, 2000, 6000 reported in milliseconds: p50 = 2, h(99) = 1.98 -> 2 + 0.98 (6 - 2) = 5.92
    got = summary([1000.0, 2000.0, 6000.0], mean=True, suffix="_ms", unit=1e3)
    assert got == pytest.approx({"mean_ms": 3.0, "p50_ms": 2.0, "p99_ms": 5.92, "max_ms": 6.0}, abs=1e-12)


def test_no_values_gives_the_same_keys_without_numbers():
    assert summary([], (50, 99), mean=True, suffix="_us") == {"mean_us": None, "p50_us": None, "p99_us": None,
                                                              "max_us": None}
    assert summary([], (5, 95), minimum=True) == {"min": None, "p05": None, "p95": None, "max": None}


def test_percentile_names():
    assert [percentile_key(p) for p in (5, 50, 99, 99.9)] == ["p05", "p50", "p99", "p99.9"]


def test_duration_stats_keep_their_keys():
    """The diagnostics' step-duration statistics: mean_us, p50_us, p99_us, max_us; nothing when empty."""
    from vsc_ros.ros.diagnostics import DurationStats

    stats = DurationStats()
    assert stats.summary() == {}
    for value in (4.0, 1.0, 3.0, 2.0):
        stats.add(value)
    assert stats.summary() == pytest.approx({"mean_us": 2.5, "p50_us": 2.5, "p99_us": 3.97, "max_us": 4.0},
                                            abs=1e-12)
    assert stats.summary(window=2) == pytest.approx({"mean_us": 2.5, "p50_us": 2.5, "p99_us": 2.99,
                                                     "max_us": 3.0}, abs=1e-12)
