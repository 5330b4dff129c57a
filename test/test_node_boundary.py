"""The nodes at their ROS boundary: real node processes, talked to over DDS from an rclpy node here.

Every test gets its own ROS_DOMAIN_ID (localhost-only discovery), starts the node processes it
needs with the shipped scenario file, waits for discovery by polling the graph (never by fixed
sleeps), and stops the processes with SIGINT at the end, checking that they exit cleanly.
"""
from __future__ import annotations

import gc
import itertools
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import rclpy  # a hard dependency: no rclpy is a failure, never a skip

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from builtin_interfaces.msg import Duration
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from helpers import graph_env
from vsc_ros import scenarios
from vsc_ros.ros import interface as topics
from vsc_ros.ros.messages import ns_to_stamp

pytestmark = pytest.mark.ros   # real node processes, and an rclpy node here

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config" / "tvsc_two_link.yaml"
SCENARIO = "tvsc_two_link"
JOINTS = ["joint1", "joint2"]
PERIOD_NS = 1_000_000          # control_period 0.001 s of the scenario
DISCOVERY_S = 10.0

_domains = itertools.count(150)


# --- processes and the test-side node ----------------------------------------------------------
class NodeProcess:
    def __init__(self, module: str, args, env: dict, log_dir: Path, positional=()):
        self.name = module
        self.out_path = log_dir / f"{module}.{id(self)}.out"
        self.err_path = log_dir / f"{module}.{id(self)}.err"
        command = [sys.executable, "-m", f"vsc_ros.ros.nodes.{module}", *positional, "--ros-args",
                   "--params-file", str(CONFIG), *args]
        self._out, self._err = open(self.out_path, "w"), open(self.err_path, "w")
        self.popen = subprocess.Popen(command, stdout=self._out, stderr=self._err, stdin=subprocess.DEVNULL,
                                      env=env, cwd=str(ROOT))
        self.started = time.monotonic()
        self.expect_failure = False

    def stderr(self) -> str:
        self._err.flush()
        return self.err_path.read_text(errors="replace")

    def stdout(self) -> str:
        self._out.flush()
        return self.out_path.read_text(errors="replace")

    def stop(self) -> str | None:
        """SIGINT, then wait; returns a complaint unless the node exited cleanly."""
        complaint = None
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
            try:
                self.popen.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()
                complaint = f"{self.name} did not exit within 10 s of SIGINT"
        self._out.close()
        self._err.close()
        if complaint is None and not self.expect_failure:
            if self.popen.returncode != 0:
                complaint = f"{self.name} exited with {self.popen.returncode}"
            elif "VSC_ROS_REPORT" not in self.out_path.read_text(errors="replace"):
                complaint = f"{self.name} exited without its shutdown report"
        if complaint:
            tail = self.err_path.read_text(errors="replace").strip().splitlines()[-15:]
            complaint += ":\n" + "\n".join(tail)
        return complaint


class Harness:
    """One ROS domain: the node processes of a test and the rclpy node that talks to them."""

    def __init__(self, domain: int, log_dir: Path):
        self.domain = domain
        self.log_dir = log_dir
        self.env = graph_env(domain)
        self.processes: list[NodeProcess] = []
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("boundary_test", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.diagnostics: list[tuple[float, DiagnosticStatus]] = []
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics, 10)

    def start(self, module: str, *args: str) -> NodeProcess:
        process = NodeProcess(module, list(args), self.env, self.log_dir)
        self.processes.append(process)
        return process

    def start_container(self, nodes, *args: str) -> NodeProcess:
        """``vsc_container`` composing ``nodes`` (one process, one executor)."""
        process = NodeProcess("container", list(args), self.env, self.log_dir, positional=list(nodes))
        self.processes.append(process)
        return process

    def close(self) -> list[str]:
        complaints = [c for c in (p.stop() for p in self.processes) if c]
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()
        return complaints

    # spinning
    def spin_until(self, predicate, timeout: float, what: str):
        deadline = time.monotonic() + timeout
        while True:
            value = predicate()
            if value:
                return value
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            for process in self.processes:
                if process.popen.poll() is not None and not process.expect_failure:
                    raise AssertionError(f"{process.name} exited with {process.popen.returncode} while "
                                         f"waiting for {what}:\n{process.stderr()[-3000:]}")
            self.executor.spin_once(timeout_sec=0.01)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def collect(self, msg_type, topic: str, qos=None) -> list:
        """Subscribe and keep every message as (receive wall time, message)."""
        received: list = []
        self.node.create_subscription(msg_type, topic, lambda m: received.append((time.monotonic(), m)),
                                      qos if qos is not None else topics.sample_qos())
        return received

    # diagnostics
    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self.diagnostics.append((time.monotonic(), status))

    def wait_diagnostics(self, node_name: str, predicate=lambda status, values: True, after: float = 0.0,
                         timeout: float = 5.0, what: str = "diagnostics"):
        """The first status of ``node_name`` received after ``after`` (wall) that satisfies ``predicate``."""
        def find():
            for received, status in self.diagnostics:
                if received > after and status.name == f"/{node_name}" and predicate(status, values_of(status)):
                    return status, values_of(status)
            return None
        return self.spin_until(find, timeout, f"{node_name} {what}")


def values_of(status: DiagnosticStatus) -> dict:
    return {kv.key: kv.value for kv in status.values}


@pytest.fixture
def ros(tmp_path, monkeypatch):
    domain = next(_domains)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("AMENT_PREFIX_PATH", sys.prefix)
    harness = Harness(domain, tmp_path)
    yield harness
    complaints = harness.close()
    if complaints:
        pytest.fail("node processes did not shut down cleanly:\n" + "\n\n".join(complaints))


# --- messages ------------------------------------------------------------------------------------
def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def stamp_of(k: int) -> int:
    """The stamp of sample k: (k + 1) Ts, so that no sample is stamped 0, the stamp the controller's
    stale watchdog uses before it has answered any state."""
    return (k + 1) * PERIOD_NS


def state_msg(k: int, position, velocity=(), names=JOINTS, stamp: int | None = None) -> JointState:
    msg = JointState(name=list(names), position=[float(v) for v in position],
                     velocity=[float(v) for v in velocity])
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_of(k) if stamp is None else stamp,
                                                            1_000_000_000)
    return msg


def reference_msg(k: int, position, velocity, acceleration, names=JOINTS, points: int = 200) -> JointTrajectory:
    """A constant reference (the same point values) at the control samples k ... k + points - 1, in the
    form trajectory_publisher sends: header.stamp = the time origin, time_from_start = t_k."""
    def point(i):
        sec, nanosec = divmod(stamp_of(k + i), 1_000_000_000)
        return JointTrajectoryPoint(positions=[float(v) for v in position], velocities=[float(v) for v in velocity],
                                    accelerations=[float(v) for v in acceleration],
                                    time_from_start=Duration(sec=sec, nanosec=nanosec))
    return JointTrajectory(joint_names=list(names), points=[point(i) for i in range(points)])


def scenario_params(**overrides) -> dict:
    params = scenarios.load(SCENARIO)
    params.update(overrides)
    return params


def core_controller(params: dict, previous=None):
    return scenarios.build_controller(params, scenarios.build_arm(params, nominal=True), previous=previous)


# --- talking to a controller ---------------------------------------------------------------------
class ControllerLink:
    """joint_states + reference out, effort_command + effort_controller/commands in."""

    def __init__(self, ros: Harness, node_name: str = "tvsc_controller"):
        self.ros = ros
        self.node_name = node_name
        qos = topics.sample_qos()
        self.state_pub = ros.node.create_publisher(JointState, topics.JOINT_STATES, qos)
        self.reference_pub = ros.node.create_publisher(JointTrajectory, topics.REFERENCE, topics.reference_qos())
        self.commands = []
        self.arrays = []
        self.command_sub = ros.node.create_subscription(
            JointState, topics.EFFORT_COMMAND, lambda m: self.commands.append((time.monotonic(), m)), qos)
        self.array_sub = ros.node.create_subscription(
            Float64MultiArray, topics.EFFORT_COMMANDS_ROS2_CONTROL,
            lambda m: self.arrays.append((time.monotonic(), m)), qos)

    def wait_connected(self) -> None:
        node = self.ros.node
        self.ros.spin_until(lambda: (node.count_subscribers(topics.JOINT_STATES) >= 1
                                     and node.count_subscribers(topics.REFERENCE) >= 1
                                     and node.count_publishers(topics.EFFORT_COMMAND) >= 1
                                     and node.count_publishers(topics.EFFORT_COMMANDS_ROS2_CONTROL) >= 1),
                            DISCOVERY_S + 10, f"{self.node_name} in the graph")
        # the endpoints matched (not only discovered): nothing sent from now on is lost
        self.ros.spin_until(lambda: (self.state_pub.get_subscription_count() >= 1
                                     and self.reference_pub.get_subscription_count() >= 1
                                     and self.command_sub.get_publisher_count() >= 1
                                     and self.array_sub.get_publisher_count() >= 1),
                            DISCOVERY_S, f"{self.node_name}'s endpoints matched")

    def answer_to(self, stamp: int, since: int):
        for _, msg in self.commands[since:]:
            if stamp_ns(msg) == stamp:
                return msg
        return None

    def ask(self, state: JointState, timeout: float = 5.0) -> np.ndarray:
        """Publish a state; the effort of the controller's answer (the effort_command with its stamp)."""
        since = len(self.commands)
        self.last_sent = time.monotonic()
        self.state_pub.publish(state)
        answer = self.ros.spin_until(lambda: self.answer_to(stamp_ns(state), since), timeout,
                                     f"the answer to the state stamped {stamp_ns(state)} ns")
        assert list(answer.name) == JOINTS
        return np.array(answer.effort)

    def first_answer(self, reference: JointTrajectory, state: JointState) -> np.ndarray:
        """The first exchange: the reference must be in before the state (realtime answers a state the
        reference does not cover with its stale action), so wait until the controller's diagnostics show
        the reference it holds, then ask."""
        sent = time.monotonic()
        self.reference_pub.publish(reference)
        self.ros.wait_diagnostics(self.node_name, lambda s, v: v.get("reference_span_s", "None") != "None",
                                  after=sent, timeout=DISCOVERY_S, what="holding the reference")
        return self.ask(state)

    def all_efforts(self):
        return ([np.array(m.effort) for _, m in self.commands], [np.array(m.data) for _, m in self.arrays])


