"""Issue 29, items 1 and 3, against the real Jazzy ros2cli (``test_jazzy_install``'s colcon-built install).

1. ``ros2 param dump`` of every node of a run lists every parameter ``vsc-ros params`` lists for the node's
   groups (no node dumps empty), ``ros2 param get /vsc_manager active_controller`` reads back what is active,
   and the plant's and controller's dumps start those nodes again with every parameter as dumped (`--params-file`) and,
   as the scenario of a lockstep run, give the first run's metrics.
3. A run-time ``ros2 param set`` of a gain during a realtime run: logged by the node, on ``/parameter_events``
   in the bag (read back with rosbags, not the project's reader), in ``vsc-ros analyze``'s summary at the time
   it was set; a wrong length and ``use_sim_time`` are refused with the reason, and nothing is recorded.
"""
from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from helpers import reap
from test_jazzy_install import install  # noqa: F401  (the module's colcon build of vsc_ros)
from test_jazzy_install import PARAM_OPTIONS, params, ros, start, stop, wait_until

VSC_ROS = str(Path(sys.executable).parent / "vsc-ros")
REPO = Path(__file__).resolve().parents[1]
SCENARIO = "tvsc_two_link"


def _vsc_ros(*arguments, timeout=300) -> subprocess.CompletedProcess:
    import os
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([VSC_ROS, *arguments], capture_output=True, text=True, timeout=timeout, env=env, cwd=REPO)


def _listed(scenario: str) -> list[str]:
    """The parameter names ``vsc-ros params`` lists for ``scenario`` (its first column)."""
    result = _vsc_ros("params", scenario)
    assert result.returncode == 0, result.stderr
    return [line.split()[0] for line in result.stdout.splitlines() if line.strip()]


def _dump(base, node: str) -> dict:
    result = ros(base, f"ros2 param dump {PARAM_OPTIONS} {node}")
    assert result.returncode == 0, result.stdout + result.stderr
    document = yaml.safe_load(result.stdout)
    return document[node]["ros__parameters"]


