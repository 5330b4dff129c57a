"""No silent wrong results (issue 8): domain isolation, refused typos, clean errors, no leaks.

Real node processes over DDS on loopback, and real ``vsc-ros run`` invocations. ROS domains 185-199
where a test picks one (175 only to reproduce the issue's collision example); ``vsc-ros run`` without
``--domain-id`` picks a free one itself.
"""
from __future__ import annotations

import itertools
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState

import helpers
from helpers import VSC, clean_env, graph_env, reap, wait_for
from test_node_boundary import CONFIG, DISCOVERY_S, ControllerLink, Harness, moving_q, state_msg
from vsc_ros.orchestration import domain as ros_domain
from vsc_ros.ros import interface as topics
from vsc_ros.bag.reader import open_bag

ROOT = Path(__file__).resolve().parents[1]
_domains = itertools.count(185)


def vsc(*args, env=None, timeout=300):
    """:func:`helpers.vsc` in a user's environment without ROS_DOMAIN_ID (taken at the call) unless ``env``."""
    return helpers.vsc(*args, timeout=timeout, env=env or clean_env())


def start_vsc(*args, env=None):
    return subprocess.Popen(VSC + list(args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env or clean_env())


def simulate_joints(scenario: str, duration: float, *extra) -> list:
    result = vsc("simulate", scenario, "--duration", str(duration), "--json", *extra)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)["joints"]


def assert_same_metrics(ros_joints, sim_joints):
    for ros_joint, sim_joint in zip(ros_joints, sim_joints, strict=True):
        for key, expected in sim_joint.items():
            if isinstance(expected, float):
                assert ros_joint[key] == pytest.approx(expected, rel=1e-6, abs=1e-12), (ros_joint["name"], key)
            else:
                assert ros_joint[key] == expected, (ros_joint["name"], key)


def one_line_error(result, *needles):
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip() and ": warning: " not in line]
    assert len(lines) == 1, result.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


# --- 1. ROS domains ----------------------------------------------------------------------------------
def _hold_in_child(domain: int) -> subprocess.Popen:
    """Another process that reserved ``domain`` (as another vsc-ros run does) until told to stop."""
    child = subprocess.Popen([sys.executable, "-c", (
        "import sys; from vsc_ros.orchestration import domain as ros_domain\n"
        f"with ros_domain.reserved_domain({domain}):\n"
        "    print('held', flush=True); sys.stdin.read()")],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=clean_env())
    assert child.stdout.readline().strip() == "held"
    return child


def test_free_domains_are_never_shared(monkeypatch):
    """A free domain is one no other run reserved and no participant uses (its discovery port is bound)."""
    monkeypatch.setattr(ros_domain, "AUTO_DOMAINS", range(190, 193))
    holder = _hold_in_child(190)
    participant = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # a DDS participant 0 on domain 191
    participant.bind(("0.0.0.0", ros_domain.discovery_port(191, 0)))
    try:
        assert ros_domain.holder(190) == holder.pid and ros_domain.participants(191) == 1
        for _ in range(5):
            with ros_domain.reserved_domain(None, environ={}) as domain:
                assert domain == 192
        with ros_domain.reserved_domain(None, environ={}):
            with pytest.raises(ros_domain.DomainError, match="no free ROS domain among 190-192"):
                with ros_domain.reserved_domain(None, environ={}):
                    pass
        with pytest.raises(ros_domain.DomainError, match=rf"ROS domain 190 \(--domain-id\) is in use by another "
                                                         rf"vsc-ros run \(pid {holder.pid}\)"):
            with ros_domain.reserved_domain(190, environ={}):
                pass
        with ros_domain.reserved_domain(None, environ={"ROS_DOMAIN_ID": "191"}) as domain:  # exported: respected
            assert domain == 191
    finally:
        participant.close()
        holder.communicate("")
    with ros_domain.reserved_domain(190, environ={}) as domain:  # released when its holder is gone
        assert domain == 190


@pytest.mark.ros
def test_second_run_on_a_busy_domain_is_refused_and_the_first_is_unharmed(tmp_path):
    """The issue's collision: two runs with --domain-id 175 at once. The second is refused (naming the
    first); the first records exactly what it published, and its metrics equal the ROS-free simulation's."""
    first = start_vsc("run", "tvsc_two_link", "--duration", "1", "--out", str(tmp_path / "A"), "--json",
                      "--no-figures", "--domain-id", "175")
    assert wait_for(lambda: (tmp_path / "A" / "log").is_dir() or first.poll() is not None)
    second = vsc("run", "tvsc_two_link", "--duration", "1", "--out", str(tmp_path / "B"), "--json",
                 "--no-figures", "--domain-id", "175")
    one_line_error(second, "ROS domain 175 (--domain-id) is in use by another vsc-ros run", f"pid {first.pid}")
    assert not (tmp_path / "B").exists()
    stdout, stderr = first.communicate(timeout=120)
    assert first.returncode == 0, stderr
    report = json.loads(stdout)
    assert report["domain_id"] == 175
    assert report["counts"]["/joint_states"]["published"] == report["counts"]["/joint_states"]["recorded"] >= 1000
    assert_same_metrics(report["joints"], simulate_joints("tvsc_two_link", 1.0))


