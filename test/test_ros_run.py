"""Full ROS runs through ``vsc-ros run``: real node processes over DDS on loopback, recorded to MCAP.

Each run gets its own ROS_DOMAIN_ID (bring-up reserves a free one: no --domain-id is given, and an
exported ROS_DOMAIN_ID is removed from the runs' environment) and localhost-only discovery.
"""
import functools
import json
import math
import os
import signal
import subprocess
from pathlib import Path

import psutil
import pytest

import helpers
from helpers import VSC, wait_for
from vsc_ros.analysis.miss_causes import CAUSES
from vsc_ros.bag.reader import open_bag

ENV = helpers.without_domain_id()  # each run reserves a free domain
vsc = functools.partial(helpers.vsc, timeout=300, env=ENV)


def run_json(scenario, out, *extra, duration):
    result = vsc("run", scenario, "--duration", str(duration), "--out", str(out), "--json",
                 "--no-figures", *extra)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def simulate_json(scenario, *extra, duration):
    result = vsc("simulate", scenario, "--duration", str(duration), "--json", *extra)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def assert_metrics_equal(ros, sim, rel=1e-6):
    assert [j["name"] for j in ros["joints"]] == [j["name"] for j in sim["joints"]]
    for ros_joint, sim_joint in zip(ros["joints"], sim["joints"]):
        for key, expected in sim_joint.items():
            if key == "name":
                continue
            actual = ros_joint[key]
            if expected is None:
                assert actual is None, key
            else:
                assert actual == pytest.approx(expected, rel=rel, abs=1e-12), (ros_joint["name"], key)


def counts_by_both_readers(bag) -> dict:
    """Per-topic message counts from rosbags (AnyReader) and from mcap-ros2-support (decoding every
    message); the two must agree."""
    from rosbags.highlevel import AnyReader

    with AnyReader([Path(bag)]) as reader:
        by_rosbags = {c.topic: c.msgcount for c in reader.connections}
        decoded_rosbags = sum(1 for _ in reader.messages())
    decoded = {}
    for topic, _, _ in open_bag(bag).messages():
        decoded[topic] = decoded.get(topic, 0) + 1
    assert {t: n for t, n in by_rosbags.items() if n} == decoded
    assert decoded_rosbags == sum(decoded.values())
    return decoded


def assert_bag_complete(bag, report, samples):
    """Both independent readers see every message the nodes published."""
    from rosbags.highlevel import AnyReader

    counts = report["counts"]
    assert counts["/plant_sim/applied_effort"]["published"] == 1  # the last sample's (states carry the rest)
    assert counts["/joint_states"]["published"] >= samples  # + any re-sent while discovery settles
    assert counts["/reference"]["published"] >= math.ceil(samples / 20)  # chunks of 20 points
    assert counts["/clock"]["published"] >= samples // 10  # every 10th sample
    for topic, count in counts.items():
        assert count["recorded"] == count["published"], topic
    with AnyReader([Path(bag)]) as reader:
        by_topic = {c.topic: c.msgcount for c in reader.connections}
    for topic, count in counts.items():
        assert by_topic[topic] == count["published"], topic
    ours = open_bag(bag)
    assert ours.closed
    decoded = {}
    for topic, _, _ in ours.messages():
        decoded[topic] = decoded.get(topic, 0) + 1
    for topic, count in counts.items():
        assert decoded[topic] == count["published"], topic


@pytest.mark.ros
@pytest.mark.parametrize("scenario,duration,layout", [
    ("tvsc_two_link", 1.0, "separate"), ("ivsc_puma560", 0.5, "separate"), ("tvsc_two_link_urdf", 0.3, "separate"),
    ("tvsc_two_link", 1.0, "composed"), ("ivsc_puma560", 0.5, "composed")])
def test_lockstep_equals_simulate_and_records_everything(tmp_path, scenario, duration, layout):
    extra = ["--compose"] if layout == "composed" else []
    ros = run_json(scenario, tmp_path / "bag", *extra, duration=duration)
    sim = simulate_json(scenario, duration=duration)
    assert ros["scenario"] == scenario and ros["layout"] == layout
    assert_metrics_equal(ros, sim)
    assert ros["timing"]["mode"] == "lockstep" and ros["timing"]["steps"] == int(round(duration * 1000))
    assert ros["timing"]["deadline_miss_ratio"] == 0.0
    assert_bag_complete(ros["bag"], ros, int(round(duration * 1000)))