def _flat(tree: dict, prefix: str = "") -> dict:
    """ros2 param dump nests dotted names (``sliding_mode: {beta: ...}``): back to ``sliding_mode.beta``."""
    flat = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            flat.update(_flat(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


@pytest.mark.ros
def test_every_node_dumps_every_parameter_and_the_dump_starts_the_same_run(install, tmp_path):  # noqa: F811
    # 600 s: the graph lives until stopped below. With 60 s it ended before the last CLI here (ten ros2 CLIs of
    # seconds each beside a 1 kHz graph on 2 cores: "Node not found" for a controller that had ended with its plant)
    run = f"--ros-args --params-file {params(install)} -p use_sim_time:=false -p duration:=600.0"
    realtime = "-p mode:=realtime"
    bag = tmp_path / "bag"
    graph = {"/tvsc_controller": start(install, f"ros2 run vsc_ros tvsc_controller {run} {realtime}",
                                       tmp_path / "controller.log"),
             "/trajectory_publisher": start(install, f"ros2 run vsc_ros trajectory_publisher {run}",
                                            tmp_path / "trajectory.log"),
             "/plant_sim": start(install, f"ros2 run vsc_ros plant_sim {run} {realtime} -p wait_for_recorder:=false",
                                 tmp_path / "plant.log"),
             "/mcap_recorder": start(install, f"ros2 run vsc_ros mcap_recorder --ros-args -p bag_dir:={bag}",
                                     tmp_path / "recorder.log"),
             # the manager alone on its own namespace-free name: unconfigured, it runs nothing
             "/vsc_manager": start(install, f"ros2 run vsc_ros vsc_manager {run} -p controllers:=[tvsc,model_smc]",
                                   tmp_path / "manager.log")}
    listed = _listed(SCENARIO)
    groups = {"/plant_sim": None, "/vsc_manager": None, "/tvsc_controller": {"sliding_mode", "table", "puma560"},
              "/trajectory_publisher": {"reference", "puma560"}, "/mcap_recorder": set()}
    try:
        dumps, raw_dumps = {}, {}
        for node in graph:
            wait_until(lambda n=node: ros(install, f"ros2 param list {n}").returncode == 0 and
                       ros(install, f"ros2 param list {n}").stdout.strip() != "", what=f"{node}'s parameters")
            raw_dumps[node] = ros(install, f"ros2 param dump {PARAM_OPTIONS} {node}").stdout
            dumps[node] = _flat(yaml.safe_load(raw_dumps[node])[node]["ros__parameters"])
        got = ros(install, f"ros2 param get {PARAM_OPTIONS} /vsc_manager active_controller")
        assert "String value is: tvsc" in got.stdout, got.stdout + got.stderr
        unset = ros(install, f"ros2 param get {PARAM_OPTIONS} /tvsc_controller table.joints")
        assert "String values are: []" in unset.stdout or "[]" in unset.stdout, unset.stdout + unset.stderr
    finally:
        for process in graph.values():
            stop(process)
    empty = [node for node, dump in dumps.items() if not dump]
    assert empty == [], empty
    for node, dump in dumps.items():
        if node == "/mcap_recorder":
            continue   # no scenario parameters: its own only (checked below)
        # montecarlo.vary is the study's (vsc-ros montecarlo), no node's group
        wanted = [name for name in listed if "." not in name or (name.split(".", 1)[0] in groups[node] if groups[node]
                  is not None else not name.startswith("montecarlo."))]
        missing = [name for name in wanted if name not in dump]
        assert missing == [], (node, missing)
    assert {"bag_dir", "topics", "controller", "take_interval"} <= set(dumps["/mcap_recorder"])
    # unset optionals: an empty value of their type, not missing
    assert dumps["/tvsc_controller"]["table.file"] == "" and dumps["/tvsc_controller"]["table.joints"] == []

    # the raw dumps as --params-file: each node starts with every parameter as dumped (own ones, empty ones too)
    for node, executable in (("/plant_sim", "plant_sim"), ("/tvsc_controller", "tvsc_controller")):
        dumped = tmp_path / f"{executable}_dump.yaml"
        dumped.write_text(raw_dumps[node])
        process = start(install, f"ros2 run vsc_ros {executable} --ros-args --params-file {dumped}",
                        tmp_path / f"{executable}_again.log")
        try:
            wait_until(lambda n=node: ros(install, f"ros2 param list {n}").stdout.strip() != "",
                       what=f"{node} started from its dump")
            again = _flat(_dump(install, node))
        finally:
            stop(process)
        assert again == dumps[node], {k: (dumps[node].get(k), again.get(k)) for k in set(again) | set(dumps[node])
                                      if again.get(k) != dumps[node].get(k)}

    # the plant's and the controller's dumps as the scenario of a lockstep run: the same run
    from vsc_ros.scenarios.schema import PARAMETERS
    fed = {name: value for dump in (dumps["/plant_sim"], dumps["/tvsc_controller"]) for name, value in dump.items()
           if name in PARAMETERS}
    fed["duration"] = 1.0
    fed["scenario"] = "from_dump"
    scenario = tmp_path / "from_dump.yaml"
    scenario.write_text(yaml.safe_dump({"/**": {"ros__parameters": fed}}))
    first = _vsc_ros("run", SCENARIO, "--duration", "1", "--out", str(tmp_path / "first"), "--no-figures", "--json")
    again = _vsc_ros("run", str(scenario), "--out", str(tmp_path / "again"), "--no-figures", "--json")
    assert first.returncode == 0 and again.returncode == 0, first.stderr[-2000:] + again.stderr[-2000:]
    a, b = json.loads(first.stdout)["joints"], json.loads(again.stdout)["joints"]
    for joint_a, joint_b in zip(a, b, strict=True):
        for key, value in joint_a.items():
            if isinstance(value, float):
                assert joint_b[key] == pytest.approx(value, abs=1e-9, rel=0), (key, joint_a, joint_b)
            else:
                assert joint_b[key] == value, key


def _jazzy(domain: int, command: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """``command`` with the real Jazzy ros2cli on ``domain`` (no vsc_ros needed: it talks to the run's nodes)."""
    import os
    import shlex

    from test_jazzy_install import ROS2
    prefix = Path(ROS2).parent
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "ROS_DOMAIN_ID")}
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               AMENT_PREFIX_PATH=str(prefix.parent),
               PATH=os.pathsep.join([str(prefix), env.get("PATH", "")]))
    for _attempt in range(3):
        result = subprocess.run(shlex.split(command), capture_output=True, text=True, timeout=timeout, env=env)
        # the CLI's own discovery, not the node's answer: on 2 cores under load it misses the node at times
        if not any(miss in result.stderr + result.stdout for miss in ("Node not found", "Wait for service timed out")):
            break
    return result