@pytest.mark.ros
def test_runs_get_free_domains_and_respect_an_exported_one(tmp_path):
    auto = [start_vsc("run", "tvsc_two_link", "--duration", "0.3", "--out", str(tmp_path / name), "--json",
                      "--no-figures") for name in ("a", "b")]
    exported = start_vsc("run", "tvsc_two_link", "--duration", "0.3", "--out", str(tmp_path / "c"), "--json",
                         "--no-figures", env=clean_env(ROS_DOMAIN_ID="199"))
    reports = []
    for process in [*auto, exported]:
        stdout, stderr = process.communicate(timeout=120)
        assert process.returncode == 0, stderr
        reports.append(json.loads(stdout))
    domains = [r["domain_id"] for r in reports]
    assert domains[2] == 199
    assert len(set(domains)) == 3 and all(d in ros_domain.AUTO_DOMAINS for d in domains[:2]), domains
    expected = simulate_joints("tvsc_two_link", 0.3)
    for report in reports:
        assert_same_metrics(report["joints"], expected)


@pytest.mark.parametrize("args,env,needle", [
    (["run", "tvsc_two_link", "--no-record", "--domain-id", "-1"], {}, "--domain-id must be 0-232, got -1"),
    (["run", "tvsc_two_link", "--no-record", "--domain-id", "300"], {}, "above 232 they pass 65535"),
    (["run", "tvsc_two_link", "--no-record"], {"ROS_DOMAIN_ID": "233"}, "ROS_DOMAIN_ID (exported) must be 0-232"),
    (["run", "tvsc_two_link", "--no-record"], {"ROS_DOMAIN_ID": "abc"}, "must be an integer"),
    (["bench", "ros", "--domain-id", "300"], {}, "--domain-id must be 0-232"),
])
def test_domain_ids_out_of_range_are_refused(args, env, needle, tmp_path):
    result = vsc(*args, env=clean_env(TMPDIR=str(tmp_path), **env))
    one_line_error(result, needle)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.ros
