"""Tests of the bag analysis (vsc_ros.analysis: bagdata, figures, compare, cli_commands).

Bags are built without ROS nodes: a ROS-free simulation of a scenario, every sample serialized as the
real messages of the topics.py contract (rclpy.serialization) and written with BagWriter
(vsc_ros.analysis.synthetic). The metrics read back from the bag must equal the simulation's.
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from vsc_ros import scenarios
from vsc_ros.ros import interface as T
from vsc_ros.analysis.run_data import AnalysisError, RunData, load_run
from vsc_ros.analysis.compare import METRICS, compare_runs
from vsc_ros.analysis.metrics import result_metrics
from vsc_ros.analysis.synthetic import write_simulation_bag
from vsc_ros.bag.reader import BagError

REPO = Path(__file__).resolve().parents[1]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
CASES = {"tvsc_two_link": 1.0, "ivsc_puma560": 0.5}


def simulate(name, duration, overrides=()):
    params = scenarios.load(name)
    params = scenarios.apply_overrides(params, [f"duration={duration}", *overrides])
    result = scenarios.run_simulation(scenarios.build(params))
    return params, result


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """name -> (params, result, bag path, compute_time_us)."""
    root = tmp_path_factory.mktemp("bags")
    out = {}
    for name, duration in CASES.items():
        params, result = simulate(name, duration)
        ct = np.random.default_rng(1).gamma(4.0, 20.0, len(result.t))
        bag = root / name
        write_simulation_bag(result, params, bag, compute_time_us=ct)
        out[name] = (params, result, bag, ct)
    return out


def run_cli(argv):
    """What vsc_ros.cli.main.main does with our commands: parse, run, CliError -> one line, exit 2."""
    from vsc_ros.cli.analysis import add_commands
    from vsc_ros.cli.main import CliError

    parser = argparse.ArgumentParser(prog="vsc-ros")
    sub = parser.add_subparsers(dest="command", required=True)
    add_commands(sub)
    args = parser.parse_args(argv)
    try:
        return args.func(args) or 0
    except CliError as error:
        print(f"vsc-ros {args.command}: error: {error}", file=sys.stderr)
        return 2


def assert_metrics_equal(got, want, rel=1e-9):
    assert [r["name"] for r in got] == [r["name"] for r in want]
    for g, w in zip(got, want):
        assert set(g) == set(w)
        for key, value in w.items():
            if value is None or isinstance(value, str):
                assert g[key] == value, key
            else:
                assert g[key] == pytest.approx(value, rel=rel, abs=1e-12), (g["name"], key)


# ----------------------------------------------------------------------------- load_run
@pytest.mark.parametrize("name", list(CASES))
def test_metrics_from_bag_equal_simulation(runs, name):
    params, result, bag, ct = runs[name]
    run = load_run(bag)
    assert run.closed and run.warnings == []
    assert_metrics_equal(run.metrics(), result_metrics(result))
    assert_metrics_equal(RunData.from_simulation(result, params).metrics(), result_metrics(result))


@pytest.mark.parametrize("name", list(CASES))
def test_arrays_joined_by_stamp(runs, name):
    params, result, bag, ct = runs[name]
    run = load_run(bag)
    assert run.joint_names == tuple(result.joint_names)
    assert run.scenario == name and run.controller == params["controller"]
    np.testing.assert_allclose(run.t, result.t, rtol=0, atol=1e-12)
    for field in ("q", "q_dot", "q_ref", "q_ref_dot", "effort"):
        np.testing.assert_array_equal(getattr(run, field), getattr(result, field), err_msg=field)
    assert set(run.signals) == set(result.signals) | {"compute_time_us"}
    for key, value in result.signals.items():
        np.testing.assert_array_equal(run.signals[key], value, err_msg=key)
    np.testing.assert_array_equal(run.signals["compute_time_us"], ct)
    expected_bl = params["sliding_mode.boundary_layer"] if params["controller"] == "tvsc" \
        else params["ivsc.delta_constant"]
    np.testing.assert_array_equal(run.boundary_layer, expected_bl)
    assert run.params["control_period"] == params["control_period"]
    assert run.topics["signals"] == "/" + T.signals_topic(T.CONTROLLER_NODES[params["controller"]])
    timing = run.timing()
    assert timing["samples"] == len(ct) and timing["median_us"] == pytest.approx(np.median(ct))
    # the synthetic bag's 1 Hz DiagnosticArray key/values (numbers and JSON objects) were parsed
    (status,) = run.diagnostics.values()
    assert status["compute_time.max_us"]["max"] == pytest.approx(ct.max(), rel=1e-9)
    assert status["samples"]["last"] == len(ct)


def test_rosbags_reads_the_same_bag(runs):
    from rosbags.highlevel import AnyReader

    params, result, bag, _ = runs["tvsc_two_link"]
    n_samples = len(result.t)
    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        for rel in (T.JOINT_STATES, T.REFERENCE, T.APPLIED_EFFORT, T.EFFORT_COMMAND,
                    T.EFFORT_COMMANDS_ROS2_CONTROL, T.signals_topic("tvsc_controller")):
            assert counts["/" + rel] == n_samples, rel
        assert counts["/" + T.RUN_INFO] == 1
        conns = [c for c in reader.connections if c.topic == "/tvsc_controller/signals"]
        conn, ts, raw = next(iter(reader.messages(connections=conns)))
        msg = reader.deserialize(raw, conn.msgtype)
        assert list(msg.name)[:2] == ["sliding_surface.joint1", "sliding_surface.joint2"]
        assert msg.name[-1] == "compute_time_us"
        np.testing.assert_array_equal(msg.position[:2], result.signals["sliding_surface"][0])


def test_from_simulation_without_bag():
    params, result = simulate("computed_torque_two_link", 0.2)
    run = RunData.from_simulation(result, params)
    assert run.boundary_layer is None
    assert all(r["reaching_time_s"] is None for r in run.metrics())
    assert_metrics_equal(run.metrics(), result_metrics(result))


# ----------------------------------------------------------------------------- figures
@pytest.mark.parametrize("name,expected", [
    ("tvsc_two_link", {"paper000_fig2_joint_angles.png", "paper000_fig3_sliding_variables.png",
                       "paper000_fig4_table_torque.png", "paper000_fig5_angular_errors.png"}),
    ("ivsc_puma560", {"paper003_fig2_angle_responses.png", "paper003_fig4-6_control_signals.png"}),
])
def test_figures(runs, tmp_path, name, expected):
    from vsc_ros.analysis.figures import write_figures

    run = load_run(runs[name][2])
    paths = write_figures(run, tmp_path / "fig")
    names = {p.name for p in paths}
    assert expected | {"effort.png", "error.png", "timing.png"} <= names
    for p in paths:
        assert p.is_file() and p.stat().st_size > 10_000, p
        assert p.read_bytes()[:8] == PNG_MAGIC


def test_ideal_step_response_matches_ivsc_run(runs):
    """The nominal IVSC run follows c k/(s^2 + c s + c k) (NOTES: within 0.003 rad)."""
    from vsc_ros.analysis.figures import ideal_step_response

    run = load_run(runs["ivsc_puma560"][2])
    ideal = ideal_step_response(run)
    assert ideal.shape == run.q.shape
    assert ideal[0] == pytest.approx(0.0, abs=1e-12)
    assert np.max(np.abs(run.q - ideal)) < 0.01
    assert ideal_step_response(load_run(runs["tvsc_two_link"][2])) is None  # sinusoid reference


# ----------------------------------------------------------------------------- compare
def test_compare_runs(runs, tmp_path):
    params, result, bag, _ = runs["tvsc_two_link"]
    p2, r2 = simulate("tvsc_two_link", 1.0, ["beta=60"])
    runs_ = [load_run(bag), RunData.from_simulation(r2, p2)]
    table, csv_path, md_path, figures = compare_runs(runs_, ["beta 45", "beta 60"], tmp_path / "cmp")
    lines = table.splitlines()
    assert lines[0] == "| metric | joint | beta 45 | beta 60 |"
    assert len(lines) == 2 + len(METRICS) * 2
    import csv

    with open(csv_path) as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["metric", "joint", "beta 45", "beta 60"]
    assert [r[:2] for r in rows[1:3]] == [["reaching_time_s", "joint1"], ["reaching_time_s", "joint2"]]
    want = {(m, r["name"]): r[m] for r in result_metrics(result) for m in METRICS}
    for row in rows[1:]:
        expected = want[(row[0], row[1])]  # None: joint 1 settles after 1.3 s, later than this 1 s run
        assert (row[2] == "") if expected is None else (float(row[2]) == pytest.approx(expected, rel=1e-9))
    assert "beta 60" in md_path.read_text()
    assert len(figures) == 3 and all(f.stat().st_size > 10_000 for f in figures)


# ----------------------------------------------------------------------------- CLI
def test_cli_analyze_json(runs, tmp_path, capsys):
    params, result, bag, _ = runs["ivsc_puma560"]
    assert run_cli(["analyze", str(bag), "--json", "--out", str(tmp_path / "f")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["scenario"] == "ivsc_puma560" and out["bag"] == str(bag)
    assert out["closed"] is True and out["warnings"] == []
    assert_metrics_equal(out["joints"], result_metrics(result))
    assert all(Path(f).is_file() for f in out["figures"])


def test_cli_analyze_summary_default_out(runs, tmp_path, capsys):
    bag = tmp_path / "copy"
    shutil.copytree(runs["tvsc_two_link"][2], bag)
    assert run_cli(["analyze", str(bag)]) == 0
    text = capsys.readouterr().out
    assert "tvsc_two_link (tvsc)" in text and "joint1" in text and "reach s" in text
    assert (bag / "figures" / "paper000_fig2_joint_angles.png").is_file()
    assert load_run(bag).closed  # the figures directory does not disturb the bag


def test_cli_compare(runs, tmp_path, capsys):
    params, result, a, _ = runs["tvsc_two_link"]
    p2, r2 = simulate("tvsc_two_link", 1.0, ["beta=60"])
    b = tmp_path / "beta60"
    write_simulation_bag(r2, p2, b)
    assert run_cli(["compare", str(a), str(b), "--out", str(tmp_path / "c"), "--labels", "A", "B"]) == 0
    out = capsys.readouterr().out
    assert "| metric | joint | A | B |" in out
    assert (tmp_path / "c" / "metrics.csv").is_file() and (tmp_path / "c" / "metrics.md").is_file()
    assert run_cli(["compare", str(a)]) == 2
    assert "at least two" in capsys.readouterr().err


# ----------------------------------------------------------------------------- bad input
def _one_error_line(capsys, *needles):
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("vsc-ros analyze: error: "), err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def test_missing_directory(tmp_path, capsys):
    assert run_cli(["analyze", str(tmp_path / "nope")]) == 2
    _one_error_line(capsys, "does not exist")


def test_not_an_mcap_file(tmp_path, capsys):
    f = tmp_path / "notes.mcap"
    f.write_text("hello, this is not a bag\n")
    assert run_cli(["analyze", str(f)]) == 2
    _one_error_line(capsys, "not an MCAP file")
    with pytest.raises(BagError):
        load_run(f)


def test_bag_without_needed_topics(tmp_path, capsys):
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from vsc_ros.bag.writer import BagWriter

    bag = tmp_path / "partial"
    with BagWriter(bag) as w:
        w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        w.write("/joint_states", serialize_message(JointState(name=["a"], position=[1.0], velocity=[0.0],
                                                              effort=[0.0])), 0)
    # the applied effort is optional (the next state's effort field carries it); the reference is not
    with pytest.raises(AnalysisError, match=r"lacks the topic\(s\) reference \(has"):
        load_run(bag)
    assert run_cli(["analyze", str(bag)]) == 2
    _one_error_line(capsys, "lacks the topic(s) reference (has")


def test_bag_with_topics_but_no_samples(tmp_path, capsys):
    params, result = simulate("tvsc_two_link", 0.01)
    bag = tmp_path / "empty"
    write_simulation_bag(result, params, bag, stop_after=0)
    assert run_cli(["analyze", str(bag)]) == 2
    _one_error_line(capsys, "no samples")


def test_truncated_file_warns_and_analyses_the_part_present(runs, tmp_path, capsys):
    params, result, src, _ = runs["tvsc_two_link"]
    bag = tmp_path / "cut"
    shutil.copytree(src, bag)
    (mcap,) = bag.glob("*.mcap")
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    run = load_run(bag)
    assert not run.closed
    assert any("not closed" in w for w in run.warnings)
    assert 0 < len(run.t) < len(result.t)
    np.testing.assert_array_equal(run.q, result.q[: len(run.t)])  # a prefix of the run, unchanged
    assert run.metrics()[0]["rms_error_rad"] > 0
    assert run_cli(["analyze", str(bag), "--json", "--out", str(tmp_path / "f")]) == 3   # it ends early
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    assert "warning" in captured.err and "not closed" in captured.err and "the bag ends early" in captured.err
    out = json.loads(captured.out)
    assert out["closed"] is False and any("not closed" in w for w in out["warnings"])


def test_unclosed_recording(runs, tmp_path, capsys):
    """A recorder killed mid-run: flushed chunks are on disk, metadata.yaml says closed: false."""
    params, result = simulate("ivsc_puma560", 0.3)
    bag = tmp_path / "killed"
    w = write_simulation_bag(result, params, bag, stop_after=200, close=False, autoflush_period_s=None)
    w.flush()  # the chunks a crash leaves behind
    run = load_run(bag)
    assert not run.closed and len(run.t) == 200
    assert any("metadata.yaml says the recording was not closed" in x for x in run.warnings)
    assert run_cli(["analyze", str(bag), "--no-figures"]) == 3   # 200 of the run's 300 periods: degraded
    captured = capsys.readouterr()
    assert "not closed" in captured.err and "Traceback" not in captured.err
    assert "[bag not closed]" in captured.out
    assert "its states stop at period 200 of the run's 300" in captured.err
    assert run_cli(["analyze", str(bag), "--no-figures", "--allow-degraded"]) == 0


def _copy_bag_without(src_bag, bag, drop):
    """Copy ``src_bag`` to ``bag`` leaving out the messages ``drop(topic, log_time)`` picks; how many."""
    from vsc_ros.bag.reader import open_bag
    from vsc_ros.bag.writer import BagWriter

    src = open_bag(src_bag)
    dropped = 0
    with BagWriter(bag) as w:
        for name, info in src.topics.items():
            w.add_topic(name, info.type)
        for topic, log_time, raw in src.raw_messages():
            if drop(topic, log_time):
                dropped += 1
                continue
            w.write(topic, raw, log_time)
    return dropped


def test_missing_states_are_reported(runs, tmp_path):
    """States missing: those samples are gone, and the warning says there is a gap."""
    bag = tmp_path / "holes"
    dropped = _copy_bag_without(runs["tvsc_two_link"][2], bag, lambda topic, log_time: (
        topic == "/" + T.JOINT_STATES and 100 <= log_time // 1_000_000 < 110))
    assert dropped == 10
    run = load_run(bag)
    assert len(run.t) == len(runs["tvsc_two_link"][1].t) - 10
    assert any("1 gap(s)" in x for x in run.warnings)


def test_applied_effort_comes_from_the_next_state_where_not_published(runs, tmp_path):
    """A plant that publishes ~/applied_effort only now and then: each state's effort field (the effort
    applied over the period before it) gives the rest, the same values."""
    full = load_run(runs["tvsc_two_link"][2])
    bag = tmp_path / "sparse_effort"
    dropped = _copy_bag_without(runs["tvsc_two_link"][2], bag, lambda topic, log_time: (
        topic == "/" + T.APPLIED_EFFORT and log_time // 1_000_000 % 7 != 0
        and log_time // 1_000_000 != len(full.t) - 1))   # the plant always publishes the last one
    assert dropped > 800
    run = load_run(bag)
    np.testing.assert_array_equal(run.t, full.t)
    np.testing.assert_array_equal(run.effort, full.effort)


def test_cli_in_a_subprocess_prints_no_traceback(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 3)  # magic, then a cut record header
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "x.mcap").write_bytes(b"PK\x03\x04 zip, not mcap")
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(REPO)!r})
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_analysis import run_cli
        codes = [run_cli(["analyze", p]) for p in sys.argv[1:]]
        print(codes)
    """)
    env = dict(os.environ, AMENT_PREFIX_PATH=os.environ.get("AMENT_PREFIX_PATH", sys.prefix))
    proc = subprocess.run([sys.executable, "-c", script, str(tmp_path / "missing"), str(bad), str(junk)],
                          capture_output=True, text=True, env=env, timeout=120, cwd=tmp_path)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[2, 2, 2]", proc.stdout + proc.stderr
    assert len([x for x in proc.stderr.splitlines() if "error:" in x]) == 3, proc.stderr