@pytest.mark.ros
def test_a_gain_set_during_a_realtime_run_is_logged_recorded_and_analysed_and_a_wrong_one_refused(tmp_path):
    import os
    import re

    import helpers
    from rosbags.highlevel import AnyReader
    from test_jazzy_install import pytestmark as needs_ros2  # noqa: F401 (skips where there is no ros2)

    from vsc_ros.orchestration.domain import reserved_domain

    with reserved_domain(environ=helpers.without_domain_id()) as domain:
        pass   # a free domain, handed to the run (which reserves it again)
    bag = tmp_path / "bag"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    # 30 s: four ros2 CLIs (seconds each to start and find the node on 2 cores, asked again when they miss it)
    # before the run ends; at 10 s a full-suite rehearsal once ran out (2026-12-24: "Node not found")
    run = subprocess.Popen([VSC_ROS, "run", SCENARIO, "--mode", "realtime", "--duration", "30", "--domain-id",
                            str(domain), "--out", str(bag), "--no-figures",
                            # three ros2 CLIs beside the graph on 2 cores may starve it: judged by what it records
                            "--allow-degraded"], stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True, env=env, cwd=REPO)
    try:
        # the progress line's "simulated   1.00 / 30.00 s": the arm is 1 s into the run; ros2 param set takes a
        # second to find the node
        seen = ""
        while "simulated   1.00" not in seen:
            char = run.stdout.read(1)
            assert char, seen
            seen += char
        from concurrent.futures import ThreadPoolExecutor

        before = time.time_ns()
        set_param = f"ros2 param set {PARAM_OPTIONS} /tvsc_controller"
        accepted = _jazzy(domain, f'{set_param} sliding_mode.beta "[60.0, 60.0]"')
        after = time.time_ns()
        assert "Set parameter successful" in accepted.stdout, accepted.stdout + accepted.stderr
        # the refusals at once (a ros2 CLI takes seconds to start and find the node on 2 cores); duration: the
        # plant owns the run length, the controller would ignore it
        with ThreadPoolExecutor(3) as pool:
            wrong, clock, length = pool.map(lambda command: _jazzy(domain, command), [
                f'{set_param} sliding_mode.beta "[1.0, 2.0, 3.0]"', f"{set_param} use_sim_time true",
                f"{set_param} duration 20.0"])
        said = wrong.stdout + wrong.stderr
        assert "Setting parameter failed: sliding_mode.beta needs 2 values (one per joint) or one, got 3" in said, said
        said = clock.stdout + clock.stderr
        assert "Setting parameter failed: use_sim_time is fixed for the whole run" in said, said
        said = length.stdout + length.stderr
        assert "Setting parameter failed: duration: the plant owns the run length" in said, said
        rest, _ = run.communicate(timeout=120)
    finally:
        reap(run)
    assert run.returncode == 0, seen + rest
    # logged by the node: one info line, name, old -> new
    logs = "".join(path.read_text(errors="replace") for path in (bag / "log").iterdir() if path.is_file())
    lines = re.findall(r"\[INFO\] \[(\d+\.\d+)\] \[tvsc_controller\]: parameter sliding_mode\.beta: "
                       r"\[45\.0, 45\.0\] -> \[60\.0, 60\.0\]", logs)
    assert lines, logs[-3000:]
    logged_ns = round(float(lines[0]) * 1e9)
    assert before - 50_000_000 <= logged_ns <= after, (before, logged_ns, after)
    assert "1.0, 2.0, 3.0" not in logs and "use_sim_time: False -> True" not in logs
    # in the bag, read with rosbags: one change, on the controller, the new value; the refused ones left nothing
    with AnyReader([bag]) as reader:
        events = [reader.deserialize(raw, connection.msgtype) for connection, _, raw in
                  reader.messages([c for c in reader.connections if c.topic == "/parameter_events"])]
        states = [connection for connection in reader.connections if connection.topic == "/joint_states"]
        first = next(reader.messages(states))
        t0_ns = reader.deserialize(first[2], first[0].msgtype).header.stamp
        t0_ns = t0_ns.sec * 1_000_000_000 + t0_ns.nanosec
    changed = [(event.node, p.name, list(p.value.double_array_value)) for event in events
               for p in event.changed_parameters]
    assert changed == [("/tvsc_controller", "sliding_mode.beta", [60.0, 60.0])], changed
    # analyze: the line, at the time it was set on the run's clock (the first state's stamp is t = 0)
    analysed = _vsc_ros("analyze", str(bag), "--no-figures", "--allow-degraded")
    assert analysed.returncode == 0, analysed.stderr
    line = re.search(r"t = (\d+\.\d+) s /tvsc_controller sliding_mode\.beta \[45\.0, 45\.0\] -> \[60\.0, 60\.0\]",
                     analysed.stdout)
    assert line, analysed.stdout
    set_at = (logged_ns - t0_ns) / 1e9
    print(f"\nset at t = {set_at:.3f} s (node log), analyze: t = {line.group(1)} s")
    assert abs(float(line.group(1)) - set_at) < 0.2
    as_json = json.loads(_vsc_ros("analyze", str(bag), "--no-figures", "--json", "--allow-degraded").stdout)
    as_json = as_json["parameter_changes"]
    assert [(c["node"], c["name"], c["old"], c["new"]) for c in as_json] == [
        ("/tvsc_controller", "sliding_mode.beta", [45.0, 45.0], [60.0, 60.0])]
    assert abs(as_json[0]["t_s"] - set_at) < 0.2