def start_controller(ros: Harness, *args: str) -> tuple[NodeProcess, ControllerLink]:
    process = ros.start("tvsc_controller", "-p", "mode:=realtime", *args)
    link = ControllerLink(ros)
    link.wait_connected()
    return process, link


# A constant reference and states that move at a constant rate: the backward-difference velocity is
# then (2, -1) rad/s, and both sliding variables are far outside the boundary layer (sat = -1, +1).
REFERENCE = ([0.6, -0.2], [0.3, -0.1], [0.0, 0.5])


def moving_q(k: int) -> np.ndarray:
    return np.array([0.1 + 0.002 * k, 0.3 - 0.001 * k])


# --- 1. parameter services --------------------------------------------------------------------------
def _set(ros: Harness, client: AsyncParameterClient, name: str, kind, value):
    future = client.set_parameters([Parameter(name, kind, value)])
    ros.spin_until(future.done, 10.0, f"set_parameters {name}")
    (result,) = future.result().results
    return result


def test_parameter_changes_take_effect_at_the_next_sample(ros):
    process, link = start_controller(ros, "-p", "stale_periods:=100000")
    client = AsyncParameterClient(ros.node, "tvsc_controller")
    assert client.wait_for_services(timeout_sec=DISCOVERY_S), "parameter services of tvsc_controller"

    params = scenario_params()
    core = core_controller(params)
    q_ref, q_ref_dot, q_ref_ddot = (np.array(v) for v in REFERENCE)

    def expected(controller, k):
        return controller.update(moving_q(k), None, q_ref, q_ref_dot, q_ref_ddot)

    reference = reference_msg(0, *REFERENCE)
    answer = link.first_answer(reference, state_msg(0, moving_q(0)))
    np.testing.assert_allclose(answer, expected(core, 0).effort, rtol=1e-12, atol=1e-9)
    for k in range(1, 4):
        np.testing.assert_allclose(link.ask(state_msg(k, moving_q(k))), expected(core, k).effort,
                                   rtol=1e-12, atol=1e-9)

    # beta 45 -> 60: accepted, in effect at the very next sample, by exactly -M^ (delta beta) sat(sigma/Phi)
    result = _set(ros, client, "sliding_mode.beta", Parameter.Type.DOUBLE_ARRAY, [60.0, 60.0])
    assert result.successful, result.reason
    unchanged = core_controller(params, previous=core)
    unchanged.restore(core.state())
    params = scenario_params(**{"sliding_mode.beta": [60.0, 60.0]})
    new = core_controller(params, previous=core)
    new.restore(core.state())
    core = new
    answer = link.ask(state_msg(4, moving_q(4)))
    step60, step45 = expected(core, 4), expected(unchanged, 4)
    np.testing.assert_allclose(answer, step60.effort, rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(np.abs(step60.signals["switching"]), [1.0, 1.0])  # saturated: a real change
    _, inertia = core.tables.lookup(moving_q(4), "nearest")
    np.testing.assert_allclose(answer - step45.effort, inertia @ (-15.0 * step60.signals["switching"]),
                               rtol=1e-9, atol=1e-9)
    assert np.max(np.abs(answer - step45.effort)) > 0.1

    # an invalid beta is refused with the reason and changes nothing
    result = _set(ros, client, "sliding_mode.beta", Parameter.Type.DOUBLE_ARRAY, [-1.0, -1.0])
    assert not result.successful
    assert "beta" in result.reason
    np.testing.assert_allclose(link.ask(state_msg(5, moving_q(5))), expected(core, 5).effort,
                               rtol=1e-12, atol=1e-9)

    # read-only: refused
    result = _set(ros, client, "control_period", Parameter.Type.DOUBLE, 0.002)
    assert not result.successful
    assert "control_period" in result.reason or "read-only" in result.reason, result.reason

    # c: accepted, tables rebuilt for the new c; a beta change right after (no sample in between)
    # must not bring back the tables of the old c
    result = _set(ros, client, "sliding_mode.c", Parameter.Type.DOUBLE_ARRAY, [5.0, 2.0])
    assert result.successful, result.reason
    result = _set(ros, client, "sliding_mode.beta", Parameter.Type.DOUBLE_ARRAY, [50.0, 50.0])
    assert result.successful, result.reason
    params = scenario_params(**{"sliding_mode.beta": [50.0, 50.0], "sliding_mode.c": [5.0, 2.0]})
    new = core_controller(params)
    np.testing.assert_array_equal(new.c, [5.0, 2.0])
    new.restore(core.state())
    old_c = core_controller(scenario_params(**{"sliding_mode.beta": [50.0, 50.0]}), previous=core)
    old_c.restore(core.state())
    core = new
    answer = link.ask(state_msg(6, moving_q(6)))
    np.testing.assert_allclose(answer, expected(core, 6).effort, rtol=1e-12, atol=1e-9)
    assert np.max(np.abs(answer - expected(old_c, 6).effort)) > 0.1  # the c change shows
    future = client.get_parameters(["sliding_mode.c", "sliding_mode.beta", "control_period"])
    ros.spin_until(future.done, 10.0, "get_parameters")
    got = [list(v.double_array_value) or v.double_value for v in future.result().values]
    assert got == [[5.0, 2.0], [50.0, 50.0], 0.001]


# --- 2. bad input at the controller -----------------------------------------------------------------
def test_bad_states_are_rejected_counted_and_reported(ros):
    process, link = start_controller(ros, "-p", "stale_periods:=100000",
                                     "-p", "sliding_mode.velocity_source:=measured")
    params = scenario_params(**{"sliding_mode.velocity_source": "measured"})
    core = core_controller(params)
    q_ref, q_ref_dot, q_ref_ddot = (np.array(v) for v in REFERENCE)
    velocity = np.array([0.4, -0.7])

    def expected(k):
        return core.update(moving_q(k), velocity, q_ref, q_ref_dot, q_ref_ddot).effort

    def valid(k):
        return state_msg(k, moving_q(k), velocity)

    np.testing.assert_allclose(link.first_answer(reference_msg(0, *REFERENCE), valid(0)), expected(0),
                               rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(link.ask(valid(10)), expected(10), rtol=1e-12, atol=1e-9)

    nan = float("nan")
    bad = {  # stamp (in periods) -> (message, the diagnostics key of its rejection)
        11: (state_msg(11, [nan, 0.3], velocity), "joint_states: position contains NaN or Inf"),
        13: (state_msg(13, moving_q(13), [0.4, float("inf")]), "joint_states: velocity contains NaN or Inf"),
        15: (state_msg(15, [0.1, 0.2, 0.3], [0.0, 0.0, 0.0]), "joint_states: position has 3 values, expected 2"),
        17: (state_msg(17, moving_q(17), velocity, names=["joint1", "wrist"]),
             "joint_states: joint names ['joint1', 'wrist'] do not match ['joint1', 'joint2']"),
        19: (state_msg(19, [0.1], [0.0], names=["joint1"]),
             "joint_states: joint names ['joint1'] do not match ['joint1', 'joint2']"),
        21: (state_msg(21, moving_q(21), velocity, names=["joint2", "joint2"]),
             "joint_states: joint names ['joint2', 'joint2'] do not match ['joint1', 'joint2']"),
        23: (state_msg(0, moving_q(23), velocity, stamp=stamp_of(5)),
             f"joint_states: stamp {stamp_of(5)} ns is older than the last state ({stamp_of(22)} ns)"),
    }
    for k, (message, key) in bad.items():
        since = len(link.commands)
        sent = time.monotonic()
        link.state_pub.publish(message)
        # realtime inputs are depth 1 (newest wins): let the controller report this one before the next
        ros.wait_diagnostics("tvsc_controller", lambda s, v: json.loads(v["rejected"]).get(key) == 1,
                             after=sent, timeout=5.0, what=f"counting {key!r}")
        assert link.answer_to(stamp_ns(message), since) is None, f"state {k} was answered"
        # the next valid state is answered, exactly as if the bad one had never come
        np.testing.assert_allclose(link.ask(valid(k + 1)), expected(k + 1), rtol=1e-12, atol=1e-9)
        assert link.answer_to(stamp_ns(message), since) is None, f"state {k} was answered"
        assert process.popen.poll() is None

    # names in another order are reordered by name (velocity too): the answer is the law's answer to
    # the same state in model order, and equals the answer to it in the right order with the same history
    q = moving_q(30)
    reversed_state = state_msg(30, q[::-1], velocity[::-1], names=JOINTS[::-1])
    np.testing.assert_allclose(link.ask(reversed_state), expected(30), rtol=1e-12, atol=1e-9)
    right_order = link.ask(state_msg(31, q, velocity))
    np.testing.assert_allclose(right_order, core.update(q, velocity, q_ref, q_ref_dot, q_ref_ddot).effort,
                               rtol=1e-12, atol=1e-9)
    reversed_again = link.ask(state_msg(32, q[::-1], velocity[::-1], names=JOINTS[::-1]))
    np.testing.assert_array_equal(reversed_again, right_order)
    core.update(q, velocity, q_ref, q_ref_dot, q_ref_ddot)

    # the reference too: a new reference with its joints reversed
    q_ref, q_ref_dot, q_ref_ddot = np.array([0.2, 0.5]), np.array([-0.4, 0.2]), np.array([1.0, 0.0])
    link.reference_pub.publish(reference_msg(33, q_ref[::-1], q_ref_dot[::-1], q_ref_ddot[::-1],
                                             names=JOINTS[::-1]))
    ros.spin_for(0.3)  # not discovery: lets the controller take the reference before the next state
    np.testing.assert_allclose(link.ask(valid(33)), expected(33), rtol=1e-12, atol=1e-9)

    keys = [key for _, key in bad.values()]

    def all_counted(status, values):
        rejected = json.loads(values["rejected"])
        return all(rejected.get(key) == 1 for key in keys)

    status, values = ros.wait_diagnostics("tvsc_controller", all_counted, timeout=5.0,
                                          what="with every rejection counted")
    rejected = json.loads(values["rejected"])
    assert sorted(rejected) == sorted(keys), rejected
    assert int(values["rejected_total"]) == len(keys)
    assert status.level == DiagnosticStatus.WARN and "rejected" in status.message

    efforts, arrays = link.all_efforts()
    assert efforts and arrays
    assert all(np.all(np.isfinite(e)) and e.shape == (2,) for e in efforts + arrays)
    assert process.popen.poll() is None


# --- 3. stale state -------------------------------------------------------------------------------
@pytest.mark.parametrize("action", ["zero", "hold"])
def test_stale_state_zero_or_hold(ros, action):
    args = ["-p", "stale_periods:=20"] + (["-p", f"stale_action:={action}"] if action == "hold" else [])
    process, link = start_controller(ros, *args)
    core = core_controller(scenario_params())
    q_ref, q_ref_dot, q_ref_ddot = (np.array(v) for v in REFERENCE)
    link.first_answer(reference_msg(0, *REFERENCE), state_msg(0, moving_q(0)))
    core.update(moving_q(0), None, q_ref, q_ref_dot, q_ref_ddot)
    for k in range(1, 5):
        last = link.ask(state_msg(k, moving_q(k)))
        np.testing.assert_allclose(last, core.update(moving_q(k), None, q_ref, q_ref_dot, q_ref_ddot).effort,
                                   rtol=1e-12, atol=1e-9)
    assert np.min(np.abs(last)) > 1.0
    stopped = time.monotonic()
    last_answer_index = max(i for i, (_, m) in enumerate(link.commands) if stamp_ns(m) == stamp_of(4))
    array_index = len(link.arrays)

    # the state stops: after 20 periods the watchdog commands zero (or the last effort) every period
    ros.spin_until(lambda: len(link.commands) - last_answer_index > 50, 5.0, "stale efforts")
    stale = [np.array(m.effort) for _, m in link.commands[last_answer_index + 1:]]
    target = np.zeros(2) if action == "zero" else last
    for effort in stale:
        np.testing.assert_array_equal(effort, target)
    assert all(stamp_ns(m) == stamp_of(4) for _, m in link.commands[last_answer_index + 1:])
    ros.spin_until(lambda: len(link.arrays) - array_index > 50, 5.0, "stale effort arrays")
    # the array topic: the law's answers to the last states may still be in flight (they carry no stamp
    # to tell), then only the stale ones
    arrays = [np.array(m.data) for _, m in link.arrays[array_index:]]
    laws = [core_answer for core_answer in (np.array(m.effort) for _, m in link.commands[:last_answer_index + 1])]
    while arrays and not np.array_equal(arrays[0], target) and any(np.array_equal(arrays[0], a) for a in laws):
        arrays.pop(0)
    assert len(arrays) > 40
    for effort in arrays:
        np.testing.assert_array_equal(effort, target)
    first_stale_wall = link.commands[last_answer_index + 1][0]
    assert first_stale_wall - link.last_sent > 0.02, "stale before 20 control periods"

    status, values = ros.wait_diagnostics(
        "tvsc_controller", lambda s, v: s.level == DiagnosticStatus.STALE and "stale" in s.message,
        after=stopped, timeout=5.0, what="STALE")
    assert int(values["stale_events"]) >= 1

    # a fresh state is answered with the law again
    answer = link.ask(state_msg(5, moving_q(5)))
    np.testing.assert_allclose(answer, core.update(moving_q(5), None, q_ref, q_ref_dot, q_ref_ddot).effort,
                               rtol=1e-12, atol=1e-9)
    assert process.popen.poll() is None


# --- the plant ------------------------------------------------------------------------------------
class PlantLink:
    """What the realtime plant waits for (a joint_states listener, effort_command and reference talkers)
    and what it publishes."""

    def __init__(self, ros: Harness, interface: str = "stamped", reference: bool = True):
        self.ros = ros
        self.interface = interface
        qos = topics.sample_qos()
        self.states = 0

        def on_state(_):
            self.states += 1

        self.state_sub = ros.node.create_subscription(JointState, topics.JOINT_STATES, on_state, qos)
        self.command_pub = ros.node.create_publisher(JointState, topics.EFFORT_COMMAND, qos)
        self.array_pub = ros.node.create_publisher(Float64MultiArray, topics.EFFORT_COMMANDS_ROS2_CONTROL, qos)
        # without it the plant waits for its graph (it has not started before it is added: add_reference)
        self.reference_pub = self.add_reference() if reference else None
        # every record kept by DDS until this process takes it (keep all): a test that counts them must not
        # lose any to a slow spin under load (the plant's depth is SAMPLE_DEPTH, 1 s at 1 kHz)
        self.applied = ros.collect(JointState, topics.APPLIED_EFFORT,
                                   QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE))

    def add_reference(self):
        self.reference_pub = self.ros.node.create_publisher(JointTrajectory, topics.REFERENCE, topics.reference_qos())
        return self.reference_pub

    def wait_matched(self) -> None:
        command_pub = self.command_pub if self.interface == "stamped" else self.array_pub
        self.ros.spin_until(lambda: (command_pub.get_subscription_count() >= 1
                                     and self.state_sub.get_publisher_count() >= 1),
                            DISCOVERY_S + 10, "plant_sim's endpoints matched")

    def wait_running(self) -> None:
        self.wait_matched()
        self.ros.spin_until(lambda: len(self.applied) > 10, DISCOVERY_S, "plant_sim applying effort")

    def command(self, effort, k: int = 0) -> None:
        msg = JointState(name=JOINTS, effort=[float(v) for v in effort])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * PERIOD_NS, 1_000_000_000)
        self.command_pub.publish(msg)

    def command_array(self, effort) -> None:
        self.array_pub.publish(Float64MultiArray(data=[float(v) for v in effort]))

    def send(self, effort, k: int = 0) -> None:
        """A command through the interface the plant listens to."""
        if self.interface == "stamped":
            self.command(effort, k)
        else:
            self.command_array(effort)