@pytest.mark.ros
def test_two_lockstep_runs_are_identical(tmp_path):
    first = run_json("tvsc_two_link", tmp_path / "a", "--set", "beta=60", duration=0.4)
    second = run_json("tvsc_two_link", tmp_path / "b", "--set", "beta=60", duration=0.4)
    assert first["joints"] == second["joints"]
    sim = simulate_json("tvsc_two_link", "--set", "beta=60", duration=0.4)
    assert_metrics_equal(first, sim)


@pytest.mark.ros
@pytest.mark.parametrize("layout", ["separate", "composed"])
def test_realtime_run_measures_deadlines_and_latency(tmp_path, layout):
    extra = ["--compose"] if layout == "composed" else []
    # --allow-degraded: a stall of the shared machine may degrade the run; what it measures is checked here
    ros = run_json("tvsc_two_link", tmp_path / "rt", "--mode", "realtime", "--allow-degraded", *extra, duration=2.0)
    timing = ros["timing"]
    assert ros["layout"] == layout and timing["cpu_cores"] > 0
    assert "/clock" not in ros["counts"]  # nodes on wall time in realtime: no /clock at all
    assert timing["mode"] == "realtime" and timing["steps"] == 2000
    misses = timing["deadline_miss_ratio"] * timing["steps"]
    assert misses == pytest.approx(round(misses), abs=1e-6)   # a count of periods
    # every period either published a state or was skipped after an overrun (a state re-sent while the
    # graph connects adds at most a few)
    states = ros["counts"]["/joint_states"]["published"]
    assert 0 <= states + timing["skipped_periods"] - timing["steps"] <= 10, (states, timing)
    # every period is fresh, stale (a deadline miss) or skipped; the same counts read back from the bag alone
    # (joint_states stamps and efforts against each command's stamp) equal the plant's own
    periods = {key: timing[key] for key in ("fresh_periods", "stale_periods", "skipped_periods")}
    assert sum(periods.values()) == timing["steps"], timing
    assert timing["fresh_command_ratio"] == periods["fresh_periods"] / timing["steps"]
    # (equal counts, but for periods whose command equals what a miss would have applied too, zero after a stale
    # state say: the bag cannot tell those apart by value, and counts them as ambiguous_periods)
    from_bag = ros["timing"]["from_bag"]
    assert from_bag["steps"] == timing["steps"] and from_bag["skipped_periods"] == timing["skipped_periods"]
    assert abs(from_bag["fresh_periods"] - timing["fresh_periods"]) <= from_bag["ambiguous_periods"], (from_bag, timing)
    if from_bag["ambiguous_periods"] == 0:
        assert {key: from_bag[key] for key in periods} == periods, (from_bag, timing)
    assert timing["latency_ms"]["p50"] > 0 and timing["latency_ms"]["p99"] >= timing["latency_ms"]["p50"]
    # the stamps are on the ticks' wall time: the plant measures the offset of t_0 at its first tick, within the
    # bound its two clock reads allow (it was 300-500 us here while run_info went out between the two reads that
    # set t_0 and the first tick; a rehearsal's loaded run read -58.7 us with one-sided reads, so the bound)
    assert abs(timing["t0_offset_us"]) <= 20 + timing["t0_offset_bound_us"], timing
    # where the missed periods went (analysis.miss_causes): every stale period in one cause, the skipped as counted
    causes = timing["miss_causes"]
    assert causes["stale"] == from_bag["stale_periods"] and causes["skipped"] == from_bag["skipped_periods"]
    assert sum(causes[name] for name in CAUSES) == causes["stale"], causes
    assert causes["out_leg_p50_us"]["fresh"] > 0 and causes["answer_leg_p50_us"]["fresh"] > 0, causes
    both = counts_by_both_readers(ros["bag"])
    for topic, count in ros["counts"].items():
        assert count["recorded"] == count["published"] == both[topic], topic
    # a run controlled throughout ends on the reference; a degraded one says why. How close it gets depends on
    # this machine's timing (its deadline misses): the 0.01 rad target is measured (docs/realtime-and-faults.md), not
    # asserted; 0.1 rad still tells a controlled run from one left without a reference or effort (0.2-1.4 rad)
    print(f"\nfinal |e| {[j['final_abs_error_rad'] for j in ros['joints']]} rad, fresh {timing['fresh_periods']}, "
          f"stale {timing['stale_periods']}, skipped {timing['skipped_periods']}; from the bag {from_bag}")
    if ros["degraded"]:
        assert any("zero effort" in reason or "fresh command" in reason for reason in ros["degraded"]), ros["degraded"]
    else:
        assert all(j["final_abs_error_rad"] <= 0.1 for j in ros["joints"]), ros["joints"]


