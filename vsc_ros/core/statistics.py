"""The one summary of a sample of numbers: mean, min, percentiles, max (numpy, ROS-free).

Used wherever vsc_ros reports a distribution: step durations in diagnostics, state-to-command latency,
ping-pong round trips, compute time read from a bag, Monte Carlo metric quantiles. Percentiles are
numpy's default (linear interpolation between order statistics).
"""
from __future__ import annotations

import numpy as np


def percentile_key(percentile: float) -> str:
    """``p05``, ``p50``, ``p99``, ``p99.9``: the name of a percentile (two digits at least)."""
    return f"p{percentile:02g}"


def summary_keys(percentiles=(50, 99), *, mean: bool = False, minimum: bool = False, suffix: str = "") -> list[str]:
    """The keys :func:`summary` returns, in its order: ``mean``, ``min``, the percentiles, ``max``."""
    keys = (["mean"] if mean else []) + (["min"] if minimum else []) + [percentile_key(p) for p in percentiles]
    return [key + suffix for key in keys + ["max"]]


def summary(values, percentiles=(50, 99), *, mean: bool = False, minimum: bool = False, suffix: str = "",
            unit: float = 1.0) -> dict:
    """``{"mean", "min", "p<P>" for each of percentiles, "max"}`` of ``values`` (mean and min when asked),
    each key followed by ``suffix`` (``"_us"``: ``p50_us``) and each statistic divided by ``unit`` (1e3:
    microseconds reported as milliseconds). Empty ``values``: the same keys, each ``None``."""
    keys = summary_keys(percentiles, mean=mean, minimum=minimum, suffix=suffix)
    data = np.asarray(values, dtype=float).ravel()
    if not data.size:
        return dict.fromkeys(keys)
    stats = ([data.mean()] if mean else []) + ([data.min()] if minimum else [])
    stats += list(np.percentile(data, percentiles)) if len(percentiles) else []
    stats.append(data.max())
    return {key: float(value) / unit for key, value in zip(keys, stats)}