def start_plant(ros: Harness, *args: str, interface: str = "stamped") -> tuple[NodeProcess, PlantLink]:
    process = ros.start("plant_sim", "-p", "mode:=realtime", "-p", "duration:=30.0", "-p", "applied_effort_every:=1",
                        "-p", f"command_interface:={interface}", *args)
    link = PlantLink(ros, interface)
    link.wait_running()
    return process, link


@pytest.mark.parametrize("interface", ["stamped", "array"])
def test_plant_zero_effort_on_command_timeout_and_nan_commands_never_applied(ros, interface):
    run_info = ros.collect(String, topics.RUN_INFO, topics.latched_qos())
    process, link = start_plant(ros, "-p", "command_timeout:=0.2", interface=interface)
    nan, inf = float("nan"), float("inf")
    good = np.array([1.0, -2.0])
    key = ("effort_command: effort contains NaN or Inf" if interface == "stamped"
           else "effort_controller/commands: data contains NaN or Inf")

    def rejected(values) -> dict:
        return json.loads(values["rejected"])

    def send_bad(k: int) -> None:
        # the plant's realtime inputs are depth 1 (newest wins): space the bad commands out
        link.send([nan, 5.0], k)
        ros.spin_for(0.01)
        link.send([7.0, inf], k)
        ros.spin_for(0.01)
        link.send([nan, nan], k)
        ros.spin_for(0.01)

    # A: NaN/Inf commands before any valid one: rejected, counted, never applied (accepted, the plant
    # would apply them at once, being the latest command within command_timeout)
    sent = time.monotonic()
    k = 0
    while True:
        k += 1
        send_bad(k)
        found = [v for t, s in ros.diagnostics if t > sent and s.name == "/plant_sim"
                 for v in [values_of(s)] if rejected(v).get(key)]
        if found:
            break
        assert time.monotonic() - sent < 10.0, "plant_sim did not report the rejected commands"
        ros.spin_for(0.05)

    # B: valid commands until applied, and diagnostics reported while they were in effect
    def commanded_and_reported():
        nonzero = [t for t, m in link.applied if np.any(np.array(m.effort) != 0.0)]
        return nonzero and any(t > nonzero[0] and s.name == "/plant_sim" for t, s in ros.diagnostics)

    deadline = time.monotonic() + 10.0
    while not commanded_and_reported():
        assert time.monotonic() < deadline, "plant_sim did not apply the commands"
        k += 1
        link.send(good, k)
        ros.spin_for(0.02)
    during = [values_of(s) for t, s in ros.diagnostics if s.name == "/plant_sim"][-1]

    # C: bad commands while a valid one is in effect: still rejected, the valid one stays applied
    sent = time.monotonic()
    for _ in range(4):
        k += 1
        link.send(good, k)
        ros.spin_for(0.02)
        send_bad(k)
    link.send(good, k + 1)
    last_command = time.monotonic()
    last_command_ns = time.time_ns()   # the plant's stamps are on this clock (realtime: wall time)

    # D: no commands: zero effort once command_timeout has passed, and from then on
    scan = {"done": 0, "last_nonzero": None, "settled": False}

    def zero_after_last_effort():
        # the onset after the last command took effect: once a zero record came in more than the timeout
        # after it (records arrive in order, so every earlier one is in), the first zero after the last
        # nonzero record. (A harness slowed by load may let the plant time out during phase C too; that
        # zero block is followed by the last command's records.) Incremental: a predicate that went over
        # every record at each spin fell behind the 1 kHz stream.
        applied = link.applied
        for i in range(scan["done"], len(applied)):
            received, message = applied[i]
            if np.any(np.array(message.effort) != 0.0):
                scan["last_nonzero"] = i
            elif received > last_command + 0.2:
                scan["settled"] = True
        scan["done"] = len(applied)
        last = scan["last_nonzero"]
        return applied[last + 1][0] if scan["settled"] and last is not None and last + 1 < len(applied) else None

    first_zero = ros.spin_until(zero_after_last_effort, 5.0, "zero applied effort after the command timeout")
    # nothing is zeroed before the timeout: the first zero record was received more than 0.2 s after the
    # last command was sent (each delay in between, delivery both ways and tick lateness, only adds)
    assert first_zero - last_command > 0.2, first_zero - last_command
    # how long after it the command was still held is a measurement (the command's way into the plant's
    # loop under load: 6 ms once at load 13), printed: ~/applied_effort records carry their period's stamp
    records = [m for _, m in link.applied]
    held = max(i for i, m in enumerate(records) if np.any(np.array(m.effort) != 0.0))
    held_end_ns = stamp_ns(records[held]) + PERIOD_NS
    print(f"\nfirst zero record {1e3 * (first_zero - last_command):.1f} ms after the last command; the last "
          f"held period ended {(held_end_ns - last_command_ns) / 1e6:.1f} ms after it")
    ros.spin_for(0.5)
    after_zero = [np.array(m.effort) for t, m in link.applied if t >= first_zero]
    assert len(after_zero) > 1   # how many in 0.5 s is the loop's rate under load (14 once at load 12)
    assert all(np.all(e == 0.0) for e in after_zero)

    applied = [np.array(m.effort) for _, m in link.applied]
    assert any(np.array_equal(e, good) for e in applied)
    assert all(np.array_equal(e, good) or np.all(e == 0.0) for e in applied), "a NaN/Inf command was applied"

    _, values = ros.wait_diagnostics(
        "plant_sim", lambda s, v: (int(v["zero_effort_samples"]) > int(during["zero_effort_samples"])
                                   and rejected(v).get(key, 0) > rejected(during).get(key, 0)),
        after=first_zero, timeout=5.0, what="zero_effort_samples counting the timeout, phase C rejections")
    assert int(values["zero_effort_samples"]) > 0
    # counts that must add up: the plant zeroes once per tick and publishes each tick's record (every 1st),
    # stamped t_0 + (steps - 1) Ts for the tick that left it at `steps`; so between two of its diagnostics
    # (steps S_i, S_j) the zeroed count grew by the zero records stamped in (t_0 + (S_i - 1) Ts, t_0 + (S_j - 1) Ts]
    (t0,) = {json.loads(m.data)["start_time_ns"] for _, m in run_info} - {None}
    zero_stamps = [stamp_ns(m) for _, m in link.applied if np.all(np.array(m.effort) == 0.0)]
    last_record = stamp_ns(link.applied[-1][1])
    reports = [(int(v["steps"]), int(v["zero_effort_samples"])) for _, st in ros.diagnostics
               if st.name == "/plant_sim" for v in [values_of(st)]]
    first_record = stamp_ns(link.applied[0][1])
    reports = [(steps, zeroed) for steps, zeroed in reports
               if first_record <= t0 + (steps - 1) * PERIOD_NS <= last_record]
    pairs = 0
    for (s_i, z_i), (s_j, z_j) in zip(reports, reports[1:]):
        low, high = t0 + (s_i - 1) * PERIOD_NS, t0 + (s_j - 1) * PERIOD_NS
        assert z_j - z_i == sum(low < t <= high for t in zero_stamps), (s_i, z_i, s_j, z_j)
        pairs += z_j > z_i
    print(f"zeroed count = zero records between {len(reports)} plant reports ({pairs} pairs with zeroed ticks)")
    assert pairs >= 1   # at least one pair of reports with zeroed ticks between them
    assert process.popen.poll() is None