def test_bench_ros_runs_on_the_domain_given():
    domain = next(_domains)
    result = vsc("bench", "ros", "--duration", "0.3", "--samples", "100", "--domain-id", str(domain), "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["domain_id"] == domain
    assert report["realtime"]["steps"] == report["lockstep"]["steps"] == 300


@pytest.mark.ros
def test_a_foreign_graph_on_the_domain_stops_the_run(tmp_path):
    """A process outside the run publishing effort_command on its domain (as another run's controller
    would): the plant refuses to run on a shared graph instead of taking commands from both. (6 s of wall
    time, realtime: DDS discovery of a participant that was there first took over 3 s here at times.)"""
    domain = next(_domains)
    harness = Harness(domain, tmp_path)
    try:
        harness.node.create_publisher(JointState, topics.EFFORT_COMMAND, topics.sample_qos())
        harness.spin_for(0.5)
        result = vsc("run", "tvsc_two_link", "--mode", "realtime", "--duration", "6", "--no-record", "--json",
                     "--domain-id", str(domain),
                     env=clean_env(TMPDIR=str(tmp_path)))
    finally:
        harness.close()
    error = one_line_error(result, f"another ROS graph shares domain {domain}", "2 publishers of /effort_command")
    assert "node plant_sim exited" in error
    assert f"ROS domain {domain} (--domain-id) already has" in result.stderr  # warned first
    logs = Path(error.rsplit("logs in ", 1)[1].rstrip(")"))  # a failed run keeps its logs, and names them
    assert logs.parent == tmp_path and "another ROS graph" in (logs / "plant_sim.err").read_text()


# --- 2. parameters given to a node -----------------------------------------------------------------
def run_node_until_exit(executable: str, tmp_path, parameters: dict | None, *args, timeout=30.0):
    """Start a node with the shipped scenario file plus ``parameters`` (a second --params-file);
    returns (exit code, stderr) once it exits, or None if it still runs after ``timeout``."""
    command = [sys.executable, "-m", f"vsc_ros.ros.nodes.{executable}", "--ros-args", "--params-file", str(CONFIG)]
    if parameters is not None:
        path = tmp_path / "mine.yaml"
        path.write_text(yaml.safe_dump({"/**": {"ros__parameters": parameters}}))
        command += ["--params-file", str(path)]
    process = subprocess.Popen(command + list(args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env=graph_env(next(_domains)))
    try:
        _, stderr = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.send_signal(signal.SIGINT)
        process.communicate(timeout=10)
        return None
    return process.returncode, stderr


@pytest.mark.ros
@pytest.mark.parametrize("parameters,needle", [
    ({"betta": [60, 60]}, "unknown parameter 'betta' (did you mean 'sliding_mode.beta'?)"),
    ({"sliding_mode": {"betta": [60.0, 60.0]}}, "unknown parameter 'sliding_mode.betta' (did you mean "
                                                "'sliding_mode.beta'?)"),
    ({"stale_period": 5}, "unknown parameter 'stale_period' (did you mean 'stale_periods'?)"),
    ({"sliding_mode": {"beta": "sixty"}}, "sliding_mode.beta must be a number, got 'sixty'"),
    ({"sliding_mode": {"beta": [-1.0, 60.0]}}, "sliding_mode.beta must be > 0.0, got -1.0"),
    ({"duration": 1.0005}, "not a whole number of control periods"),
    ({"stale_periods": 1.5}, "tvsc_controller: parameter stale_periods must be an integer, got 1.5"),
    ({"stale_periods": 0}, "tvsc_controller: parameter stale_periods must be >= 1, got 0"),
    ({"stale_action": "brake"}, "tvsc_controller: parameter stale_action must be one of ['zero', 'hold'], got 'brake'"),
    ({"mode": "fast"}, "tvsc_controller: parameter mode must be one of ['lockstep', 'realtime'], got 'fast'"),
])
def test_a_node_refuses_unknown_or_invalid_parameters_in_one_line(tmp_path, parameters, needle):
    outcome = run_node_until_exit("tvsc_controller", tmp_path, parameters)
    assert outcome is not None, "tvsc_controller ran with the bad parameter"
    code, stderr = outcome
    assert code == 1 and "Traceback" not in stderr, stderr
    lines = [line for line in stderr.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and needle in lines[0], stderr


@pytest.mark.ros
@pytest.mark.parametrize("executable", ["tvsc_controller", "plant_sim"])
def test_a_loop_node_refuses_a_cpu_it_may_not_run_on_in_one_line(tmp_path, executable):
    """cpu_affinity (realtime scheduling of the plant and the controller) names a CPU of this machine: one beyond
    what this process may use is refused at start, naming the allowed ones."""
    beyond = max(os.sched_getaffinity(0)) + 1
    outcome = run_node_until_exit(executable, tmp_path, {"cpu_affinity": beyond})
    assert outcome is not None, f"{executable} ran with cpu_affinity {beyond}"
    code, stderr = outcome
    assert code == 1 and "Traceback" not in stderr, stderr
    lines = [line for line in stderr.strip().splitlines() if line.strip()]
    allowed = ", ".join(map(str, sorted(os.sched_getaffinity(0))))
    assert len(lines) == 1 and lines[0] == (f"{executable}: cpu_affinity {beyond} is not a CPU this process may run "
                                            f"on (allowed: {allowed}; -1 for any)"), stderr


@pytest.mark.ros
def test_a_node_takes_what_simulate_takes(tmp_path):
    """Integers for doubles ([60, 60], duration 1) as vsc-ros simulate takes them, and a user's own scenario
    name: the node runs with the converted values."""
    domain = next(_domains)
    harness = Harness(domain, tmp_path)
    path = tmp_path / "ints.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": {
        **yaml.safe_load(CONFIG.read_text())["/**"]["ros__parameters"],
        "scenario": "my_own_arm", "duration": 1, "sliding_mode": {"beta": [60, 60], "c": [4, 3]}}}}))
    process = harness.start("tvsc_controller", "--params-file", str(path))
    try:
        client = AsyncParameterClient(harness.node, "tvsc_controller")
        assert client.wait_for_services(timeout_sec=DISCOVERY_S + 10), process.stderr()
        future = client.get_parameters(["sliding_mode.beta", "duration", "scenario"])
        harness.spin_until(future.done, 10.0, "get_parameters")
        beta, duration, scenario = (v for v in future.result().values)
        assert list(beta.double_array_value) == [60.0, 60.0] and duration.double_value == 1.0
        assert scenario.string_value == "my_own_arm"
    finally:
        complaints = harness.close()
    assert not complaints, complaints


