"""Your own arm through the real Jazzy ``ros2 launch`` and ``ros2 run``: a scenario file of your own, a parameter
file and single overrides on top, the manager's controllers, and every process ending by itself.

The arm is the UR5 of ``example-robot-data`` (pinned in requirements.txt), a URDF no one here wrote, with
docs/examples/tvsc_ur5.yaml's settings. Expected values come from outside the launch: ``vsc-ros simulate`` of the
same scenario with the same values as ``--set`` (lockstep: equal metrics to 1e-9), and rcl's later-wins order
(scenario file, then ``params_file:=``, then ``set:=``) read back from the bag's ``run_info``.
"""
from __future__ import annotations

import json
import re
import subprocess
import sysconfig
import time
from pathlib import Path

import pytest
import yaml
from helpers import vsc
from test_jazzy_install import LAUNCH_TIMEOUT_S, ended, install, ros, start, stop  # noqa: F401  (install: the module's colcon build)
from test_jazzy_install import pytestmark as needs_ros2
from test_ros_run import assert_metrics_equal

from vsc_ros.bag.reader import open_bag

pytestmark = [pytest.mark.ros, needs_ros2]

REPO = Path(__file__).resolve().parents[1]
UR5 = "cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"
SIX = 6


def ur5_urdf() -> Path:
    path = Path(sysconfig.get_paths()["purelib"]) / UR5
    assert path.is_file(), f"{path}: pip install -r requirements.txt (example-robot-data)"
    return path


@pytest.fixture
def ur5_scenario(tmp_path) -> Path:
    document = yaml.safe_load((REPO / "docs" / "examples" / "tvsc_ur5.yaml").read_text())
    document["/**"]["ros__parameters"].update(urdf_file=str(ur5_urdf()), duration=0.5)
    path = tmp_path / "my_ur5.yaml"
    path.write_text(yaml.safe_dump(document))
    return path


def vsc_json(*args) -> dict:
    result = vsc(*args, "--json", timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout)


def launched(install, command: str, log: Path) -> str:  # noqa: F811  (install: the fixture's value)
    code = ended(start(install, command, log))
    text = log.read_text()
    assert code == 0, text[-4000:]
    assert "process has died" not in text, text[-4000:]
    return text


def last_run_info(bag: Path) -> dict:
    infos = [json.loads(msg.data) for _, _, msg in open_bag(bag).messages(["/run_info"])]
    assert infos, "no run_info in the bag"
    return infos[-1]


def test_own_ur5_file_with_params_file_and_set_runs_as_simulate_with_the_same_values(install, tmp_path,  # noqa: F811
                                                                                     ur5_scenario):
    params_file = tmp_path / "gains.yaml"
    params_file.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"sliding_mode": {
        "c": [5.0] * SIX, "beta": [60.0] * SIX}}}}))
    beta = "[" + ",".join(["70.0"] * SIX) + "]"
    bag = tmp_path / "bag"
    text = launched(install, f"ros2 launch vsc_ros vsc_scenario.launch.py scenario:={ur5_scenario} "
                             f"params_file:={params_file} 'set:=sliding_mode.beta={beta};duration=0.3' "
                             f"bag_dir:={bag}", tmp_path / "launch.log")
    assert re.search(r"\[plant_sim-\d+\]: process has finished cleanly", text), text[-3000:]
    info = last_run_info(bag)   # the file's c, set:='s beta over the file's 60, set:='s duration
    assert info["urdf_file"] == str(ur5_urdf())
    assert info["sliding_mode.c"] == [5.0] * SIX and info["sliding_mode.beta"] == [70.0] * SIX
    assert info["duration"] == 0.3
    analysis = vsc_json("analyze", str(bag), "--no-figures")
    assert analysis["samples"] == 300 and len(analysis["joints"]) == SIX
    simulated = vsc_json("simulate", str(ur5_scenario), "--set", f"sliding_mode.c=[{','.join(['5.0'] * SIX)}]",
                         "--set", f"sliding_mode.beta={beta}", "--duration", "0.3")
    assert_metrics_equal(analysis, simulated, rel=1e-9)


@pytest.mark.parametrize("arguments, line", [
    ("'set:=betta=1.0'", "unknown parameter 'betta'"),
    ("'set:=sliding_mode.beta=[1.0,2.0]'", "beta needs 6 values (one per joint) or one, got 2"),
    ("params_file:=/nonexistent/gains.yaml", "params_file /nonexistent/gains.yaml does not exist"),
    ("manager:=true controllers:=tvsc,nope", "controllers:= nope: not a registered controller"),
    ("controllers:=model_smc", "controllers:= is vsc_manager's: it needs manager:=true"),
])
def test_a_bad_override_fails_the_launch_with_one_line_before_any_node(install, tmp_path, ur5_scenario,  # noqa: F811
                                                                       arguments, line):
    result = ros(install, f"ros2 launch vsc_ros vsc_scenario.launch.py scenario:={ur5_scenario} {arguments} "
                          f"bag_dir:={tmp_path / 'bag'}", timeout=120)
    said = result.stdout + result.stderr
    assert result.returncode != 0, said
    errors = [text for text in said.splitlines() if "[ERROR]" in text]
    assert len(errors) == 1 and line in errors[0], said
    assert "process started" not in said and not (tmp_path / "bag").exists(), said