def test_late_commands_do_not_brake_the_arm_missing_ones_do(ros):
    """on_command_timeout brake: commands that keep coming but never answer the period's state (each one late,
    as a loaded controller's are) hold the arm with the latest command past brake_timeout_periods; once they
    stop, the brakes engage after brake_timeout_periods (zero effort applied, zero velocity) and not before.
    The timeout is 200 periods so that this harness, sending every 5 ms, never pauses that long by itself.

    The late commands go out from the moment the plant's command input is matched, before its loop starts: a
    plant that got no command at all for 200 periods from its start brakes, as it should, and only a fresh
    command releases it, which this harness never sends. (The test used to send its first command only after
    ten records and a gc.collect(): late in a full suite that collection took longer than 0.2 s, so the plant
    had braked at its start and applied zero to all 1,232 periods of the late commands: 3 of 3 fresh-clone runs
    and CI of 2026-12-24, never alone.) Records are told apart by their stamps (the start of their period,
    t_0 + k Ts on the system clock the harness reads too), not by when the harness took them."""
    late = np.array([1.0, -2.0])   # stamped k = 1, 2, ...: never the stamp of the period's state
    k = 0
    sent = []
    # no garbage collection while sending: late in a full suite the test process is large and a full collection
    # can pause it for a good part of the 0.2 s timeout (and did, before the first command: above)
    gc.collect()
    gc.disable()
    try:
        process = ros.start("plant_sim", "-p", "mode:=realtime", "-p", "duration:=30.0", "-p",
                            "applied_effort_every:=1", "-p", "on_command_timeout:=brake", "-p",
                            "brake_timeout_periods:=200")
        link = PlantLink(ros)
        link.wait_matched()
        until = None   # 1,000 periods of late commands once the plant runs: 5 times the timeout
        deadline = time.monotonic() + DISCOVERY_S
        while until is None or time.monotonic() < until:
            assert time.monotonic() < deadline, "plant_sim applying effort"
            k += 1
            link.send(late, k)
            # when the last command left, on both clocks (the spin after it is not part of it)
            last_command, last_command_ns = time.monotonic(), time.time_ns()
            if until is not None:
                sent.append(last_command)
            ros.spin_for(0.005)
            if until is None and len(link.applied) > 10:
                until = time.monotonic() + 1.0
    finally:
        gc.enable()
    # the harness's own pauses, apart: a gap this long between two sends is the harness, not the plant's rule
    assert max(np.diff(sent)) < 0.1, f"the harness paused {max(np.diff(sent)):.3f} s between two commands"

    def braked_after_stop():
        """The first record of a period that began after the last send with zero effort and zero velocity,
        once the records of 50 ms after it are in (and with them every record before it: reliable, in order)."""
        later = [(t, m) for t, m in link.applied if stamp_ns(m) > last_command_ns]
        zero = [(t, m) for t, m in later if np.all(np.array(m.effort) == 0.0) and np.all(np.array(m.velocity) == 0.0)]
        return zero[0] if zero and stamp_ns(later[-1][1]) > stamp_ns(zero[0][1]) + 50_000_000 else None

    braked_taken, braked = ros.spin_until(braked_after_stop, 10.0, "brakes engaged after the commands stopped")
    records = [m for _, m in link.applied if stamp_ns(m) <= last_command_ns]   # periods begun before the last send
    lag = max(t - stamp_ns(m) / 1e9 + (last_command_ns / 1e9 - last_command) for t, m in link.applied)
    first = next((i for i, m in enumerate(records) if np.array_equal(np.array(m.effort), late)), None)
    assert first is not None, (f"no period before the last send applied the late command ({len(records)} records, "
                               f"efforts {sorted({tuple(m.effort) for m in records})}, harness lag up to {lag:.3f} s)")
    during = records[first:]   # from the first period the late command took effect
    assert len(during) > 100, len(during)
    # every period held the late command: none braked (the old rule, 200 periods without a fresh command,
    # braked from 0.2 s on)
    assert all(np.array_equal(np.array(m.effort), late) for m in during), \
        sorted({tuple(m.effort) for m in during})
    # not before the 200 periods (0.2 s) without any command had gone by, counted from the send of the last one
    # (delivery both ways only adds); the plant counts whole periods from the one the command arrived in, so the
    # 200th ends up to one period less than 0.2 s after the arrival. Measured on the harness's clock when it took
    # the record (its lag only adds), this was 0.1983-0.1995 s in 3 of 3 runs of the untouched tree.
    assert braked_taken - last_command > 0.2 - PERIOD_NS / 1e9, braked_taken - last_command
    # and not long after: the period the brakes engaged in began within 0.2 s + delivery of the last send
    assert stamp_ns(braked) - last_command_ns < 0.5e9, (stamp_ns(braked) - last_command_ns) / 1e9
    after = [m for _, m in link.applied if stamp_ns(m) >= stamp_ns(braked)]
    assert all(np.all(np.array(m.effort) == 0.0) for m in after)
    positions = {tuple(m.position) for m in after}
    assert len(positions) == 1, "the arm moved while braked"
    assert process.popen.poll() is None