@pytest.mark.ros
def test_user_scenario_file_runs_through_ros(tmp_path):
    """Issue 8, 6: `vsc-ros run my_arm.yaml` failed in the nodes with "unknown scenario 'myarm'"."""
    written = vsc("params", "tvsc_two_link", "--set", "beta=60", "--yaml")
    document = yaml.safe_load(written.stdout)
    document["/**"]["ros__parameters"]["scenario"] = "myarm"
    mine = tmp_path / "my_arm.yaml"
    mine.write_text(yaml.safe_dump(document))
    result = vsc("run", str(mine), "--duration", "0.3", "--out", str(tmp_path / "bag"), "--json", "--no-figures")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["scenario"] == "myarm"
    assert_same_metrics(report["joints"], simulate_joints(str(mine), 0.3))


# --- 11. descriptors -------------------------------------------------------------------------------
@pytest.mark.ros
def test_array_parameters_describe_their_bounds(tmp_path):
    harness = Harness(next(_domains), tmp_path)
    process = harness.start("tvsc_controller")
    try:
        client = AsyncParameterClient(harness.node, "tvsc_controller")
        assert client.wait_for_services(timeout_sec=DISCOVERY_S + 10), process.stderr()
        future = client.describe_parameters(["sliding_mode.boundary_layer", "table.step_deg", "table.interpolation"])
        harness.spin_until(future.done, 10.0, "describe_parameters")
        boundary, step, interpolation = future.result().descriptors
    finally:
        complaints = harness.close()
    assert not complaints, complaints
    assert boundary.additional_constraints == "every element > 0 and <= 10000"
    assert not boundary.floating_point_range  # a range is for one scalar
    assert step.additional_constraints == ">= 0.01 and <= 180"
    assert [(r.from_value, r.to_value) for r in step.floating_point_range] == [(0.01, 180.0)]
    assert interpolation.additional_constraints == "one of: nearest, linear"


# --- 8. one run length, the plant's -----------------------------------------------------------------
@pytest.mark.ros
def test_the_trajectory_follows_the_plants_run_length(tmp_path):
    """`ros2 run` style: the plant given -p duration:=0.6, the trajectory node -p duration:=0.3. The
    trajectory node follows the plant (and says so), so the lockstep run completes all 600 steps
    instead of waiting for references after 0.3 s."""
    harness = Harness(next(_domains), tmp_path)
    try:
        controller = harness.start("tvsc_controller")
        trajectory = harness.start("trajectory_publisher", "-p", "duration:=0.3", "-p", "use_sim_time:=true")
        plant = harness.start("plant_sim", "-p", "duration:=0.6", "-p", "start_timeout:=30.0",
                              "-p", "command_timeout:=5.0")
        code = plant.popen.wait(timeout=120)
        assert code == 0, plant.stderr()
        report = next(json.loads(line.split(" ", 1)[1]) for line in plant.stdout().splitlines()
                      if line.startswith("VSC_ROS_REPORT"))
        assert report["timing"]["steps"] == 600
        assert "run length 0.6 s from the plant (own parameter 0.3 s): following the plant" \
            in trajectory.stderr()
        # started by hand, the controller ends with the run (plant_sim/finished), status 0, not before
        assert controller.popen.wait(timeout=30) == 0, controller.stderr()
        assert "plant_sim finished the run: this node ends too" in controller.stderr()
    finally:
        complaints = harness.close()
    assert not complaints, complaints


@pytest.mark.ros
def test_a_controller_refuses_a_plant_on_another_period(tmp_path):
    harness = Harness(next(_domains), tmp_path)
    try:
        controller = harness.start("tvsc_controller", "-p", "control_period:=0.002")
        controller.expect_failure = True
        plant = harness.start("plant_sim", "-p", "start_timeout:=30.0")
        plant.expect_failure = True  # stopped while it waits for a graph that never forms
        assert controller.popen.wait(timeout=60) == 1
        assert ("tvsc_controller: plant_sim runs at control_period 0.001 s, this controller was built for "
                "0.002 s" in controller.stderr())
    finally:
        harness.close()


# --- 9, 10. no leaks: node lives tied to the bring-up, logs with the run, warnings throttled ---------
def _children(pid: int) -> list[int]:
    found = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
    return sorted(int(p) for p in found)


def _alive(pid: int) -> bool:
    try:
        return "\nState:\tZ" not in Path(f"/proc/{pid}/status").read_text()  # a zombie has exited
    except FileNotFoundError:
        return False


