"""How a ``--manager`` run ends when it does not end as asked (issue 30, items 3 and 4), with the real ``vsc-ros``:
a SIGKILLed control-loop process fails the run (exit 2, one line naming the process, its signal and the period
k of N) and ``vsc-ros analyze`` calls its bag short (exit 3); a SIGINT ends a lockstep run promptly with the
manager's shutdown report, a ``kill -9`` of ``vsc-ros run`` leaves no process behind; the lifecycle service
asked for a transition its state has not answers ``success=false`` (the real Jazzy ``ros2``) and the manager
runs on."""
import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from helpers import VSC, graph_env, vsc
from test_manager import ROS2

pytestmark = pytest.mark.ros


def _start(bag: Path, *args) -> subprocess.Popen:
    return subprocess.Popen(VSC + ["run", "tvsc_two_link", "--manager", "--out", str(bag), "--no-figures", "--json",
                                   *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_loop(run: subprocess.Popen, bag: Path, timeout: float = 90.0) -> None:
    """Until the manager wrote its loop's start mark (the loop runs)."""
    deadline = time.monotonic() + timeout
    out = bag / "log" / "vsc_manager.out"
    while not (out.exists() and "VSC_ROS_LOOP start" in out.read_text(errors="replace")):
        assert run.poll() is None and time.monotonic() < deadline, run.communicate()[1]
        time.sleep(0.05)


def _loop_child(run: subprocess.Popen) -> psutil.Process:
    (child,) = [p for p in psutil.Process(run.pid).children(recursive=True)
                if "vsc_ros.runtime.loop_process" in " ".join(p.cmdline())]
    return child


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_a_killed_loop_process_fails_the_run_and_analyze_calls_the_bag_short(tmp_path, mode):
    bag = tmp_path / "bag"
    run = _start(bag, "--mode", mode, "--duration", "60")
    _wait_for_loop(run, bag)
    time.sleep(2.0)
    child = _loop_child(run)
    child.send_signal(signal.SIGKILL)
    stdout, stderr = run.communicate(timeout=120)
    assert run.returncode == 2, (stdout, stderr)   # before: exit 0 (lockstep) or 3 "only 42 % fresh" (realtime)
    (line,) = stderr.strip().splitlines()
    assert "control-loop process" in line and f"pid {child.pid}" in line and "SIGKILL" in line, line
    k, n = map(int, re.search(r"at period (\d+) of (\d+)", line).groups())
    assert n == 60000 and 0 < k < n, line
    assert "bag closed" in line and "Traceback" not in stderr
    (report,) = [json.loads(text.split(" ", 1)[1]) for text in (bag / "log" / "vsc_manager.out").read_text()
                 .splitlines() if text.startswith("VSC_ROS_REPORT")]
    assert report["loop_death"]["period"] == k and report["loop_death"]["signal"] == "SIGKILL"
    # fresh commands over the run's 60,000 periods, not over the k the loop ran
    assert report["timing"]["fresh_command_ratio"] == pytest.approx(report["timing"]["updated"] / n)
    analysed = vsc("analyze", str(bag), "--no-figures", "--json")
    assert analysed.returncode == 3, analysed.stderr
    degraded = json.loads(analysed.stdout)["degraded"]
    assert any("ends early" in reason and f"of the run's {n}" in reason for reason in degraded), degraded
    assert any("ends early" in warning for warning in json.loads(analysed.stdout)["warnings"])
    statuses = json.loads(analysed.stdout)["diagnostics"]["not_ok"]
    assert any("control-loop process" in row["message"] for row in statuses), statuses   # /diagnostics say so
    assert vsc("analyze", str(bag), "--no-figures", "--allow-degraded").returncode == 0


@pytest.mark.parametrize("node", ["plant_sim", "tvsc_controller", "mcap_recorder"])
def test_a_killed_node_of_the_separate_graph_fails_the_run(tmp_path, node):
    bag = tmp_path / "bag"
    run = subprocess.Popen(VSC + ["run", "tvsc_two_link", "--duration", "60", "--out", str(bag), "--no-figures",
                                  "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 90
    while not (bag / "log").is_dir() or not any("VSC_ROS_PROGRESS" in p.read_text(errors="replace")
                                                 for p in (bag / "log").glob("plant_sim.out")):
        assert run.poll() is None and time.monotonic() < deadline, run.communicate()[1]
        time.sleep(0.1)
    time.sleep(2.0)
    (victim,) = [p for p in psutil.Process(run.pid).children(recursive=True)
                 if f"vsc_ros.ros.nodes.{node}" in " ".join(p.cmdline())]
    victim.send_signal(signal.SIGKILL)
    stdout, stderr = run.communicate(timeout=120)
    assert run.returncode == 2, (stdout, stderr)
    (line,) = stderr.strip().splitlines()
    assert node in line and "SIGKILL" in line and "Traceback" not in stderr, line


def test_sigint_of_a_lockstep_manager_run_stops_it_promptly_with_the_report(tmp_path):
    """The loop child used to wait for space in its full ring (lockstep) while the publisher had stopped: the
    stop took 7.2 s and the manager's report was lost to the bring-up's SIGKILL."""
    bag = tmp_path / "bag"
    run = _start(bag, "--duration", "120")
    _wait_for_loop(run, bag)
    time.sleep(2.5)
    began = time.monotonic()
    run.send_signal(signal.SIGINT)
    run.communicate(timeout=60)
    took = time.monotonic() - began
    print(f"\nSIGINT 2.5 s into the loop: exit {run.returncode} after {took:.2f} s")
    assert run.returncode == 130
    assert took < 3.0, took   # about 0.6-1.3 s here at load 7-9.5 on 2 cores
    out = (bag / "log" / "vsc_manager.out").read_text()
    assert "VSC_ROS_REPORT" in out
    from vsc_ros.bag.reader import open_bag

    assert open_bag(bag).closed


def test_kill_9_of_the_run_leaves_no_manager_or_loop_behind(tmp_path):
    bag = tmp_path / "bag"
    run = _start(bag, "--duration", "120")
    _wait_for_loop(run, bag)
    time.sleep(2.5)
    processes = psutil.Process(run.pid).children(recursive=True)
    assert any("vsc_ros.runtime.loop_process" in " ".join(p.cmdline()) for p in processes)
    run.kill()
    run.communicate(timeout=30)
    killed = time.monotonic()
    gone, alive = psutil.wait_procs(processes, timeout=5.0)
    print(f"\nkill -9 of vsc-ros run: its {len(processes)} processes gone after {time.monotonic() - killed:.2f} s")
    assert alive == [], alive   # before: the manager and its loop lived 10.3 s more


def _service(env, transition: int) -> subprocess.CompletedProcess:
    """One ``ros2 service call`` of ``change_state`` (no answer within 30 s: empty output; it waits for a
    service that is gone)."""
    command = [ROS2, "service", "call", "/vsc_manager/change_state", "lifecycle_msgs/srv/ChangeState",
               f"{{transition: {{id: {transition}}}}}"]
    try:
        return subprocess.run(command, env=env, capture_output=True, text=True, timeout=30)
    except subprocess.TimeoutExpired:
        return subprocess.CompletedProcess(command, -1, "", "no answer within 30 s")


BURST = (4, 3, 4, 3, 3, 4, 3, 3)   # deactivate (4) / activate (3) at once, more activates than deactivates


@pytest.mark.skipif(ROS2 is None, reason="no ros2 command: set VSC_ROS_JAZZY_ROS2 to a ros2 executable")
def test_a_transition_the_state_has_not_is_answered_false_and_the_manager_runs_on():
    from vsc_ros.orchestration.domain import reserved_domain

    with reserved_domain(None, environ={}) as domain:
        env = graph_env(domain)
        config = Path(__file__).resolve().parents[1] / "config" / "tvsc_two_link.yaml"
        node = subprocess.Popen([sys.executable, "-m", "vsc_ros.ros.nodes.manager", "--ros-args", "--params-file",
                                 str(config), "-p", "mode:=realtime", "-p", "duration:=60.0"],
                                env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 60
            while "response:" not in (answer := _service(env, 3)).stdout:   # until the service is discovered
                assert node.poll() is None and time.monotonic() < deadline, answer.stdout + answer.stderr
            assert "success=False" in answer.stdout, answer.stdout   # activate while unconfigured
            for transition, wanted in ((1, True), (3, True), (2, False)):   # configure, activate, cleanup (active)
                answer = _service(env, transition)
                assert f"success={wanted}" in answer.stdout, (transition, answer.stdout + answer.stderr)
            burst = [subprocess.Popen([ROS2, "service", "call", "/vsc_manager/change_state",
                                       "lifecycle_msgs/srv/ChangeState", f"{{transition: {{id: {t}}}}}"],
                                      env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                     for t in BURST]
            answers = [p.communicate(timeout=60)[0] for p in burst]
            assert all("success=" in text for text in answers), answers
            refused = sum("success=False" in text for text in answers)
            # From active, the calls that succeed alternate deactivate, activate, ...: whatever order the burst
            # arrives in, at most as many activates as deactivates succeed, so at least the surplus is refused.
            # (With as many of each, an alternating arrival succeeds throughout: CI saw it once.)
            assert refused >= BURST.count(3) - BURST.count(4), answers
            time.sleep(1.0)
            assert node.poll() is None   # before: an RCLError traceback ended the process (and its run)
            assert "success=" in _service(env, 99).stdout   # an id no state has: refused, still answering
            assert node.poll() is None
        finally:
            node.send_signal(signal.SIGINT)
            out, err = node.communicate(timeout=30)
    assert "Traceback" not in err and "RCLError" not in err, err
    assert "refused in state" in err, err
    assert "VSC_ROS_REPORT" in out
