"""For users with a full ROS 2 Jazzy install: the package through the real ros2 command line and launch.

The ``ros2`` used: ``$VSC_ROS_JAZZY_ROS2`` (``make test`` sets it to ``.venv-jazzy/bin/ros2`` when that
virtualenv exists: ros2cli, launch and launch_ros from ``../shared/jazzy-tools``), else ``ros2`` on PATH (a
sourced ``/opt/ros/jazzy``); skipped with the reason where there is neither. After ``colcon build`` (by
that environment's colcon) into a temporary install: ``ros2 run`` of every executable (each shows up in
``ros2 node list`` and exits cleanly on SIGINT), ``ros2 topic list / echo / hz`` on a realtime graph
started with ``ros2 run``, ``ros2 param set / get / describe``, and ``ros2 launch`` of every scenario
(test_ros2_launch.py).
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

import helpers
from vsc_ros.bag.reader import open_bag
from vsc_ros.orchestration.domain import reserved_domain

#: the agreed contract (issues 15, 17): the path of the Jazzy tools' ``ros2``, set by ``make test``
JAZZY_ROS2_VARIABLE = "VSC_ROS_JAZZY_ROS2"


def _ros2() -> str | None:
    given = os.environ.get(JAZZY_ROS2_VARIABLE)
    if given:
        assert os.access(given, os.X_OK), f"{JAZZY_ROS2_VARIABLE}={given} is not an executable"
        return given
    return shutil.which("ros2")


ROS2 = _ros2()
#: skipped, with the reason, without ros2 (test_ros2_launch.py and test_outside_law.py take it too)
pytestmark = pytest.mark.skipif(ROS2 is None, reason=f"no ros2: ${JAZZY_ROS2_VARIABLE} unset (make test sets it "
                                                    "when .venv-jazzy exists, from ../shared/jazzy-tools) and "
                                                    "`ros2` not on PATH (source /opt/ros/jazzy/setup.bash)")
REPO = Path(__file__).resolve().parents[1]
# For the ros2 param verbs that name a node: their own discovery for 3 s rather than the daemon's graph cache,
# which on a loaded machine has answered "Node not found" for a node that `ros2 param list` had just listed.
PARAM_OPTIONS = "--no-daemon --spin-time 3 --timeout 5"
#: the ROS domain of this module's graphs: reserved for the module by ``install`` (as ``vsc-ros run`` reserves one)
DOMAIN = ""
SCENARIO = "tvsc_two_link"


@pytest.fixture(scope="module")
def install(tmp_path_factory):
    """``colcon build`` of a copy of the checkout; the install base. A free ROS domain is reserved for the
    module's graphs (another developer's or run's graph on the same domain would void them)."""
    from test_colcon_build import _ignore   # the same copy of the checkout as the colcon test's

    global DOMAIN
    with reserved_domain(environ=helpers.without_domain_id()) as domain:
        DOMAIN = str(domain)
        yield from _built(tmp_path_factory, _ignore)


def _built(tmp_path_factory, ignore):
    """colcon build into a temporary directory; yields the install base, stops the ros2 daemon after."""
    # the colcon of the ros2 environment (its python runs the installed nodes), else this one's
    beside = Path(ROS2).parent / "colcon"
    colcon = str(beside) if beside.is_file() else shutil.which("colcon") or str(Path(sys.executable).parent / "colcon")
    work = tmp_path_factory.mktemp("jazzy")
    shutil.copytree(REPO, work / "src" / "vsc_ros", ignore=ignore, symlinks=True)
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
    if not _ros_setup().is_file():
        # ros2 of a virtualenv with the ROS wheels: its prefix holds their ament index (no setup.bash)
        env["AMENT_PREFIX_PATH"] = str(Path(ROS2).parent.parent)
    env.pop("PYTHONPATH", None)
    return env


def _ros_setup() -> Path:
    return Path(ROS2).resolve().parent.parent / "setup.bash"


def _shell(install: Path, command: str) -> list[str]:
    """bash: the ROS install's setup (if ``ros2`` comes with one), then the package's, then ``command``."""
    ros_setup = _ros_setup()
    local = install / "local_setup.bash"
    if not local.is_file():
        local = install / "local_setup.sh"
    sources = ([f"source {shlex.quote(str(ros_setup))}"] if ros_setup.is_file() else []) + [
        f"source {shlex.quote(str(local))}"]
    return ["bash", "-c", " && ".join(sources + [f"exec {command}"])]


