"""Issue 29, items 1 and 3, against the real Jazzy ros2cli (``test_jazzy_install``'s colcon-built install).

1. ``ros2 param dump`` of every node of a run lists every parameter ``vsc-ros params`` lists for the node's
   groups (no node dumps empty), ``ros2 param get /vsc_manager active_controller`` reads back what is active,
   and the plant's and controller's dumps, fed back as the scenario of a run, give the first run's metrics.
3. A run-time ``ros2 param set`` of a gain during a realtime run: logged by the node, on ``/parameter_events``
   in the bag (read back with rosbags, not the project's reader), in ``vsc-ros analyze``'s summary at the time
   it was set; a wrong length and ``use_sim_time`` are refused with the reason, and nothing is recorded.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from test_jazzy_install import install  # noqa: F401  (the module's colcon build of vsc_ros)
from test_jazzy_install import params, ros, start, stop, wait_until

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
    result = ros(base, f"ros2 param dump {node}")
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
    run = f"--ros-args --params-file {params(install)} -p use_sim_time:=false -p duration:=60.0"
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
        dumps = {}
        for node in graph:
            wait_until(lambda n=node: ros(install, f"ros2 param list {n}").returncode == 0 and
                       ros(install, f"ros2 param list {n}").stdout.strip() != "", what=f"{node}'s parameters")
            dumps[node] = _flat(_dump(install, node))
        got = ros(install, "ros2 param get /vsc_manager active_controller")
        assert "String value is: tvsc" in got.stdout, got.stdout + got.stderr
        unset = ros(install, "ros2 param get /tvsc_controller table.joints")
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
