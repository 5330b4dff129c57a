"""Gain design: every number says which condition it bounds and on what basis (issue 32), against the
independently checked figures of the issue (own numpy model of paper 000's Appendix)."""
import functools

import pytest

from vsc_ros import scenarios
from vsc_ros.studies import design

FEASIBLE_BOX = ("mass_scale[2]=uniform(1,3)", "gyration_scale[2]=uniform(1,1.03)")


@functools.lru_cache(maxsize=None)
def _feasible_report():
    return design.design(scenarios.load("tvsc_two_link"), FEASIBLE_BOX, samples=8)


def test_condition_13_bound_is_the_issues_and_the_proposal_says_it_is_15():
    report = _feasible_report()
    rows = {(r["joint"], r["condition"]): r for r in report["sources"]}
    # the issue's check: on m2 ~ U(1,3) x, k2^2 ~ U(1,1.03) x the (13) bound is 2526 / 3061 (epsilon 0.0068)
    assert rows["joint1", "(13)"]["bound"] == pytest.approx(2526, rel=0.01)
    assert rows["joint2", "(13)"]["bound"] == pytest.approx(3061, rel=0.01)
    assert report["conditions"]["epsilon"] == pytest.approx(0.0068, rel=0.01)
    assert rows["joint1", "(13)"]["basis"] == "theorem" and not rows["joint1", "(13)"]["proposal_source"]
    # the proposal 46.1 / 128.2 is the per-joint bound (15) x 1.2, and says so
    for joint, proposed in (("joint1", 46.1), ("joint2", 128.2)):
        row = rows[joint, "(15)"]
        assert row["proposal_source"] and row["basis"] == "proof"
        assert row["proposed"] == pytest.approx(proposed, rel=0.005)
        assert row["proposed_over_bound"] == pytest.approx(1.2, rel=1e-9)
    # beta = 45 meets (15) on joint 1 only, and is 1.8 % of (13)'s bound there
    assert rows["joint1", "(15)"]["satisfied"] and not rows["joint2", "(15)"]["satisfied"]
    assert rows["joint1", "(13)"]["current_over_bound"] == pytest.approx(45 / 2526, rel=0.01)
    text = design.format_report(report)
    assert "(15)*" in text and "theorem" in text and "heuristic" in text
