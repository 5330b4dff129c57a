"""Paper 003's conditions over the PUMA 560 box of the Monte Carlo (m3 ~ U(1,3) x, k3^2 ~ U(1,6) x) against the
issue's independent check (own numpy model): (23a) sups 301.1 / 240.4 / 413.0, (23b) 1.92 / 0.28 / 0.10 with
the Christoffel Coriolis matrix, (23c) failing for phi = -1 (|g_i| >= 220 / 237 / 660 at the start of the
step); each number says which condition it bounds."""
import functools

import pytest

from vsc_ros import scenarios
from vsc_ros.studies import design


@functools.lru_cache(maxsize=None)
def _report(phi_from):
    return design.design(scenarios.load("ivsc_puma560"), (), samples=0, phi_from=phi_from)


def test_conditions_23a_23b_23c_are_the_issues():
    report = _report("23c")
    gains = report["conditions"]["gains"]
    assert gains["ivsc.position_gain"]["bound"] == pytest.approx([301.1, 240.4, 413.0], rel=0.01)
    # (23b): the issue's states are not said; on the design's (reference path + tube) joint 1 is 1.6 % off,
    # joints 2 and 3 4 % and 7 % (0.2695, 0.1066 against 0.28, 0.10: two printed digits)
    assert gains["ivsc.velocity_gain"]["bound"] == pytest.approx([1.92, 0.28, 0.10], rel=0.07)
    printed = gains["ivsc.constant_gain"]["condition_23c"]
    assert all(b >= g for b, g in zip(printed["bound"], (220, 237, 660)))
    assert not any(printed["satisfied"])                       # phi = -1 does not satisfy (23c)


def test_phi_from_23c_is_proposed_and_labelled_the_theorems():
    report = _report("23c")
    constant = report["conditions"]["gains"]["ivsc.constant_gain"]
    assert constant["proposed"] == constant["condition_23c"]["proposed"]
    rows = [r for r in report["sources"] if r["gain"] == "ivsc.constant_gain"]
    used = [r for r in rows if r["proposal_source"]]
    assert {r["condition"] for r in used} == {"(23c)"} and {r["basis"] for r in used} == {"theorem"}
    assert {r["condition"] for r in rows if not r["proposal_source"]} == {"(8)"}
    # |phi| = margin x the bound at the proposed gains (the fixed point of (23c) with g_i holding phi)
    for r in used:
        assert r["proposed_over_bound"] == pytest.approx(1.2, rel=1e-6)
    # the sampled loop cannot hold these gains at delta_1 = 0.1: the proposal widens delta_1
    assert all(v == "cannot hold" for v in report["sampled_loop"]["proposed_verdict"])
    assert report["layer"]["name"] == "ivsc.delta_constant"
    assert all(p > 0.1 for p in report["layer"]["proposed"])