def test_pairwise_splice_keeps_the_points_of_the_left_fold():
    """Recorded chunks overlap, restart earlier, and replace each other: the points kept are those of
    each chunk before every later chunk's first point, listed here by hand."""
    from vsc_ros.analysis.run_data import splice_in_order
    from vsc_ros.core.reference import SampledTrajectory

    def chunk(first, count, value):
        times = list(range(first, first + count))
        return SampledTrajectory(times, [[value + t] for t in times], [[1.0]] * count, [[0.0]] * count)

    starts = [(0, 5, 0.0), (3, 5, 100.0), (6, 2, 200.0), (2, 3, 300.0), (4, 6, 400.0), (9, 4, 500.0),
              (12, 1, 600.0)]
    chunks = [chunk(*s) for s in starts]
    # by hand: chunk 0 keeps t < 2 (chunk 3 starts at 2), chunk 3 keeps t < 4, chunk 4 keeps t < 9,
    # chunk 5 keeps t < 12; chunks 1 and 2 are replaced entirely
    expected_times = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]
    expected = [0, 1, 302, 303, 404, 405, 406, 407, 408, 509, 510, 511, 612]
    for count in range(1, len(chunks) + 1):
        left_fold = chunks[0]
        for newer in chunks[1:count]:
            left_fold = left_fold.spliced(newer)
        pairwise = splice_in_order(chunks[:count])
        assert pairwise.times_ns.tolist() == left_fold.times_ns.tolist()
        np.testing.assert_array_equal(pairwise.positions, left_fold.positions)
    assert pairwise.times_ns.tolist() == expected_times
    assert pairwise.positions[:, 0].tolist() == expected
    assert pairwise.accelerations is not None


