"""For users with a full ROS 2 Jazzy install: the package through the ros2 command line.

Runs only where ``ros2`` is on PATH (a sourced ``/opt/ros/jazzy``, or ros2cli + launch installed on top
of the ROS wheels); skipped with the reason otherwise. After ``colcon build`` into a temporary install:
``ros2 run`` of every executable (each shows up in ``ros2 node list`` and exits cleanly on SIGINT),
``ros2 topic list / echo / hz`` on a realtime graph started with ``ros2 run``, ``ros2 param set`` with a
valid and an invalid value, and ``ros2 launch`` of a scenario that ends by itself (the plant owns the
run length) with a closed bag.
"""
from __future__ import annotations

import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vsc_ros import scenarios
from vsc_ros.bag.reader import open_bag

ROS2 = shutil.which("ros2")
pytestmark = pytest.mark.skipif(ROS2 is None, reason="`ros2` is not on PATH: no full ROS 2 Jazzy install "
                                                    "(source /opt/ros/jazzy/setup.bash to run this test)")
REPO = Path(__file__).resolve().parents[1]
DOMAIN = "214"
SCENARIO = "tvsc_two_link"


@pytest.fixture(scope="module")
def install(tmp_path_factory):
    """``colcon build`` of a copy of the checkout; the install base."""
    from test_colcon_build import _ignore   # the same copy of the checkout as the colcon test's

    colcon = shutil.which("colcon") or str(Path(sys.executable).parent / "colcon")
    work = tmp_path_factory.mktemp("jazzy")
    shutil.copytree(REPO, work / "src" / "vsc_ros", ignore=_ignore, symlinks=True)
    result = subprocess.run([colcon, "--log-base", str(work / "log"), "build", "--base-paths", str(work / "src"),
                             "--build-base", str(work / "build"), "--install-base", str(work / "install"),
                             "--merge-install"], cwd=work, capture_output=True, text=True, timeout=600,
                            env=_environment(None))
    assert result.returncode == 0, result.stdout + result.stderr
    yield work / "install"
    ros(work / "install", "ros2 daemon stop")   # `ros2 topic echo` / `param` start one for the domain


def _environment(install: Path | None) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=DOMAIN, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    env["PATH"] = os.pathsep.join([str(Path(ROS2).parent), env.get("PATH", "")])
    return env


def _shell(install: Path, command: str) -> list[str]:
    """bash: the ROS install's setup (if ``ros2`` comes with one), then the package's, then ``command``."""
    ros_setup = Path(ROS2).resolve().parent.parent / "setup.bash"
    local = install / "local_setup.bash"
    if not local.is_file():
        local = install / "local_setup.sh"
    sources = ([f"source {shlex.quote(str(ros_setup))}"] if ros_setup.is_file() else []) + [
        f"source {shlex.quote(str(local))}"]
    return ["bash", "-c", " && ".join(sources + [f"exec {command}"])]


def ros(install: Path, command: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(_shell(install, command), capture_output=True, text=True, timeout=timeout,
                          env=_environment(install))


def start(install: Path, command: str, log: Path) -> subprocess.Popen:
    out = open(log, "w")
    return subprocess.Popen(_shell(install, command), stdout=out, stderr=subprocess.STDOUT, text=True,
                            env=_environment(install), start_new_session=True)


def stop(process: subprocess.Popen, timeout: float = 15.0) -> int:
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGINT)
        try:
            process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    return process.returncode


def wait_until(predicate, timeout: float = 60.0, what: str = "") -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.5)
    raise AssertionError(f"timed out waiting for {what}")


def nodes(install: Path) -> set[str]:
    return set(ros(install, "ros2 node list --no-daemon").stdout.split())


def params(install: Path) -> str:
    return str(install / "share" / "vsc_ros" / "config" / f"{SCENARIO}.yaml")