def ros(install: Path, command: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(_shell(install, command), capture_output=True, text=True, timeout=timeout,
                          env=_environment(install))


def start(install: Path, command: str, log: Path, **variables) -> subprocess.Popen:
    """``command`` in the background (its own session), output to ``log``; ``variables``: more environment."""
    out = open(log, "w")
    return subprocess.Popen(_shell(install, command), stdout=out, stderr=subprocess.STDOUT, text=True,
                            env={**_environment(install), **variables}, start_new_session=True)


def stop(process: subprocess.Popen, timeout: float = 15.0) -> int:
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGINT)
        try:
            process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    return process.returncode


#: s a ``ros2 launch`` of a short run may take to end by itself (a colcon-installed graph on a loaded 2-core machine)
LAUNCH_TIMEOUT_S = 180


def ended(process: subprocess.Popen, timeout: float = LAUNCH_TIMEOUT_S) -> int | str:
    """``process``'s exit status once it ends by itself, or, stopped (:func:`stop`) after ``timeout`` s, a line
    saying so (never equal to an exit status: a test's ``assert code == 0`` shows it)."""
    try:
        return process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        return f"still running after {timeout:g} s (stopped with SIGINT: {stop(process)})"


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


@pytest.mark.ros
@pytest.mark.parametrize("executable, extra, names", [
    ("plant_sim", "-p start_timeout:=120.0", ["/plant_sim"]),
    ("trajectory_publisher", "", ["/trajectory_publisher"]),
    ("tvsc_controller", "", ["/tvsc_controller"]),
    ("controller_node", "", ["/controller_node"]),   # any registered law: here the scenario's, TVSC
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


@pytest.mark.ros
def test_topics_and_parameters_of_a_running_graph(install, tmp_path):
    # 600 s: the graph lives until stopped below, however long the CLIs beside it take (test_param_dump's 60 s
    # graph once ended before its last CLI)
    run = f"--ros-args --params-file {params(install)} -p use_sim_time:=false -p duration:=600.0"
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
        hz = ros(install, "timeout -s INT 12 ros2 topic hz /joint_states", timeout=40)
        rates = [float(r) for r in re.findall(r"average rate: ([0-9.]+)", hz.stdout)]
        # ros2 topic hz sees the states; at most 1 kHz (more would be states twice). How far below is this
        # machine's timing (bench ros); 6 s once gave no line at all here under load (discovery of the graph)
        assert rates and 0 < rates[-1] < 1100, hz.stdout
        ok = ros(install, f"ros2 param set {PARAM_OPTIONS} /tvsc_controller stale_action hold")
        assert "Set parameter successful" in ok.stdout, ok.stdout + ok.stderr
        refused = ros(install, f"ros2 param set {PARAM_OPTIONS} /tvsc_controller stale_action sideways")
        said = refused.stdout + refused.stderr   # ros2param prints the refusal on stderr
        assert "Setting parameter failed: stale_action must be one of ['zero', 'hold'], got 'sideways'" in said, said
        got = ros(install, f"ros2 param get {PARAM_OPTIONS} /tvsc_controller stale_action")
        assert "hold" in got.stdout, got.stdout
        # the descriptor's constraints, as ros2 param describe shows them (vsc_ros/ros/params.py)
        described = ros(install, f"ros2 param describe {PARAM_OPTIONS} /tvsc_controller sliding_mode.beta stale_action")
        print("\n" + described.stdout)
        assert described.returncode == 0, described.stderr
        beta, stale = described.stdout.split("Parameter name: stale_action")
        assert "Parameter name: sliding_mode.beta" in beta and "Type: double array" in beta
        assert "Additional constraints: every element > 0" in beta, beta   # beta > 0 (paper 000, (23))
        assert "Type: string" in stale and "Additional constraints: one of: zero, hold" in stale, stale
    finally:
        codes = [stop(process) for process in graph]
    assert codes == [0, 0, 0], [(tmp_path / f"{n}.log").read_text()[-2000:] for n in
                                ("tvsc_controller", "trajectory_publisher", "plant_sim")]