def test_analysis_and_messages_import_without_rclpy():
    """The analysis reads bags with mcap_ros2 alone: rclpy made unimportable must not matter."""
    code = ("import sys; sys.modules['rclpy'] = None\n"
            "import vsc_ros.ros.messages, vsc_ros.analysis.run_data, vsc_ros.analysis.compare\n"
            "import vsc_ros.analysis.figures, vsc_ros.analysis.metrics\n"
            "assert sys.modules['rclpy'] is None\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr


def test_reference_chunks_read_back_as_the_controller_reads_them(runs, tmp_path):
    """The decoded reference (mcap_ros2) and the same message built with rclpy give one trajectory."""
    from rclpy.serialization import deserialize_message
    from trajectory_msgs.msg import JointTrajectory

    from vsc_ros.bag.reader import open_bag
    from vsc_ros.ros.messages import trajectory_from_message

    bag = open_bag(runs["tvsc_two_link"][2])
    decoded = [m for _t, _lt, m in bag.messages(["/" + T.REFERENCE])][:5]
    raw = [deserialize_message(d, JointTrajectory) for _t, _lt, d in bag.raw_messages(["/" + T.REFERENCE])][:5]
    names = list(raw[0].joint_names)
    for a, b in zip(decoded, raw):
        ta, tb = trajectory_from_message(a, names), trajectory_from_message(b, names[::-1])
        assert ta.times_ns.tolist() == tb.times_ns.tolist() == [T.stamp_to_ns(b.header.stamp)]
        np.testing.assert_array_equal(ta.positions, [list(b.points[0].positions)])
        np.testing.assert_array_equal(tb.positions, [list(b.points[0].positions)[::-1]])