@pytest.mark.parametrize("executable, extra, names", [
    ("plant_sim", "-p start_timeout:=120.0", ["/plant_sim"]),
    ("trajectory_publisher", "", ["/trajectory_publisher"]),
    ("tvsc_controller", "", ["/tvsc_controller"]),
    ("mcap_recorder", "-p bag_dir:={bag}", ["/mcap_recorder"]),
    ("vsc_container", "", ["/trajectory_publisher", "/tvsc_controller"]),
])
def test_ros2_run_each_node(install, tmp_path, executable, extra, names):
    arguments = "trajectory_publisher tvsc_controller " if executable == "vsc_container" else ""
    command = (f"ros2 run vsc_ros {executable} {arguments}--ros-args --params-file {params(install)} "
               f"{extra.format(bag=tmp_path / 'bag')}")
    process = start(install, command, tmp_path / "node.log")
    try:
        wait_until(lambda: set(names) <= nodes(install) or process.poll() is not None, what=f"{names} in node list")
        assert process.poll() is None, (tmp_path / "node.log").read_text()
    finally:
        code = stop(process)
    assert code == 0, (tmp_path / "node.log").read_text()
    if executable == "mcap_recorder":
        assert open_bag(tmp_path / "bag").closed


def test_topics_and_parameters_of_a_running_graph(install, tmp_path):
    run = f"--ros-args --params-file {params(install)} -p use_sim_time:=false -p duration:=60.0"
    realtime = "-p mode:=realtime"   # only the plant and the controller declare mode (the others refuse it)
    graph = [start(install, f"ros2 run vsc_ros tvsc_controller {run} {realtime}", tmp_path / "tvsc_controller.log"),
             start(install, f"ros2 run vsc_ros trajectory_publisher {run}", tmp_path / "trajectory_publisher.log"),
             start(install, f"ros2 run vsc_ros plant_sim {run} {realtime} -p wait_for_recorder:=false",
                   tmp_path / "plant_sim.log")]
    try:
        wanted = {"/joint_states", "/reference", "/effort_command", "/run_info", "/diagnostics"}
        # each `ros2 topic list --no-daemon` discovers the graph anew: ask until one listing has them all
        wait_until(lambda: wanted <= set(ros(install, "ros2 topic list --no-daemon").stdout.split()),
                   what=f"topics {sorted(wanted)}")
        echo = ros(install, "ros2 topic echo --once /joint_states sensor_msgs/msg/JointState", timeout=30)
        assert echo.returncode == 0 and "joint1" in echo.stdout and "position:" in echo.stdout, echo.stdout
        hz = ros(install, "timeout -s INT 6 ros2 topic hz /joint_states", timeout=30)
        rates = [float(r) for r in re.findall(r"average rate: ([0-9.]+)", hz.stdout)]
        assert rates and 200 < rates[-1] < 1100, hz.stdout   # 1 kHz, less on a loaded machine
        ok = ros(install, "ros2 param set /tvsc_controller stale_action hold")
        assert "Set parameter successful" in ok.stdout, ok.stdout + ok.stderr
        refused = ros(install, "ros2 param set /tvsc_controller stale_action sideways")
        said = refused.stdout + refused.stderr   # ros2param prints the refusal on stderr
        assert "Setting parameter failed: stale_action must be zero or hold" in said, said
        got = ros(install, "ros2 param get /tvsc_controller stale_action")
        assert "hold" in got.stdout, got.stdout
    finally:
        codes = [stop(process) for process in graph]
    assert codes == [0, 0, 0], [(tmp_path / f"{n}.log").read_text()[-2000:] for n in
                                ("tvsc_controller", "trajectory_publisher", "plant_sim")]


def test_ros2_launch_ends_by_itself_with_a_closed_bag(install, tmp_path):
    bag = tmp_path / "bag"
    launch = start(install, f"ros2 launch vsc_ros {SCENARIO}.launch.py bag_dir:={bag}", tmp_path / "launch.log")
    try:
        code = launch.wait(timeout=180)
    except subprocess.TimeoutExpired:
        code = f"still running after 180 s (stopped with SIGINT: {stop(launch)})"
    assert code == 0, (tmp_path / "launch.log").read_text()[-3000:]
    recorded = open_bag(bag)
    parameters = scenarios.load(SCENARIO)
    assert recorded.closed
    assert recorded.topics["/joint_states"].count >= round(parameters["duration"] / parameters["control_period"])