def test_a_command_before_the_realtime_start_is_refused_and_the_plant_runs_on(ros):
    """A command that comes while the realtime plant still waits for its graph (no t_0 yet, so no state of the run
    to answer) is refused with its reason and never applied; the plant starts once the graph is there. Such a
    command used to end the plant with a TypeError traceback (its stamp_of before t_0)."""
    process = ros.start("plant_sim", "-p", "mode:=realtime", "-p", "duration:=30.0", "-p", "applied_effort_every:=1")
    link = PlantLink(ros, reference=False)   # no reference publisher yet: the plant cannot start
    applied = link.applied
    link.wait_matched()
    for k in range(1, 51):
        link.command([3.0, -4.0], k)
        ros.spin_for(0.01)
    assert process.popen.poll() is None, process.stderr()[-3000:]
    assert not applied, "the plant ran without a reference publisher"
    key = f"{topics.EFFORT_COMMAND}: a command before the run's start (no state to answer yet)"
    link.add_reference()   # now it can start
    ros.wait_diagnostics("plant_sim", lambda s, v: json.loads(v["rejected"]).get(key, 0) >= 1, timeout=DISCOVERY_S,
                         what=f"rejected[{key!r}] >= 1")
    ros.spin_until(lambda: len(applied) > 100, DISCOVERY_S, "plant_sim applying effort")
    assert all(np.all(np.array(m.effort) == 0.0) for _, m in applied), "a command from before the start was applied"
    assert process.popen.poll() is None


def _subscription_qos(ros: Harness, topic: str, node_name: str):
    """The reliability of ``node_name``'s subscription to ``topic``, as the ROS graph (rcl) reports it (the graph
    carries no history depth: DDS discovery does not announce it)."""
    def found():
        return [info for info in ros.node.get_subscriptions_info_by_topic(topic) if info.node_name == node_name]

    (info,) = ros.spin_until(found, DISCOVERY_S, f"{node_name}'s subscription to {topic}")
    return info.qos_profile.reliability


@pytest.mark.parametrize("mode", ["realtime", "lockstep"])
def test_realtime_loop_inputs_are_best_effort_and_lockstep_ones_reliable(ros, mode):
    """The loop's inputs in realtime: newest wins, no repairs that would come after their period (ROS's
    sensor-data convention); lockstep must lose no state or command. The writers stay reliable, so a reliable
    reader (the recorder) still gets every message."""
    ros.start("plant_sim", "-p", f"mode:={mode}", "-p", "duration:=30.0")
    ros.start("tvsc_controller", "-p", f"mode:={mode}")
    expected = ReliabilityPolicy.BEST_EFFORT if mode == "realtime" else ReliabilityPolicy.RELIABLE
    assert _subscription_qos(ros, "/" + topics.EFFORT_COMMAND, "plant_sim") == expected
    assert _subscription_qos(ros, "/" + topics.JOINT_STATES, "tvsc_controller") == expected
    publishers = {info.node_name: info.qos_profile.reliability
                  for topic in (topics.JOINT_STATES, topics.EFFORT_COMMAND)
                  for info in ros.node.get_publishers_info_by_topic("/" + topic)}
    assert publishers == {"plant_sim": ReliabilityPolicy.RELIABLE, "tvsc_controller": ReliabilityPolicy.RELIABLE}


def test_plant_effort_limit(ros):
    process, link = start_plant(ros, "-p", "plant.effort_limit:=[5.0,5.0]")
    since = len(link.applied)

    def limited():
        return any(np.array_equal(np.array(m.effort), [5.0, -5.0]) for _, m in link.applied[since:])

    deadline = time.monotonic() + 10.0
    k = 0
    while not limited():
        assert time.monotonic() < deadline, "plant_sim did not apply the limited command"
        k += 1
        link.command([100.0, -100.0], k)
        ros.spin_for(0.02)
    commanded = time.monotonic()
    for _ in range(10):
        link.command([100.0, -100.0], k)
        ros.spin_for(0.02)
    applied = np.array([m.effort for _, m in link.applied])
    assert np.max(np.abs(applied)) <= 5.0
    _, values = ros.wait_diagnostics("plant_sim", lambda s, v: int(v["effort_limited_samples"]) > 0,
                                     after=commanded, timeout=5.0, what="effort_limited_samples > 0")
    assert process.popen.poll() is None


def test_plant_effort_limit_changes_at_run_time_and_foreign_parameters_are_refused(ros):
    process, link = start_plant(ros, "-p", "plant.effort_limit:=[5.0,5.0]")
    client = AsyncParameterClient(ros.node, "plant_sim")
    assert client.wait_for_services(timeout_sec=10.0)
    result = _set(ros, client, "plant.effort_limit", Parameter.Type.DOUBLE_ARRAY, [2.0, 3.0])
    assert result.successful, result.reason
    since = len(link.applied)
    deadline = time.monotonic() + 10.0
    k = 0
    while not any(np.array_equal(np.array(m.effort), [2.0, -3.0]) for _, m in link.applied[since:]):
        assert time.monotonic() < deadline, "the new effort limit was not applied"
        k += 1
        link.command([100.0, -100.0], k)
        ros.spin_for(0.02)
    refused = _set(ros, client, "sliding_mode.beta", Parameter.Type.DOUBLE_ARRAY, [60.0, 60.0])
    assert not refused.successful and "controller" in refused.reason
    negative = _set(ros, client, "plant.effort_limit", Parameter.Type.DOUBLE_ARRAY, [-1.0, 3.0])
    assert not negative.successful and "effort_limit" in negative.reason
    assert process.popen.poll() is None