@pytest.mark.ros
def test_kill_9_of_vsc_ros_run_takes_every_node_with_it(tmp_path):
    bag = tmp_path / "bag"
    run = start_vsc("run", "tvsc_two_link", "--duration", "60", "--out", str(bag), "--no-figures")
    nodes = []
    try:
        assert wait_for(lambda: any(bag.glob("*.mcap")) and open_bag(bag).message_count > 500, 60)
        nodes = _children(run.pid)
        assert len(nodes) == 4, nodes
        groups = {os.getpgid(pid) for pid in nodes}
        assert len(groups) == 1 and os.getpgid(run.pid) not in groups  # a process group of their own
        run.kill()
        run.wait()
        assert wait_for(lambda: not any(_alive(pid) for pid in nodes), 30), \
            f"nodes still running after kill -9 of vsc-ros run: {[p for p in nodes if _alive(p)]}"
    finally:
        for pid in nodes:  # never leave a node behind, even when the test fails
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        reap(run)
    recorded = open_bag(bag)
    assert recorded.closed  # the recorder took the parent-death SIGTERM as an orderly shutdown
    assert recorded.topics["/joint_states"].count > 100


@pytest.mark.ros
def test_logs_live_with_the_run_and_refused_runs_leave_nothing(tmp_path):
    tmp, home = tmp_path / "tmp", tmp_path / "home"
    tmp.mkdir()
    home.mkdir()
    env = clean_env(TMPDIR=str(tmp), HOME=str(home))  # rcl writes to $HOME/.ros/log unless told otherwise
    out = tmp_path / "run"
    result = vsc("run", "tvsc_two_link", "--duration", "0.2", "--out", str(out), "--no-figures", env=env)
    assert result.returncode == 0, result.stderr
    assert f"node logs: {out / 'log'}" in result.stdout
    logs = {p.name for p in (out / "log").iterdir()}
    assert {f"{node}.{kind}" for node in ("plant_sim", "tvsc_controller", "trajectory_publisher", "mcap_recorder")
            for kind in ("out", "err")} <= logs
    assert len([name for name in logs if name.endswith(".log")]) == 4  # rcl's own log file of each node
    assert open_bag(out).closed and (out / "metadata.yaml").is_file()
    assert vsc("run", "tvsc_two_link", "--duration", "0.2", "--no-record", env=env).returncode == 0
    existing_file = tmp_path / "a_file"
    existing_file.write_text("mine")
    not_empty = tmp_path / "not_empty"
    not_empty.mkdir()
    (not_empty / "keep").write_text("mine")
    for args, needle in [(["--set", "beta=-3"], "beta"),
                         (["--duration", "0.0004"], "shorter than one control period (0.001 s)"),
                         (["--duration", "1.0005"], "not a whole number of control periods"),
                         (["--set", "plant.load=paper"], "plant.load acts only with arm puma560"),
                         (["--out", str(existing_file)], "exists and is not a directory"),
                         (["--out", str(not_empty)], "exists and is not empty"),
                         (["--out", str(existing_file / "bag")], "is not a directory")]:
        one_line_error(vsc("run", "tvsc_two_link", "--out", str(tmp_path / "refused"), *args, env=env), needle)
    assert list(tmp.iterdir()) == [] and list(home.iterdir()) == []
    assert not (tmp_path / "refused").exists()
    assert existing_file.read_text() == "mine" and [p.name for p in not_empty.iterdir()] == ["keep"]


@pytest.mark.ros
def test_repeated_warnings_are_throttled_and_counted(tmp_path):
    """A controller flipping between stale and fresh state (a state every 10 ms, stale after 2 ms) wrote
    two lines per flip; now at most one per second per message, and the flips are in the diagnostics."""
    harness = Harness(next(_domains), tmp_path)
    try:
        process = harness.start("tvsc_controller", "-p", "mode:=realtime", "-p", "stale_periods:=2")
        link = ControllerLink(harness)
        link.wait_connected()
        started = time.monotonic()
        for k in range(300):
            link.state_pub.publish(state_msg(k, moving_q(k)))
            harness.spin_for(0.01)
        _, values = harness.wait_diagnostics("tvsc_controller", lambda s, v: int(v["stale_events"]) >= 50,
                                             after=started, timeout=5.0, what="stale_events counted")
        elapsed = time.monotonic() - started
        lines = [line for line in process.stderr().splitlines()
                 if "no joint_states for more than" in line or "fresh again" in line]
        assert 2 <= len(lines) <= 2 * (elapsed + 2), (len(lines), elapsed, int(values["stale_events"]))
    finally:
        complaints = harness.close()
    assert not complaints, complaints
