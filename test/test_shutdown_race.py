"""A Ctrl-C that lands while a callback runs: no FATAL traceback on a clean stop (vsc_ros.ros.runtime.until_shutdown).

rclpy's signal handler shuts the context down from its own thread; a callback the executor had already dispatched
then publishes on an invalid context. Seen here in 1 of 3 ``ros2 launch ... mode:=realtime`` stops (the recorder's
take timer: "[FATAL] ... Exception in 'timers' callback: Failed to publish: publisher's context is invalid").
The node below is a real process on the real runtime (``run_nodes``); its timer's callback pauses, so the test's
SIGINT lands inside it every time.
"""
from __future__ import annotations

import ast
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

import helpers
from helpers import default_sigint, reap
from vsc_ros.orchestration.domain import reserved_domain

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]
RACE_NODE = '''
import sys, time
from rclpy.node import Node
from std_msgs.msg import String
from vsc_ros.ros.runtime import create_timer, run_nodes

class RaceNode(Node):
    def __init__(self):
        super().__init__("race_node")
        self.publisher = self.create_publisher(String, "~/out", 10)
        guarded = sys.argv[1] == "guarded"
        self.timer = create_timer(self, 0.05, self.late) if guarded else self.create_timer(0.05, self.late)

    def late(self):
        self.timer.cancel()
        print("inside the callback", flush=True)
        time.sleep(1.0)   # the SIGINT lands here: the context is shut down meanwhile
        self.publisher.publish(String(data="late"))
        print("published", flush=True)

    def on_shutdown(self):
        print("shutdown report", flush=True)

raise SystemExit(run_nodes([RaceNode], sys.argv[:1]))
'''


def stop_inside_the_callback(tmp_path, how: str, executor: str):
    script = tmp_path / "race_node.py"
    script.write_text(RACE_NODE)
    with reserved_domain(environ=helpers.without_domain_id()) as domain:   # a domain of its own, as a run's
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                   VSC_ROS_EXECUTOR=executor, PYTHONPATH=str(ROOT))
        return _stopped(script, how, env)


def _stopped(script: Path, how: str, env: dict):
    process = subprocess.Popen([sys.executable, str(script), how], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, env=env, preexec_fn=default_sigint)
    try:
        first = process.stdout.readline()
        assert first == "inside the callback\n", (first, process.stderr.read() if process.poll() is not None else "")
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=30)
    finally:
        reap(process)
    return process.returncode, first + out, err


@pytest.mark.parametrize("executor", ["events", "single"])
def test_a_ctrl_c_inside_a_timer_callback_stops_the_node_cleanly(tmp_path, executor):
    code, out, err = stop_inside_the_callback(tmp_path, "guarded", executor)
    assert code == 0, err
    assert err == "", err   # no FATAL, no traceback, no "Failed to publish log message to rosout"
    assert "published" not in out and "shutdown report" in out   # the late publish was dropped, the report made


def test_without_the_guard_the_same_stop_logs_a_fatal_traceback(tmp_path):
    """The condition the guard is for, in this rclpy: if a newer one stops doing this, the guard can go."""
    code, out, err = stop_inside_the_callback(tmp_path, "plain", "events")
    assert code == 0 and "shutdown report" in out, err
    assert "[FATAL]" in err and "Exception in 'timers' callback" in err and "context is invalid" in err, err


class _TimerCalls(ast.NodeVisitor):
    """(function, line) of every ``<something>.create_timer(...)`` call, with the function it is written in."""

    def __init__(self):
        self.functions, self.calls = ["<module>"], []

    def visit_FunctionDef(self, node):
        self.functions.append(node.name)
        self.generic_visit(node)
        self.functions.pop()

    def visit_Call(self, node):
        if isinstance(node.func, ast.Attribute) and node.func.attr == "create_timer":
            self.calls.append((self.functions[-1], node.lineno))
        self.generic_visit(node)


def test_every_timer_of_the_package_is_made_by_the_guarded_create_timer():
    """``<node>.create_timer(...)`` called anywhere in vsc_ros but inside ``runtime.create_timer`` itself would
    bring the FATAL back for that timer (the helper is called by its bare name)."""
    direct = []
    for path in sorted((ROOT / "vsc_ros").rglob("*.py")):
        visitor = _TimerCalls()
        visitor.visit(ast.parse(path.read_text()))
        direct += [(str(path.relative_to(ROOT)), function) for function, _line in visitor.calls]
    assert direct == [("vsc_ros/ros/runtime.py", "create_timer")], direct