# --- 6. lockstep start without a trajectory_publisher -----------------------------------------------
def test_lockstep_start_timeout_names_the_missing_node(ros):
    controller = ros.start("tvsc_controller")
    plant = ros.start("plant_sim", "-p", "start_timeout:=3.0")
    plant.expect_failure = True
    try:
        code = plant.popen.wait(timeout=15.0)
    except subprocess.TimeoutExpired:
        pytest.fail("plant_sim still waiting 15 s after start with start_timeout 3 s")
    elapsed = time.monotonic() - plant.started
    assert code != 0
    assert 3.0 <= elapsed <= 10.0, elapsed
    error = plant.stderr()
    assert "trajectory_publisher" in error, error
    assert "tvsc_controller" in error, error  # it says which controller waits for the reference
    assert controller.popen.poll() is None


def test_lockstep_start_timeout_without_controller(ros):
    plant = ros.start("plant_sim", "-p", "start_timeout:=2.0")
    plant.expect_failure = True
    code = plant.popen.wait(timeout=15.0)
    assert code != 0
    assert "controller" in plant.stderr()


def test_thread_priority_puts_the_loop_on_sched_fifo(ros):
    """ros2_control's thread_priority / cpu_affinity convention, loop threads only: in a realtime plant started by
    hand the thread that runs the loop (the main thread) and the middleware's receive threads that wake it
    (Fast DDS ``dds.udp.<port>``, ``dds.shm.<port>``) run SCHED_FIFO 10, pinned; every other thread of the
    process (rclpy's, the middleware's event and discovery threads) normal scheduling."""
    cpu = min(os.sched_getaffinity(0))
    process, _ = start_plant(ros, "-p", "thread_priority:=10", "-p", f"cpu_affinity:={cpu}")
    pid = process.popen.pid
    threads = {int(tid): open(f"/proc/{pid}/task/{tid}/comm").read().strip() for tid in os.listdir(f"/proc/{pid}/task")}
    loop = {tid for tid, name in threads.items() if tid == pid or re.fullmatch(r"dds\.(udp|shm)\.\d+", name)}
    assert len(threads) > len(loop) > 1, threads
    if os.geteuid() == 0:
        for tid in threads:
            policy = os.sched_getscheduler(tid) & ~os.SCHED_RESET_ON_FORK
            if tid in loop:
                assert (policy, os.sched_getparam(tid).sched_priority) == (os.SCHED_FIFO, 10), threads[tid]
                assert os.sched_getaffinity(tid) == {cpu}, threads[tid]
            else:
                assert policy == os.SCHED_OTHER, threads[tid]
    else:  # without the right the node keeps running on normal scheduling and says so
        assert os.sched_getscheduler(pid) == os.SCHED_OTHER
    assert process.popen.poll() is None


# --- the reference path: trajectories in, sampled locally ------------------------------------------
def trajectory_msg(times_ns, positions, velocities=None, accelerations=None, names=JOINTS, origin_ns=0):
    points = []
    for i, t in enumerate(times_ns):
        sec, nanosec = divmod(int(t) - origin_ns, 1_000_000_000)
        point = JointTrajectoryPoint(positions=[float(v) for v in positions[i]],
                                     time_from_start=Duration(sec=sec, nanosec=nanosec))
        if velocities is not None and velocities[i] is not None:
            point.velocities = [float(v) for v in velocities[i]]
        if accelerations is not None and accelerations[i] is not None:
            point.accelerations = [float(v) for v in accelerations[i]]
        points.append(point)
    msg = JointTrajectory(joint_names=list(names), points=points)
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(origin_ns, 1_000_000_000)
    return msg


def test_bad_trajectories_are_rejected_and_never_reach_the_law(ros):
    process, link = start_controller(ros, "-p", "stale_periods:=100000")
    core = core_controller(scenario_params())
    q_ref, q_ref_dot, q_ref_ddot = (np.array(v) for v in REFERENCE)
    np.testing.assert_allclose(link.first_answer(reference_msg(0, *REFERENCE), state_msg(0, moving_q(0))),
                               core.update(moving_q(0), None, q_ref, q_ref_dot, q_ref_ddot).effort,
                               rtol=1e-12, atol=1e-9)
    nan = float("nan")
    k0 = 50   # each bad trajectory would replace the held one from sample 50 on
    times = [stamp_of(k0 + i) for i in range(3)]
    good = [[0.9, 0.9]] * 3
    bad = {
        "reference: point times must increase strictly":
            trajectory_msg([times[0], times[2], times[1]], good, good, good),
        "reference: positions of point 1 contain NaN or Inf":
            trajectory_msg(times, [[0.9, 0.9], [nan, 0.9], [0.9, 0.9]], good, good),
        "reference: velocities of point 2 contain NaN or Inf":
            trajectory_msg(times, good, [[0.0, 0.0], [0.0, 0.0], [0.0, float("inf")]], good),
        "reference: positions of point 0 has 3 values, expected 2":
            trajectory_msg(times, [[0.9, 0.9, 0.9]] * 3, good, good),
        "reference: joint names ['joint1', 'elbow'] do not match ['joint1', 'joint2']":
            trajectory_msg(times, good, good, good, names=["joint1", "elbow"]),
        "reference: velocities on 2 of 3 points": trajectory_msg(times, good, [[0.0, 0.0], None, [0.0, 0.0]]),
        "reference: trajectory has no points": trajectory_msg([], []),
    }
    for key, message in bad.items():
        sent = time.monotonic()
        link.reference_pub.publish(message)
        ros.wait_diagnostics("tvsc_controller", lambda s, v: json.loads(v["rejected"]).get(key) == 1,
                             after=sent, timeout=5.0, what=f"counting {key!r}")
    # none of them replaced the held reference: states at and after sample 50 get the law on REFERENCE
    for k in range(1, 4):
        core.update(moving_q(k), None, q_ref, q_ref_dot, q_ref_ddot)
        link.ask(state_msg(k, moving_q(k)))
    for k in (k0, k0 + 1, k0 + 2):
        np.testing.assert_allclose(link.ask(state_msg(k, moving_q(k))),
                                   core.update(moving_q(k), None, q_ref, q_ref_dot, q_ref_ddot,
                                               elapsed=(k0 - 3) * 1e-3 if k == k0 else None).effort,
                                   rtol=1e-12, atol=1e-9)
    assert process.popen.poll() is None


@pytest.mark.parametrize("action", ["zero", "hold"])
def test_a_state_the_reference_does_not_cover_gets_the_stale_action(ros, action):
    process, link = start_controller(ros, "-p", "stale_periods:=100000", "-p", f"stale_action:={action}")
    core = core_controller(scenario_params())
    q_ref, q_ref_dot, q_ref_ddot = (np.array(v) for v in REFERENCE)
    reference = reference_msg(0, *REFERENCE, points=10)   # covers samples 0 ... 9
    link.first_answer(reference, state_msg(0, moving_q(0)))
    core.update(moving_q(0), None, q_ref, q_ref_dot, q_ref_ddot)
    beyond = link.ask(state_msg(12, moving_q(12)))
    if action == "zero":
        np.testing.assert_array_equal(beyond, [0.0, 0.0])
    else:   # the reference held at its last point, at rest
        expected = core.update(moving_q(12), None, q_ref, np.zeros(2), np.zeros(2), elapsed=12e-3).effort
        np.testing.assert_allclose(beyond, expected, rtol=1e-12, atol=1e-9)
        assert np.min(np.abs(beyond)) > 1.0
    status, values = ros.wait_diagnostics(
        "tvsc_controller", lambda s, v: json.loads(v["reference_not_covering"])["after_end"] == 1,
        timeout=5.0, what="counting the uncovered state")
    assert status.level == DiagnosticStatus.WARN


@pytest.mark.parametrize("action", ["zero", "hold"])
def test_a_controller_that_has_no_reference_yet_sends_no_command_at_all(ros, action):
    """States before any reference (a restarted controller whose late-joiner chunks are late) get no answer,
    whatever the stale action: a zero effort would release the plant's brakes (bench faults, 2026-12-23: a
    restarted controller without the reference for 2.8 s sent zeros and the arm fell 13.7 rad). Its stale-state
    watchdog sends nothing either. Then the reference comes, and the next state gets the law's answer."""
    process, link = start_controller(ros, "-p", "stale_periods:=20", "-p", f"stale_action:={action}")
    for k in range(5):
        link.state_pub.publish(state_msg(k, moving_q(k)))
        ros.spin_for(0.01)
    # (the realtime input keeps the newest state only: one that came right behind another may replace it)
    ros.wait_diagnostics("tvsc_controller", lambda s, v: json.loads(v["reference_not_covering"])["none_yet"] >= 1,
                         timeout=DISCOVERY_S, what="counting states without a reference")
    ros.spin_for(0.5)   # the watchdog: 20 periods without a state are long past
    assert link.commands == [] and link.arrays == [], (link.commands[:2], link.arrays[:2])
    core = core_controller(scenario_params())
    q_ref, q_ref_dot, q_ref_ddot = (np.array(v) for v in REFERENCE)
    answer = link.first_answer(reference_msg(0, *REFERENCE), state_msg(10, moving_q(10)))
    np.testing.assert_allclose(answer, core.update(moving_q(10), None, q_ref, q_ref_dot, q_ref_ddot).effort,
                               rtol=1e-12, atol=1e-9)
    assert process.popen.poll() is None


