"""How ``plant_sim`` starts a run: it waits for the graph, and in realtime it announces t_0 until every
controller holds the reference from it. Off the per-period path: :class:`PlantStart` runs before the loop's
first tick (and names the missing node when a command never comes).

Every controller of ours says what it holds on a latched ``~/ready`` (the time origin of the reference chunks
it took in); a controller without one (not one of ours) is not waited for.
"""
from __future__ import annotations

import time

import rclpy
from std_msgs.msg import String

from vsc_ros.ros import interface as topics

#: s: the least lead of a re-announced t_0 (twice the last lead, at least this)
RETRY_LEAD_S = 0.1


def ros_minus_monotonic_ns(node) -> tuple[int, int]:
    """(the node's ROS clock minus the monotonic clock, ns; how long the read took, ns). The ROS clock read is
    bracketed by two monotonic reads and set against their midpoint: rclpy's ``now()`` builds a Time object,
    tens of microseconds on a loaded machine, which a read on one side would count as an offset."""
    before = time.monotonic_ns()
    ros_ns = node.get_clock().now().nanoseconds
    after = time.monotonic_ns()
    return ros_ns - (before + after) // 2, after - before


class PlantStart:
    """The start of ``plant``'s run (a :class:`vsc_ros.ros.nodes.plant_sim.PlantSim`), on its loop executor."""

    def __init__(self, plant):
        self.plant = plant
        self.controller_origin: dict[str, int | None] = {}   # a controller's ~/ready topic -> the t_0 it holds
        self.recorder_ready = True
        self.t0_offset_us: float | None = None   # realtime: measured at the first tick (announce_t0)
        self.t0_offset_bound_us: float | None = None
        self.offset_read_ns = 0

    def listen(self, wait_for_recorder: bool) -> None:
        """With ``wait_for_recorder``, the run starts only once the recorder says it is ready (latched)."""
        self.recorder_ready = not wait_for_recorder
        if wait_for_recorder:
            self.plant.create_subscription(String, f"{topics.RECORDER_NODE}/ready", self._on_recorder_ready,
                                           topics.latched_qos())

    def _on_recorder_ready(self, msg: String) -> None:
        self.recorder_ready = True

    def controllers_without_reference(self) -> list[str]:
        """The command publishers that announce what they hold (``~/ready``, latched: the time origin of their
        reference chunks) and do not yet hold this run's t_0 (``start_ns``). A controller without ``~/ready``
        (not one of ours) is not waited for."""
        plant = self.plant
        waiting = []
        for info in plant.get_publishers_info_by_topic(plant.resolve_topic_name(plant.command_topic)):
            topic = f"{info.node_namespace.rstrip('/')}/{info.node_name}/ready"
            if topic not in self.controller_origin:
                if plant.count_publishers(topic) == 0:
                    continue
                self.controller_origin[topic] = None
                plant.create_subscription(String, topic, lambda msg, t=topic: self._on_controller_ready(t, msg),
                                          topics.latched_qos())
            if self.controller_origin[topic] != plant.start_ns:
                waiting.append(info.node_name)
        return waiting

    def _on_controller_ready(self, topic: str, msg: String) -> None:
        try:
            self.controller_origin[topic] = int(msg.data)
        except ValueError:
            self.plant.loop_log.error(f"{topic}: {msg.data[:80]!r} is no time origin (ns); ignored")

    def missing_node_hint(self) -> str:
        """Which node the plant waits for, in words (the start timeout's and the command timeout's error)."""
        plant = self.plant

        def publishers(topic):
            return sorted({i.node_name for i in plant.get_publishers_info_by_topic(plant.resolve_topic_name(topic))})

        command, reference = publishers(topics.EFFORT_COMMAND), publishers(topics.REFERENCE)
        if not command:
            return "no controller node publishes effort_command (is the controller running?)"
        if not reference:
            return (f"no trajectory_publisher publishes reference; the controller ({', '.join(command)}) "
                    "waits for it")
        waiting = self.controllers_without_reference() if plant.start_ns is not None else []
        if waiting:
            return (f"the controller ({', '.join(waiting)}) received no reference chunk from "
                    f"{', '.join(reference)}")
        return f"the controller ({', '.join(command)}) did not answer"

    def wait_for_graph(self) -> None:
        """Start: wait until a controller listens to the state and publishes commands, the trajectory node
        publishes and the recorder is ready; in lockstep also until every controller that announces what it
        holds (``~/ready``) holds the reference from t_0 = 0. Without that last wait, the first state's
        ``command_timeout`` (2 s) also had to cover the trajectory node's discovery of ``run_info`` and the
        controller's of ``reference``, which trailed by more than that once in CI."""
        plant = self.plant
        deadline = time.monotonic() + plant.get_parameter("start_timeout").value
        while rclpy.ok():
            ready = (plant.state_publisher.get_subscription_count() >= 1
                     and plant.count_publishers(plant.command_topic) >= 1 + int(plant.standby)
                     and plant.count_publishers(topics.REFERENCE) >= 1 and self.recorder_ready
                     and not (plant.mode == "lockstep" and self.controllers_without_reference()))
            if ready:
                # the subscribers' side of discovery can trail ours by a little
                settle = time.monotonic() + 0.3
                while rclpy.ok() and time.monotonic() < settle:
                    plant.loop_executor.spin_once(timeout_sec=0.05)
                plant.exclusive.check(force=True)
                return
            if time.monotonic() > deadline:
                hint = self.missing_node_hint() if self.recorder_ready else "mcap_recorder is not ready"
                raise SystemExit(f"{plant.get_name()}: graph not connected after start_timeout: {hint}")
            plant.loop_executor.spin_once(timeout_sec=0.05)

    def announce_t0(self) -> float | None:
        """Realtime: announce t_0 a moment ahead (``start_lead``), so the reference around it is at the controller
        before state 0, and wait until every controller that says what it holds (its ``~/ready``) holds it; if one
        does not by t_0, announce a later t_0 (twice the lead each time, at least ``RETRY_LEAD_S``) rather than start
        with states it has no reference for. Returns the first tick (monotonic s) once its time has come; None on
        shutdown."""
        plant = self.plant
        lead = plant.start_lead
        deadline = time.monotonic() + plant.get_parameter("start_timeout").value
        while True:
            # t_0 is the first tick's wall time: the first tick on the monotonic clock, mapped by the ROS clock's
            # offset read just now (publishing run_info between the two reads had put every stamp 0.3-0.5 ms
            # before its tick)
            first_tick = time.monotonic() + lead
            offset_ns, self.offset_read_ns = ros_minus_monotonic_ns(plant)
            plant.start_ns = round(first_tick * 1e9) + offset_ns
            plant.arbiter.start_ns = plant.start_ns
            plant.publish_run_info()
            waiting = self.controllers_without_reference()
            while waiting and rclpy.ok() and time.monotonic() < first_tick:
                plant.loop_executor.spin_once(timeout_sec=max(0.0, min(0.01, first_tick - time.monotonic())))
                waiting = self.controllers_without_reference()
            if not rclpy.ok():
                return None
            if not waiting:
                break
            if time.monotonic() > deadline:
                raise SystemExit(f"{plant.get_name()}: graph not connected after start_timeout: "
                                 f"{self.missing_node_hint()}")
            plant.get_logger().warning(f"{', '.join(waiting)}: no reference from t_0 = {plant.start_ns / 1e9:.3f} s "
                                       f"after {lead:g} s; announcing a later t_0")
            lead = max(2 * lead, RETRY_LEAD_S)   # doubling a start_lead of 0 would retry at once forever
        while rclpy.ok() and time.monotonic() < first_tick:   # the rest of the lead: t_0 is the announced one
            plant.loop_executor.spin_once(timeout_sec=max(0.0, first_tick - time.monotonic()))
        # how far the stamps' clock is from the ticks' at the first tick (us; the plant report's t0_offset_us,
        # within t0_offset_bound_us: half of each read's duration): 0 when t_0 is the first tick's wall time
        offset_ns, read_ns = ros_minus_monotonic_ns(plant)
        self.t0_offset_us = (offset_ns - (plant.start_ns - round(first_tick * 1e9))) / 1e3
        self.t0_offset_bound_us = (self.offset_read_ns + read_ns) / 2e3
        return first_tick
