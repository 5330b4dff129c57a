"""A bag of a ROS-free simulation, message for message as the ROS graph records it (topics.py).

``write_simulation_bag(result, params, bag_dir)`` serializes every control sample k of a
:class:`vsc_ros.core.simulation.SimulationResult` as the real messages (``rclpy.serialization``), stamped
t_k = k Ts (sim time), log time = stamp, and writes them with :class:`vsc_ros.bag.writer.BagWriter`.
Used by the tests and for analysing or comparing simulations with the bag tools. Needs the ROS
message packages (``sensor_msgs``, ``trajectory_msgs``, ``std_msgs``, ``diagnostic_msgs``).

Every float64[] field is filled (zeros where the contract has nothing): with an empty float64[]
after other fields, ``rclpy.serialization`` returns a buffer with trailing junk bytes that rosbags'
strict reader rejects (see test_bag.py).
"""
from __future__ import annotations

import json
import os

import numpy as np

from vsc_ros.core.statistics import summary
from vsc_ros.ros import interface as T

__all__ = ["write_simulation_bag"]


def _stamp(ns: int):
    from builtin_interfaces.msg import Time

    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def _jsonable(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


def write_simulation_bag(result, params: dict, bag_dir: str | os.PathLike, *,
                         compute_time_us=None, stop_after: int | None = None, close: bool = True,
                         diagnostics: bool = True, **writer_options):
    """Write ``result`` as a recorded bag; returns the :class:`BagWriter` (closed unless ``close``).

    ``compute_time_us``: (N,) values for the signals' ``compute_time_us`` entry (default: zeros).
    ``stop_after``: write only the first samples (with ``close=False``: a recording cut short).
    """
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from vsc_ros.bag.writer import BagWriter

    N = len(result.t) if stop_after is None else min(len(result.t), int(stop_after))
    node = T.CONTROLLER_NODES.get(params.get("controller", "tvsc"), "controller")
    ct = np.zeros(len(result.t)) if compute_time_us is None else np.asarray(compute_time_us, dtype=float)
    period_ns = int(round(float(params.get("control_period", np.median(np.diff(result.t)))) * 1e9))
    w = BagWriter(bag_dir, **writer_options)
    _add_topics(w, "/" + T.signals_topic(node), diagnostics)
    info = String(data=json.dumps({k: _jsonable(v) for k, v in params.items()}))
    w.write(_absolute(T.RUN_INFO), serialize_message(info), 0)
    for k in range(N):
        ns = k * period_ns
        for topic, msg in _sample_messages(result, k, ns, node, ct[k]):
            w.write(topic, serialize_message(msg), ns)
        if diagnostics and ((k + 1) % max(1, int(round(1e9 / period_ns))) == 0 or k == N - 1):
            # 1 Hz, and once at the end
            w.write(T.DIAGNOSTICS, serialize_message(_diagnostics(node, ct[max(0, k - 999):k + 1], k, ns)), ns)
    if close:
        w.close()
    return w


def _absolute(relative: str) -> str:
    return relative if relative.startswith("/") else "/" + relative


def _add_topics(writer, signals_topic: str, diagnostics: bool) -> None:
    """The topics of the ROS graph's recording, with their types (run_info latched)."""
    writer.add_topic(_absolute(T.RUN_INFO), "std_msgs/msg/String",
                     qos={"durability": "transient_local", "depth": 1})
    for rel, typ in ((T.JOINT_STATES, "sensor_msgs/msg/JointState"),
                     (T.REFERENCE, "trajectory_msgs/msg/JointTrajectory"),
                     (T.EFFORT_COMMAND, "sensor_msgs/msg/JointState"),
                     (T.EFFORT_COMMANDS_ROS2_CONTROL, "std_msgs/msg/Float64MultiArray"),
                     (T.APPLIED_EFFORT, "sensor_msgs/msg/JointState")):
        writer.add_topic(_absolute(rel), typ)
    writer.add_topic(signals_topic, "sensor_msgs/msg/JointState")
    if diagnostics:
        writer.add_topic(T.DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray")


def _sample_messages(result, k: int, ns: int, node: str, compute_time_us: float) -> list[tuple[str, object]]:
    """(topic, message) of control sample k as the graph publishes them, in the order recorded."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    names = list(result.joint_names)
    zeros = [0.0] * len(names)
    commanded = getattr(result, "commanded_effort", result.effort)

    def joint_state(position, velocity, effort, labels=names):
        msg = JointState(name=labels, position=position, velocity=velocity, effort=effort)
        msg.header.stamp = _stamp(ns)
        return msg

    ref = JointTrajectory(joint_names=names, points=[JointTrajectoryPoint(
        positions=result.q_ref[k].tolist(), velocities=result.q_ref_dot[k].tolist(),
        accelerations=zeros, effort=zeros)])
    ref.header.stamp = _stamp(ns)
    signal_names = list(result.signals)
    values = ([float(result.signals[s][k, j]) for s in signal_names for j in range(len(names))]
              + [float(compute_time_us)])
    labels = [f"{s}.{j}" for s in signal_names for j in names] + ["compute_time_us"]
    return [
        (_absolute(T.REFERENCE), ref),
        (_absolute(T.JOINT_STATES), joint_state(result.q[k].tolist(), result.q_dot[k].tolist(),
                                                result.effort[k - 1].tolist() if k else zeros)),
        ("/" + T.signals_topic(node), joint_state(values, [0.0] * len(values), [0.0] * len(values), labels)),
        (_absolute(T.EFFORT_COMMAND), joint_state(zeros, zeros, commanded[k].tolist())),
        (_absolute(T.EFFORT_COMMANDS_ROS2_CONTROL), Float64MultiArray(data=commanded[k].tolist())),
        (_absolute(T.APPLIED_EFFORT), joint_state(zeros, zeros, result.effort[k].tolist())),
    ]


def _diagnostics(node: str, window: np.ndarray, k: int, ns: int):
    """The DiagnosticArray of the controller's 1 Hz status over the compute times in ``window``."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    status = DiagnosticStatus(level=b"\x00", name=f"{node}: control loop", message="ok",
                              hardware_id="sim", values=[
                                  KeyValue(key="compute_time_median_us", value=f"{np.median(window):.3f}"),
                                  KeyValue(key="compute_time_max_us", value=f"{window.max():.3f}"),
                                  KeyValue(key="samples", value=str(k + 1)),
                                  KeyValue(key="compute_time", value=json.dumps(
                                      summary(window, (), mean=True, suffix="_us")))])
    arr = DiagnosticArray(status=[status])
    arr.header.stamp = _stamp(ns)
    return arr