def test_a_late_or_restarted_controller_picks_the_reference_up_by_itself(ros):
    """trajectory_publisher first (it follows the run_info published here, as the plant's), the controller
    later: transient local hands it the reference around the present; and again after a SIGKILL."""
    from std_msgs.msg import String

    info = ros.node.create_publisher(String, topics.RUN_INFO, topics.latched_qos())
    params = scenario_params()
    origin = time.time_ns()   # a realtime run's t_0 (the nodes run on wall time here)
    info.publish(String(data=json.dumps({**params, "start_time_ns": origin, "duration": 60.0, "mode": "realtime"})))
    chunks = ros.collect(JointTrajectory, topics.REFERENCE, topics.reference_qos())
    ros.start("trajectory_publisher")
    ros.spin_until(lambda: len(chunks) >= 25, DISCOVERY_S + 10, "the reference published ahead")
    for attempt in ("late", "restarted"):
        process = ros.start("tvsc_controller", "-p", "mode:=realtime")
        started = time.monotonic()
        status, values = ros.wait_diagnostics(
            "tvsc_controller", lambda s, v: v.get("reference_span_s", "None") != "None", after=started,
            timeout=DISCOVERY_S + 10, what=f"holding the reference ({attempt})")
        present = (time.time_ns() - origin) / 1e9
        first, last = (float(x) - origin / 1e9 for x in values["reference_span_s"].split("-"))
        # it holds the reference around the present, and the horizon (0.5 s) ahead of it
        assert first <= present and last >= present + 0.2, (attempt, first, last, present)
        if attempt == "late":
            process.popen.kill()
            process.popen.wait()
            process.expect_failure = True


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def test_every_node_idles_at_low_cpu_and_exits_on_sigint_and_sigterm(ros, tmp_path):
    """Each executable on the EventsExecutor (spin_once loop), nothing to do: CPU well under 5 % of a core;
    SIGINT and SIGTERM each end it within seconds with its shutdown report (the recorder: a closed bag)."""
    from vsc_ros.bag.reader import open_bag

    domains = itertools.count(210)   # each process alone on a domain: nothing to talk to, nothing to do

    def alone(process_starter, *args):
        saved = ros.env
        ros.env = dict(saved, ROS_DOMAIN_ID=str(next(domains)))
        try:
            return process_starter(*args)
        finally:
            ros.env = saved

    def start_all(round_name):
        return {
            # the plant waits for a graph that never comes
            "plant_sim": alone(ros.start, "plant_sim", "-p", "start_timeout:=600.0"),
            "trajectory_publisher": alone(ros.start, "trajectory_publisher"),
            "tvsc_controller": alone(ros.start, "tvsc_controller", "-p", "mode:=realtime"),
            "mcap_recorder": alone(ros.start, "mcap_recorder", "-p", f"bag_dir:={tmp_path / round_name}"),
            "vsc_container": alone(ros.start_container, ["trajectory_publisher", "tvsc_controller"]),
        }

    for round_name, signum in (("sigint", signal.SIGINT), ("sigterm", signal.SIGTERM)):
        processes = start_all(round_name)
        ros.spin_for(6.0)   # past start-up work (imports, tables)
        before = {name: _cpu_seconds(p.popen.pid) for name, p in processes.items()}
        ros.spin_for(3.0)
        idle = {name: (_cpu_seconds(p.popen.pid) - before[name]) / 3.0 for name, p in processes.items()}
        # under 5 % of a core per node: the container holds two (each with its timers: CI, 2026-12-19, 0.030 for
        # the trajectory node and 0.023 for the controller alone)
        nodes_in = {"vsc_container": 2}
        assert all(cores < 0.05 * nodes_in.get(name, 1) for name, cores in idle.items()), idle
        for process in processes.values():
            process.popen.send_signal(signum)
        for name, process in processes.items():
            try:
                code = process.popen.wait(timeout=10)
            except subprocess.TimeoutExpired:
                raise AssertionError(f"{name} did not exit within 10 s of {signal.Signals(signum).name}")
            assert code == 0, (name, code, process.stderr()[-2000:])
            assert "VSC_ROS_REPORT" in process.stdout(), name
        assert open_bag(tmp_path / round_name).closed



def test_a_recorder_interrupted_while_it_starts_leaves_a_closed_bag(ros, tmp_path):
    """SIGINT the moment the bag is on disk, while the recorder still builds its subscriptions and timers:
    rclpy's handler invalidates the context, the next create_* raises; the bag must still be closed (CI,
    2026-12-19: a SIGINT 1.0-1.4 s after start left it open and empty, exit 0)."""
    from vsc_ros.bag.reader import open_bag

    for attempt in range(3):
        bag = tmp_path / f"bag{attempt}"
        saved = ros.env
        ros.env = dict(saved, ROS_DOMAIN_ID=str(230 + attempt))   # alone: nothing to record
        try:
            recorder = ros.start("mcap_recorder", "-p", f"bag_dir:={bag}")
        finally:
            ros.env = saved
        deadline = time.monotonic() + 60
        while not (bag / "metadata.yaml").exists() and recorder.popen.poll() is None:
            assert time.monotonic() < deadline, "the recorder wrote no metadata.yaml within 60 s"
            time.sleep(0.001)
        recorder.popen.send_signal(signal.SIGINT)
        recorder.expect_failure = True   # its exit status is checked here, not by the harness
        assert recorder.popen.wait(timeout=20) == 0, recorder.stderr()[-2000:]
        assert open_bag(bag).closed, (attempt, recorder.stdout()[-1000:], recorder.stderr()[-1000:])

def _thread_niceness(pid: int) -> dict:
    """tid -> niceness of every thread of ``pid``, as the kernel reports it (field 19 of /proc/PID/task/TID/stat)."""
    return {int(task.name): int((task / "stat").read_text().rsplit(")", 1)[1].split()[16])
            for task in Path(f"/proc/{pid}/task").iterdir()}


def test_a_background_node_runs_every_thread_at_its_niceness(ros, tmp_path):
    """``nice`` (recorder, trajectory node; vsc-ros run's realtime graph gives the recorder plan.BACKGROUND_NICE) lowers
    every thread of the process (the middleware's included, which take its messages), not the main one only."""
    processes = {"trajectory_publisher": ros.start("trajectory_publisher", "-p", "nice:=7"),
                 "mcap_recorder": ros.start("mcap_recorder", "-p", f"bag_dir:={tmp_path / 'bag'}", "-p", "nice:=5"),
                 "plain": ros.start("trajectory_publisher", "-r", "__node:=plain_trajectory")}
    expected = {"trajectory_publisher": 7, "mcap_recorder": 5, "plain": 0}
    deadline = time.monotonic() + 60
    seen = {}
    while time.monotonic() < deadline:
        seen = {name: _thread_niceness(p.popen.pid) for name, p in processes.items()}
        # applied once the node exists: a process of several threads whose values are all the expected one
        if all(len(seen[name]) > 3 and set(seen[name].values()) == {value} for name, value in expected.items()):
            break
        time.sleep(0.2)
    assert {name: sorted(set(values.values())) for name, values in seen.items()} == \
        {name: [value] for name, value in expected.items()}, seen
    assert all(len(values) > 3 for values in seen.values()), seen   # the DDS threads were there to be set


def _graph_as_seen(ros: Harness, names) -> dict:
    """What ``ros2 node list``, ``ros2 topic list -t`` and ``ros2 param list`` would show of ``names``."""
    from rcl_interfaces.srv import ListParameters

    node = ros.node
    ros.spin_until(lambda: set(names) <= {n for n, _ in node.get_node_names_and_namespaces()},
                   DISCOVERY_S + 10, f"nodes {names}")
    view = {"nodes": sorted(n for n, _ in node.get_node_names_and_namespaces() if n in names)}
    ros.spin_for(1.0)   # every endpoint of the nodes discovered, not only the first
    for name in names:
        ros.spin_until(lambda: node.get_publisher_names_and_types_by_node(name, "/"), DISCOVERY_S, name)
        view[f"{name} publishes"] = sorted((t, tuple(ty)) for t, ty in
                                           node.get_publisher_names_and_types_by_node(name, "/"))
        view[f"{name} subscribes"] = sorted((t, tuple(ty)) for t, ty in
                                            node.get_subscriber_names_and_types_by_node(name, "/"))
        client = node.create_client(ListParameters, f"/{name}/list_parameters")
        assert client.wait_for_service(timeout_sec=DISCOVERY_S), name
        future = client.call_async(ListParameters.Request())
        ros.spin_until(future.done, 10.0, f"{name} list_parameters")
        view[f"{name} parameters"] = sorted(future.result().result.names)
        node.destroy_client(client)
    return view


