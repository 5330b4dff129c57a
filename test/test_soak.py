"""A short soak (``vsc-ros bench soak``): the full realtime graph for 20 s, recorded into a split bag.

Real node processes over DDS on loopback; the bag read back (every split file) for the counts. The
10-minute figure of docs/measurements/README.md is measured by hand (``vsc-ros bench soak --duration 600``).
"""
import json

import pytest

from vsc_ros.cli import main as cli
from vsc_ros.bench.soak import format_soak, soak

pytestmark = pytest.mark.ros   # the full realtime graph (vsc-ros bench soak)

NODES = {"plant_sim", "trajectory_publisher", "tvsc_controller", "mcap_recorder"}
#: this test's own bound on a node's RSS growth over its 20 s: the acceptance for a whole 10-minute run
#: at 1 kHz (docs/measurements/README.md, 2026-12-14: every node within 10 MB over 600 s; measured 0.15-4.9 MB). A
#: node that grows in 20 s by what a clean one may grow in 10 minutes leaks; a leak at the acceptance's
#: rate (1/30 of it in 20 s) is below RSS noise here: that is the 600 s bench, `vsc-ros bench soak`
RSS_GROWTH_BOUND_MB = 10.0


@pytest.fixture(autouse=True)
def _ros_env(monkeypatch):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")   # AMENT_PREFIX_PATH: conftest.py


def test_short_soak_loses_nothing_and_splits_the_bag(tmp_path, capsys):
    report = soak(20.0, out=str(tmp_path / "bag"), max_bag_duration=5.0, domain_id=211)
    print("\n" + format_soak(report))
    json.dumps(report)   # the --json form
    assert set(report["nodes"]) == NODES
    for name, node in report["nodes"].items():
        assert 10 < node["rss_start_mb"] < 1000 and 10 < node["rss_end_mb"] < 1000, (name, node)
        assert node["rss_end_mb"] - node["rss_start_mb"] <= RSS_GROWTH_BOUND_MB, (name, node)
    assert report["steps"] == 20000
    # every period fresh, stale or skipped (vsc_ros.ros.health.period_counts)
    assert report["fresh_periods"] + report["stale_periods"] + report["skipped_periods"] == 20000
    assert report["fresh_command_ratio"] == report["fresh_periods"] / 20000
    # nothing lost: every message a node says it published was received and is in the (split) bag
    assert report["lost"] == {}
    # how many is the loop's rate (about two per period on a quiet machine, 5,797 in all at load 17): the
    # state count is checked exactly below, against the periods the plant skipped
    assert report["published"] == report["recorded"] == report["in_bag"] > 0
    for topic in ("/joint_states", "/effort_command", "/reference", "/tvsc_controller/signals"):
        counts = report["per_topic"][topic]
        assert counts["published"] == counts["recorded"] == counts["in_bag"] > 0, (topic, counts)
    # one state per period, but for the periods skipped after overruns (the arm stays on wall time)
    assert report["per_topic"]["/joint_states"]["published"] == 20000 - report["skipped_periods"]
    assert report["plant_behind_wall_s"] < 0.5
    assert report["bag_closed"] and 4 <= report["bag_files"] <= 5
    # how the periods split between fresh, stale and skipped is this machine's timing, printed above and measured
    # by bench ros, not bounded here (CI, 2026-12-19, load 1.3-1.9: 19 % fresh, 58 % stale, 23 % skipped)
    # the report's verdict agrees with its own figures (it is printed as "within limits")
    assert report["within_limits"] is (not report["lost"] and report["bag_closed"] and all(
        n["rss_growth_mb"] <= report["rss_growth_limit_mb"] for n in report["nodes"].values()))
    args = cli.build_parser().parse_args(["bench", "soak", "--duration", "600", "--json", "--max-bag-size",
                                          "1000000"])
    assert (args.what, args.duration, args.max_bag_size, args.max_bag_duration) == ("soak", 600.0, 1000000, 60.0)