def test_manager_with_controllers_switches_by_ros2_param_set(install, tmp_path):  # noqa: F811
    """The README's ``ros2 param set /vsc_manager active_controller model_smc`` from the shipped launch file."""
    log = tmp_path / "launch.log"
    process = start(install, "ros2 launch vsc_ros vsc_scenario.launch.py scenario:=tvsc_two_link manager:=true "
                             "controllers:=tvsc,model_smc mode:=realtime record:=false allow_degraded:=true "
                             "duration:=8.0", log)
    try:
        deadline = time.monotonic() + 60
        answer = None
        while time.monotonic() < deadline and process.poll() is None:
            answer = ros(install, "ros2 param set /vsc_manager active_controller model_smc")
            if "Set parameter successful" in answer.stdout or "not loaded" in answer.stdout + answer.stderr:
                break
            time.sleep(1.0)
        assert answer is not None and "Set parameter successful" in answer.stdout, (
            (answer.stdout + answer.stderr) if answer else "", log.read_text()[-3000:])
        code = process.wait(timeout=LAUNCH_TIMEOUT_S)
    finally:
        stop(process)
    text = log.read_text()
    assert code == 0 and "process has died" not in text, text[-4000:]
    assert re.search(r"\[vsc_manager-\d+\]: process has finished cleanly", text), text[-3000:]


def test_ros2_run_by_hand_every_process_ends_by_itself_with_the_plant(install, tmp_path, ur5_scenario):  # noqa: F811
    """plant_sim, trajectory_publisher and tvsc_controller started by hand on one domain, lockstep: when the
    plant has run its 0.5 s, the other two end too (plant_sim/finished), all three with status 0."""
    run = f"--ros-args --params-file {ur5_scenario}"
    names = ("tvsc_controller", "trajectory_publisher", "plant_sim")
    processes = [start(install, f"ros2 run vsc_ros {name} {run}" + (" -p use_sim_time:=true"
                                                                    if name != "plant_sim" else ""),
                       tmp_path / f"{name}.log") for name in names]
    codes = []
    try:
        for process in processes:
            try:
                codes.append(process.wait(timeout=120))
            except subprocess.TimeoutExpired:
                codes.append(f"still running (stopped: {stop(process)})")
    finally:
        for process in processes:
            stop(process)
    logs = {name: (tmp_path / f"{name}.log").read_text() for name in names}
    assert codes == [0, 0, 0], {name: text[-2000:] for name, text in logs.items()}
    for name in names[:2]:
        assert "plant_sim finished the run: this node ends too" in logs[name], logs[name][-2000:]


def test_a_person_at_ros2_launch_reads_one_line_per_node_and_the_summary(install, tmp_path, ur5_scenario):  # noqa: F811
    """No protocol line on the screen (they go to <bag>/log/protocol.txt, where vsc-ros run's reader would find
    them whole), a human line per node, and at the end the engine, the metrics table and the bag."""
    bag, log = tmp_path / "bag", tmp_path / "launch.log"
    process = start(install, f"ros2 launch vsc_ros vsc_scenario.launch.py scenario:={ur5_scenario} bag_dir:={bag}",
                    log, VSC_ROS_PROTOCOL="")
    code = ended(process)
    text = log.read_text()
    assert code == 0 and "process has died" not in text, text[-4000:]
    print("\n" + text[-2500:])
    assert "VSC_ROS_" not in text, [line for line in text.splitlines() if "VSC_ROS_" in line][:3]
    assert re.search(r"\[plant_sim-\d+\] plant_sim: done; 500 periods, fresh commands 100\.00%; published "
                     r"joint_states 500", text), text[-3000:]
    for node in ("tvsc_controller", "trajectory_publisher", "mcap_recorder"):
        assert re.search(rf"\[{node}-\d+\] {node}: .*published|\[{node}-\d+\] {node}: .*received", text), node
    assert f"vsc_ros: the run has ended; plant engine rk4; bag: {bag}" in text, text[-3000:]
    table = text[text.index("vsc_ros: the run has ended"):]
    assert "reach s" in table and "shoulder_pan_joint" in table and "wrist_3_joint" in table, table
    from vsc_ros.ros.protocol import reports

    written = reports((bag / "log" / "protocol.txt").read_text())
    assert sorted(r["node"] for r in written) == ["mcap_recorder", "plant_sim", "trajectory_publisher",
                                                  "tvsc_controller"]
    assert vsc_json("analyze", str(bag), "--no-figures")["samples"] == 500


def test_vsc_ros_run_names_the_plant_engine(tmp_path, ur5_scenario):
    report = vsc_json("run", str(ur5_scenario), "--duration", "0.1", "--no-record")
    assert report["plant_engine"] == "rk4"
    text = vsc("run", str(ur5_scenario), "--duration", "0.1", "--no-record", timeout=300)
    assert text.returncode == 0 and "plant engine rk4" in text.stdout.splitlines()[0], text.stdout + text.stderr