def test_composed_nodes_look_exactly_like_separate_processes(ros):
    """``vsc_container`` composing trajectory_publisher and tvsc_controller: the same node names, topics
    (with types) and parameters as the two executables started on their own."""
    names = ["trajectory_publisher", "tvsc_controller"]
    separate = [ros.start(name) for name in names]
    seen_separate = _graph_as_seen(ros, names)
    for process in separate:
        assert process.stop() is None
    ros.processes.clear()
    ros.spin_until(lambda: not {n for n, _ in ros.node.get_node_names_and_namespaces()} & set(names),
                   DISCOVERY_S + 10, "the separate nodes gone from the graph")
    ros.start_container(names)
    seen_composed = _graph_as_seen(ros, names)
    assert seen_composed == seen_separate
    assert ("/reference", ("trajectory_msgs/msg/JointTrajectory",)) in seen_composed["tvsc_controller subscribes"]
    assert ("/effort_command", ("sensor_msgs/msg/JointState",)) in seen_composed["tvsc_controller publishes"]


@pytest.mark.parametrize("allowed", [False, True])
def test_plant_that_ends_an_uncontrolled_run_exits_3_with_the_reason(ros, allowed):
    """A realtime run that gets to its end after commands stopped (zero effort after the command timeout)
    ends plant_sim with exit status 3 and one line naming why (ros2 run / ros2 launch see it), unless
    allow_degraded; a run stopped early (SIGINT) is not judged (every other test here stops its plant so)."""
    process, link = start_plant(ros, "-p", "command_timeout:=0.2", "-p", "duration:=2.0",
                                "-p", f"allow_degraded:={'true' if allowed else 'false'}")
    for k in range(1, 50):
        link.send([1.0, -2.0], k)
        ros.spin_for(0.005)
    try:
        process.popen.wait(timeout=30)
    except subprocess.TimeoutExpired:
        raise AssertionError("plant_sim did not end its 2 s run") from None
    process.expect_failure = True   # judged here
    stderr = process.stderr()
    if allowed:
        assert process.popen.returncode == 0, stderr
        assert "degraded run" in stderr and "(allowed)" in stderr, stderr
    else:
        assert process.popen.returncode == 3, stderr
        lines = [line for line in stderr.splitlines() if "degraded run" in line]
        assert len(lines) == 1 and "zero effort on every joint after the first command" in lines[0], stderr
        assert "Traceback" not in stderr


@pytest.mark.parametrize("take_interval", [0.0, 0.2])
def test_the_recorder_writes_every_message_at_its_reception_time(ros, tmp_path, take_interval):
    """The recorder's batched takes (``take_interval``, issue 16) lose nothing, not even what came in since the
    last take when SIGINT ends it, and give each message its reception time, not the take's: with takes 0.2 s
    apart a message waits 0.1 s for its take on average, while it reaches the recorder within milliseconds.
    Read back with the mcap library (not the project's reader); log times in file order never go back."""
    from mcap.reader import make_reader

    bag = tmp_path / "bag"
    recorder = ros.start("mcap_recorder", "-p", f"bag_dir:={bag}", "-p", "topics:=[joint_states]",
                         "-p", f"take_interval:={take_interval}")
    ready = ros.collect(String, "/mcap_recorder/ready", topics.latched_qos())
    publisher = ros.node.create_publisher(JointState, topics.JOINT_STATES, topics.sample_qos())
    ros.spin_until(lambda: ready, DISCOVERY_S + 10, "mcap_recorder/ready")
    published = 0
    next_send = time.monotonic()
    while published < 600:   # 500 Hz for 1.2 s; the last ones go out right before the SIGINT
        now = time.monotonic()
        if now < next_send:
            time.sleep(next_send - now)
        msg = JointState(name=JOINTS, position=[0.1 * published, 0.0], velocity=[0.0, 0.0])
        ns_to_stamp(time.time_ns(), msg.header.stamp)
        publisher.publish(msg)
        published += 1
        next_send += 0.002
    ros.spin_for(0.05)   # in flight: reached the recorder's queue, not necessarily taken
    assert recorder.stop() is None
    lags, log_times = [], []
    for path in sorted(bag.glob("*.mcap")):
        with open(path, "rb") as stream:
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
                log_times.append(message.log_time)
                if channel.topic == "/joint_states":
                    lags.append((message.log_time - message.publish_time) / 1e6)
    assert len(lags) == published, f"{len(lags)} of {published} states recorded (take_interval {take_interval})"
    assert all(b >= a for a, b in zip(log_times, log_times[1:])), "log times go back in file order"
    # reception within milliseconds of the publish; a take-time log time would lag 100 ms on average
    assert float(np.median(lags)) < 20.0, (take_interval, np.percentile(lags, [0, 50, 100]))
    assert min(lags) >= -1.0, min(lags)   # one wall clock: no message is logged before it was stamped


def test_the_recorder_of_a_standby_pair_is_ready_only_once_both_controllers_publish(ros, tmp_path):
    """``command_publishers:=2`` (a hot-standby run): the recorder says ~/ready only once it has matched two
    writers on the command topic. With one, the plant started while the recorder had matched only the standby,
    and the primary's first 150 ms of commands were not in the bag (CI, 2026-12-20)."""
    bag = tmp_path / "bag"
    ros.start("mcap_recorder", "-p", f"bag_dir:={bag}", "-p", "topics:=[joint_states, effort_command]",
              "-p", "command_publishers:=2")
    ready = ros.collect(String, "/mcap_recorder/ready", topics.latched_qos())
    writers = [ros.node.create_publisher(JointState, topic, topics.sample_qos())
               for topic in (topics.JOINT_STATES, topics.EFFORT_COMMAND)]
    # the recorder has matched both our writers (their subscription counts), then a second more: it waits
    ros.spin_until(lambda: all(w.get_subscription_count() for w in writers), DISCOVERY_S, "the recorder's readers")
    ros.spin_for(1.0)
    assert not ready, "ready with one of the pair's two command publishers"
    ros.node.create_publisher(JointState, topics.EFFORT_COMMAND, topics.sample_qos())
    ros.spin_until(lambda: ready, DISCOVERY_S + 10, "mcap_recorder/ready after the second command publisher")


def test_a_pair_controller_feeds_the_states_queued_behind_the_newest_to_its_law(ros):
    """A controller of a hot-standby pair (here the primary, active from t_0) that could not run while states
    came (SIGSTOP) takes every queued state on waking: its answer to the newest is the law's after all of
    them in order (one-period backward differences), not the law's after a 4-period gap, which is what a
    depth-1 subscription left it (a 13 N m step at a takeover in bench faults, 2026-12-23). The motion bends
    (20 rad/s^2) around the reference so the sliding surfaces stay inside the boundary layer, where the two
    velocity estimates give different efforts; the expected values are the ROS-free law's."""
    info = ros.node.create_publisher(String, topics.RUN_INFO, topics.latched_qos())
    params = scenario_params()
    info.publish(String(data=json.dumps({**params, "start_time_ns": stamp_of(0), "duration": 60.0,
                                         "mode": "realtime"})))
    process, link = start_controller(ros, "-p", "redundancy:=primary", "-p", "stale_periods:=100000")
    q_ref, q_ref_dot, q_ref_ddot = (np.array(v) for v in REFERENCE)
    last, bend = 40, np.array([20.0, -20.0])

    def q_at(k):   # through the reference point at k = last, with its velocity, bending
        dt = (k - last) * PERIOD_NS / 1e9
        return q_ref + q_ref_dot * dt + 0.5 * bend * dt ** 2

    def law(states, gaps):
        controller = core_controller(params)
        effort = None
        for k, gap in zip(states, gaps):
            effort = controller.update(q_at(k), None, q_ref, q_ref_dot, q_ref_ddot,
                                       elapsed=None if gap == 1 else gap * PERIOD_NS / 1e9).effort
        return effort

    link.first_answer(reference_msg(0, *REFERENCE, points=400), state_msg(0, q_at(0)))
    for k in range(1, last - 3):
        link.ask(state_msg(k, q_at(k)))
    queued = list(range(last - 3, last + 1))
    process.popen.send_signal(signal.SIGSTOP)
    try:
        for k in queued:
            link.state_pub.publish(state_msg(k, q_at(k)))
        ros.spin_for(0.3)   # delivered to its process's sockets while it is stopped
    finally:
        process.popen.send_signal(signal.SIGCONT)
    answer = ros.spin_until(lambda: link.answer_to(stamp_of(last), 0), 5.0, "the answer to the newest state")
    caught_up = law(range(last + 1), [1] * (last + 1))
    after_gap = law(list(range(last - 3)) + [last], [1] * (last - 3) + [4])
    print(f"\nanswer {list(answer.effort)}; the law over every state {caught_up}, after the gap {after_gap}")
    assert np.max(np.abs(caught_up - after_gap)) > 5.0   # the two differ: the check below can tell them apart
    np.testing.assert_allclose(answer.effort, caught_up, rtol=1e-9, atol=1e-9)