def test_run_rejects_bad_parameters_with_one_line():
    result = vsc("run", "tvsc_two_link", "--set", "beta=-3", "--no-record")
    assert result.returncode == 2
    assert "beta" in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    result = vsc("run", "no_such_scenario", "--no-record")
    assert result.returncode == 2 and "unknown scenario" in result.stderr


@pytest.mark.ros
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_stops_every_node_and_closes_the_bag(tmp_path, signum):
    bag = tmp_path / "interrupted"
    process = subprocess.Popen(VSC + ["run", "tvsc_two_link", "--duration", "60", "--out", str(bag),
                                      "--no-figures"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                               **helpers.SIGINT_DEFAULT)   # the SIGINT below acts even if pytest's is ignored
    assert wait_for(lambda: (bag / "metadata.yaml").exists() and any(bag.glob("*.mcap"))
                     and any(bag.glob("*.mcap")).__bool__() and open_bag(bag).message_count > 500, 60)
    nodes = psutil.Process(process.pid).children(recursive=True)   # every node process of the run
    assert len(nodes) >= 4, nodes   # plant, trajectory, controller, recorder
    process.send_signal(signum)
    _, stderr = process.communicate(timeout=30)
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr
    recorded = open_bag(bag)
    assert recorded.closed and recorded.topics["/joint_states"].count > 0
    assert counts_by_both_readers(bag)["/joint_states"] == recorded.topics["/joint_states"].count
    left = [p for p in nodes if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
    assert left == [], left  # no node left behind (any of them, not only the recorder)


@pytest.mark.ros
def test_sigkill_of_the_recorder_leaves_a_readable_bag(tmp_path):
    """Our reader recovers every complete chunk. (rosbags refuses an MCAP without its end magic:
    "File end magic is invalid", so it is not asked here.)"""
    bag = tmp_path / "killed"
    process = subprocess.Popen(VSC + ["run", "tvsc_two_link", "--duration", "4", "--out", str(bag),
                                      "--no-figures"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    assert wait_for(lambda: any(bag.glob("*.mcap")) and open_bag(bag).message_count > 3000, 60)
    pids = subprocess.run(["pgrep", "-f", f"mcap_recorder.*bag_dir:={bag}"], capture_output=True,
                          text=True).stdout.split()
    assert pids
    for pid in pids:
        os.kill(int(pid), signal.SIGKILL)
    process.communicate(timeout=120)
    recorded = open_bag(bag)
    assert not recorded.closed
    analysis = vsc("analyze", str(bag), "--json")
    assert analysis.returncode == 3, analysis.stderr   # the bag ends before the run did: degraded
    assert "the bag ends early" in analysis.stderr
    assert "not closed" in analysis.stderr.lower() or "not closed" in analysis.stdout.lower()
    report = json.loads(analysis.stdout)
    assert report["closed"] is False and report["joints"]


@pytest.mark.ros
def test_sigterm_of_the_recorder_closes_the_bag(tmp_path):
    bag = tmp_path / "terminated"
    process = subprocess.Popen(VSC + ["run", "tvsc_two_link", "--duration", "3", "--out", str(bag),
                                      "--no-figures", "--json"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    assert wait_for(lambda: any(bag.glob("*.mcap")) and open_bag(bag).message_count > 2000, 60)
    pids = subprocess.run(["pgrep", "-f", f"mcap_recorder.*bag_dir:={bag}"], capture_output=True,
                          text=True).stdout.split()
    for pid in pids:
        os.kill(int(pid), signal.SIGTERM)
    stdout, stderr = process.communicate(timeout=120)
    recorded = open_bag(bag)
    assert recorded.closed  # SIGTERM: a complete, indexed file and final metadata
    assert recorded.topics["/joint_states"].count > 0
    assert counts_by_both_readers(bag)["/joint_states"] == recorded.topics["/joint_states"].count
    if process.returncode == 0:  # the run went on without its recorder: the count check says so
        counts = json.loads(stdout)["counts"]
        assert counts["/joint_states"]["recorded"] < counts["/joint_states"]["published"]


@pytest.mark.ros
def test_a_failing_node_is_named(tmp_path):
    result = vsc("run", "tvsc_two_link", "--duration", "1", "--no-record", "--set", "disturbance_constant=[1e300, 0.0]",
                 env={**ENV, "TMPDIR": str(tmp_path)})
    assert result.returncode == 2
    assert "plant_sim" in result.stderr and "diverged" in result.stderr
    assert "Traceback" not in result.stderr
    logs = Path(result.stderr.strip().rsplit("logs in ", 1)[1].rstrip(")"))  # kept for a failed run, and named
    assert logs.parent == tmp_path and "diverged" in (logs / "plant_sim.err").read_text()


@pytest.mark.ros
def test_the_ros_benchmark_reports_every_figure(capsys):
    """`vsc-ros bench ros` in one short invocation: every entry with the keys docs/measurements/ and the JSON
    promise (no timing asserted: speed is for the benchmark to print, not for a test)."""
    from vsc_ros.bench.ros import bench_ros, format_bench_ros

    report = bench_ros(duration=0.5, samples=100, rates=(200.0,))  # a free domain
    assert {"pingpong_ms", "pingpong_default_executor_ms", "realtime", "realtime_composed",
            "realtime_default_executor", "realtime_composed_rates", "lockstep", "lockstep_composed"} <= set(report)
    assert report["pingpong_ms"]["round_trips"] == 100
    assert 0 < report["pingpong_ms"]["p50"] <= report["pingpong_ms"]["p99"] <= report["pingpong_ms"]["max"]
    for key in ("realtime", "realtime_composed", "realtime_default_executor"):
        entry = report[key]
        assert entry["steps"] == 500 and 0.0 <= entry["deadline_miss_ratio"] <= 1.0, key
        assert set(entry["latency_ms"]) == {"p50", "p99", "max"} and entry["cpu_cores"] > 0, key
        assert entry["every_message_recorded"], key
    assert report["realtime_composed_rates"]["200"]["steps"] == 100
    for key in ("lockstep", "lockstep_composed"):
        assert report[key]["simulated_s_per_wall_s"] > 0 and report[key]["every_message_recorded"], key
    assert report["realtime_composed"]["layout"] == "composed" and report["realtime"]["layout"] == "separate"
    # the floors: the same plant loop answered by the echo node, in the same invocation
    for key, layout in (("floor_separate", "separate"), ("floor_composed", "composed")):
        floor = report[key]
        assert floor["layout"] == layout and floor["steps"] == 500, key
        assert floor["fresh_periods"] + floor["stale_periods"] + floor["skipped_periods"] == 500, key
        assert floor["echo_step_us"]["p50_us"] > 0 and floor["cpu_cores"] > 0, key
    assert set(report["floor_separate"]["per_node_cpu_us_per_step"]) == {"plant_sim", "echo_controller"}
    assert set(report["realtime"]["per_node_cpu_us_per_step"]) == {
        "plant_sim", "trajectory_publisher", "tvsc_controller", "mcap_recorder"}
    for key in ("floor_composed", "realtime_composed"):   # one process: its executor thread and the others
        assert {"executor_thread", "other_threads"} <= set(report[key]["per_node_cpu_us_per_step"]), key
    for key in ("realtime", "realtime_composed"):
        entry = report[key]
        assert entry["controller_overhead_us"] == pytest.approx(
            entry["controller_step_us"]["p50_us"] - entry["controller_law_us"]["p50_us"]), key
        assert entry["fresh_periods"] + entry["stale_periods"] + entry["skipped_periods"] == 500, key
    text = format_bench_ros(report)
    assert "full graph 1 kHz, composed" in text and "lockstep, composed" in text
    assert "floor 1 kHz: plant + echo node, separate" in text and "x the echo node's" in text


def test_repeated_benchmarks_report_the_median_of_each_figure():
    from vsc_ros.bench.ros import median_report

    runs = [{"realtime": {"fresh_command_ratio": r, "latency_ms": {"p99": p}, "layout": "separate",
                          "every_message_recorded": ok}} for r, p, ok in ((0.9, 3.0, True), (0.99, 1.0, True),
                                                                           (0.95, 2.0, False))]
    median = median_report(runs)["realtime"]
    assert median == {"fresh_command_ratio": 0.95, "latency_ms": {"p99": 2.0}, "layout": "separate",
                      "every_message_recorded": False}
