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
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, String
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from vsc_ros.bag.writer import BagWriter

    names = list(result.joint_names)
    n = len(names)
    N = len(result.t)
    if stop_after is not None:
        N = min(N, int(stop_after))
    zeros = [0.0] * n
    controller = params.get("controller", "tvsc")
    node = T.CONTROLLER_NODES.get(controller, "controller")
    sig_topic = "/" + T.signals_topic(node)
    signal_names = list(result.signals)
    sig_labels = [f"{s}.{j}" for s in signal_names for j in names] + ["compute_time_us"]
    ct = np.zeros(len(result.t)) if compute_time_us is None else np.asarray(compute_time_us, dtype=float)
    period_ns = int(round(float(params.get("control_period", np.median(np.diff(result.t)))) * 1e9))

    def top(rel):
        return rel if rel.startswith("/") else "/" + rel

    w = BagWriter(bag_dir, **writer_options)
    w.add_topic(top(T.RUN_INFO), "std_msgs/msg/String", qos={"durability": "transient_local", "depth": 1})
    for rel, typ in ((T.JOINT_STATES, "sensor_msgs/msg/JointState"),
                     (T.REFERENCE, "trajectory_msgs/msg/JointTrajectory"),
                     (T.EFFORT_COMMAND, "sensor_msgs/msg/JointState"),
                     (T.EFFORT_COMMANDS_ROS2_CONTROL, "std_msgs/msg/Float64MultiArray"),
                     (T.APPLIED_EFFORT, "sensor_msgs/msg/JointState")):
        w.add_topic(top(rel), typ)
    w.add_topic(sig_topic, "sensor_msgs/msg/JointState")
    if diagnostics:
        w.add_topic(T.DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray")

    info = String(data=json.dumps({k: _jsonable(v) for k, v in params.items()}))
    w.write(top(T.RUN_INFO), serialize_message(info), 0)
    commanded = getattr(result, "commanded_effort", result.effort)
    for k in range(N):
        ns = k * period_ns
        st = _stamp(ns)
        js = JointState(name=names, position=result.q[k].tolist(), velocity=result.q_dot[k].tolist(),
                        effort=(result.effort[k - 1].tolist() if k else zeros))
        js.header.stamp = st
        ref = JointTrajectory(joint_names=names, points=[JointTrajectoryPoint(
            positions=result.q_ref[k].tolist(), velocities=result.q_ref_dot[k].tolist(),
            accelerations=zeros, effort=zeros)])
        ref.header.stamp = st
        cmd = JointState(name=names, position=zeros, velocity=zeros, effort=commanded[k].tolist())
        cmd.header.stamp = st
        applied = JointState(name=names, position=zeros, velocity=zeros, effort=result.effort[k].tolist())
        applied.header.stamp = st
        values = [float(result.signals[s][k, j]) for s in signal_names for j in range(n)] + [float(ct[k])]
        sig = JointState(name=sig_labels, position=values, velocity=[0.0] * len(values),
                         effort=[0.0] * len(values))
        sig.header.stamp = st
        w.write(top(T.REFERENCE), serialize_message(ref), ns)
        w.write(top(T.JOINT_STATES), serialize_message(js), ns)
        w.write(sig_topic, serialize_message(sig), ns)
        w.write(top(T.EFFORT_COMMAND), serialize_message(cmd), ns)
        w.write(top(T.EFFORT_COMMANDS_ROS2_CONTROL),
                serialize_message(Float64MultiArray(data=commanded[k].tolist())), ns)
        w.write(top(T.APPLIED_EFFORT), serialize_message(applied), ns)
        if diagnostics and ((k + 1) % max(1, int(round(1e9 / period_ns))) == 0 or k == N - 1):
            window = ct[max(0, k - 999):k + 1]  # 1 Hz, and once at the end
            status = DiagnosticStatus(level=b"\x00", name=f"{node}: control loop", message="ok",
                                      hardware_id="sim", values=[
                                          KeyValue(key="compute_time_median_us", value=f"{np.median(window):.3f}"),
                                          KeyValue(key="compute_time_max_us", value=f"{window.max():.3f}"),
                                          KeyValue(key="samples", value=str(k + 1)),
                                          KeyValue(key="compute_time", value=json.dumps(
                                              summary(window, (), mean=True, suffix="_us")))])
            arr = DiagnosticArray(status=[status])
            arr.header.stamp = st
            w.write(T.DIAGNOSTICS, serialize_message(arr), ns)
    if close:
        w.close()
    return w