def test_a_change_that_would_not_act_is_refused_with_the_schema_reason():
    """ScenarioParameters.merged, the check every node's parameter callback runs: ``table.step_deg`` while the
    tables come from ``table.file`` and a step reference's angles on a sinusoid run would be accepted and ignored;
    they are refused with the reason. One that acts (``table.step_deg`` with built tables) passes."""
    from rclpy.parameter import Parameter

    from vsc_ros import scenarios
    from vsc_ros.ros.params import ScenarioParameters

    params = scenarios.load(SCENARIO)
    with_file = dict(params, **{"table.file": "/tmp/tables.npz"})
    with pytest.raises(ValueError, match="the tables come from table.file /tmp/tables.npz: a change would not act"):
        ScenarioParameters.merged(with_file, [Parameter("table.step_deg", Parameter.Type.DOUBLE, 5.0)])
    with pytest.raises(ValueError, match="reference.initial_deg acts only with reference.type step"):
        ScenarioParameters.merged(params, [Parameter("reference.initial_deg", Parameter.Type.DOUBLE_ARRAY,
                                                     [1.0, 2.0])])
    assert ScenarioParameters.merged(params, [Parameter("table.step_deg", Parameter.Type.DOUBLE, 5.0)])[
        "table.step_deg"] == 5.0


def test_an_empty_value_counts_as_unset_and_a_value_as_a_value():
    """What a dump of an unset optional holds ('' or []) is unset when fed back; an empty value of a parameter
    whose default is not empty is a value."""
    from vsc_ros.ros.params import is_empty
    from vsc_ros.scenarios.schema import PARAMETERS

    assert is_empty(PARAMETERS["table.file"], "") and is_empty(PARAMETERS["table.joints"], [])
    assert is_empty(PARAMETERS["table.joints"], [""]) and is_empty(PARAMETERS["sliding_mode.c"], [])
    assert not is_empty(PARAMETERS["table.file"], "t.npz") and not is_empty(PARAMETERS["sliding_mode.c"], [4.0])
    assert not is_empty(PARAMETERS["plant.engine"], "")   # default rk4: '' is a (wrong) value, checked as such
    assert not is_empty(PARAMETERS["duration"], 0.0)      # numbers are never empty
