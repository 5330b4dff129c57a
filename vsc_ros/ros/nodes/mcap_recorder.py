"""``mcap_recorder``: records the graph's topics to a rosbag2-compatible MCAP bag.

Raw (serialized) subscriptions: the CDR bytes go to :class:`vsc_ros.bag.writer.BagWriter` untouched,
nothing is deserialized on the hot path, and through a :class:`~vsc_ros.bag.writer.BackgroundWriter`, so a
callback never waits for a chunk to be compressed and written. Log time = receive time (wall clock); publish time = the
send time as rosbag2 writes it (the middleware's source timestamp of a batched take; with ``take_interval`` 0,
whose callbacks get no message info, the receive time). ``~/received`` (JSON, topic -> messages received) goes
out every 20 ms while it changes (vsc_manager's lockstep paces itself by it). When every subscription it needs
sees a publisher it publishes ``~/ready`` (latched), which ``plant_sim`` can wait for so the first sample is recorded
too: with ``topics`` given (``vsc-ros run`` gives the exact list of the run) every one of them but ``/diagnostics``
(so the latched ``robot_description`` is there before the first state); without, the
loop's own (``joint_states``, ``reference``, ``run_info`` and one effort command form). ``max_bag_size``
(bytes) and ``max_bag_duration`` (s) split the bag into several files as rosbag2's recorder does.

``take_interval`` (s, default 0.01): the subscriptions belong to a hidden node (``_mcap_recorder_inbox``) that no
executor spins, so no message wakes the recorder; a timer takes everything received since the last take from
each subscription's queue (depth ``SAMPLE_DEPTH``, 1 s at 1 kHz) and writes it in receive order, log time = the
middleware's reception timestamp, publish time its source timestamp. On 2 cores a recorder woken by every state
competes with the controller for the CPU at the moment the answer is due (issue 16); 0 gives rosbag2's callback per
message.

With ``robot_description`` and ``joint_states`` recorded, ``/tf`` is written too (:mod:`vsc_ros.ros.robot_description`:
no tf2_msgs type support here, so the bag gets the link frames robot_state_publisher would have sent).
"""
from __future__ import annotations

import json
import time
from operator import itemgetter

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import ParameterEvent
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import qos_profile_parameter_events
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from vsc_ros.bag.writer import BackgroundWriter, BagWriter
from vsc_ros.ros import interface as topics
from vsc_ros.ros.diagnostics import LOG_THROTTLE_S, DiagnosticsPublisher, report_counts
from vsc_ros.ros.params import declare_own_parameters, watch_changes
from vsc_ros.ros.run_end import PlantEndWatch
from vsc_ros.ros.rclpy_compat import LoopLogger
from vsc_ros.ros.robot_description import ARM_MARKERS, BagTfWriter
from vsc_ros.ros.runtime import create_timer, run_node, schedule_late_delivery_threads, taker_scheduling

_TYPES = {JointState: "sensor_msgs/msg/JointState", JointTrajectory: "trajectory_msgs/msg/JointTrajectory",
          Float64MultiArray: "std_msgs/msg/Float64MultiArray", String: "std_msgs/msg/String",
          Clock: "rosgraph_msgs/msg/Clock", DiagnosticArray: "diagnostic_msgs/msg/DiagnosticArray",
          ParameterEvent: "rcl_interfaces/msg/ParameterEvent"}


def graph_topics(controller_node: str) -> list[tuple[str, type]]:
    """Every topic the scenario graph publishes, with its message class."""
    return [(topics.JOINT_STATES, JointState), (topics.REFERENCE, JointTrajectory),
            (topics.EFFORT_COMMAND, JointState), (topics.EFFORT_COMMANDS_ROS2_CONTROL, Float64MultiArray),
            (topics.APPLIED_EFFORT, JointState), (topics.signals_topic(controller_node), JointState),
            (topics.RUN_INFO, String), (topics.CLOCK, Clock), (topics.DIAGNOSTICS, DiagnosticArray),
            (topics.ROBOT_DESCRIPTION, String),
            (topics.PARAMETER_EVENTS, ParameterEvent),   # every accepted parameter change, for vsc-ros analyze
            # the one-thread manager's own (vsc-ros run --manager)
            (topics.signals_topic(topics.MANAGER_NODE), JointState),
            (f"{topics.MANAGER_NODE}/switches", String)]


class McapRecorder(Node):
    records = True   # a composed process keeps it running until everything in flight is written
    def __init__(self):
        super().__init__(topics.RECORDER_NODE)
        self.loop_log = LoopLogger(self.get_logger())   # tens of us a line while the graph runs, not 1 ms
        declare_own_parameters(self, "recorder")
        watch_changes(self)
        bag_dir = self.get_parameter("bag_dir").value
        max_bag_size = self.get_parameter("max_bag_size").value
        max_bag_duration = self.get_parameter("max_bag_duration").value
        if not bag_dir:
            raise SystemExit(f"{self.get_name()}: parameter bag_dir is required")
        controller = self.get_parameter("controller").value
        wanted = [t for t in self.get_parameter("topics").value if t]
        available = graph_topics(topics.CONTROLLER_NODES[controller])
        if wanted:
            unknown = sorted(set(wanted) - {name for name, _ in available})
            if unknown:
                raise SystemExit(f"{self.get_name()}: cannot record unknown topics {unknown}")
            available = [(name, cls) for name, cls in available if name in wanted]
        self.explicit_topics = bool(wanted)
        try:
            # provisional metadata every 5 s, not at each chunk (0.5 s): `vsc-ros bag recover` rebuilds it anyway
            self.writer = BackgroundWriter(BagWriter(bag_dir, metadata_refresh_s=5.0, max_bag_size=max_bag_size,
                                                     max_bag_duration_ns=round(max_bag_duration * 1e9)))
        except (FileExistsError, OSError) as error:
            raise SystemExit(f"{self.get_name()}: cannot create bag {bag_dir}: {error}") from None
        try:
            self.received: dict[str, int] = {}
            self.lost: dict[str, int] = {}   # messages the middleware reports lost before they reached us
            self.subscriptions_by_topic = {}
            self.take_interval = self.get_parameter("take_interval").value
            self.inbox = None   # the hidden node of the batched takes (take_interval > 0)
            self._batched: list[tuple[str, object]] = []   # (topic, subscription)
            self._held: list[tuple[int, str, bytes, int]] = []     # taken, for the next take to write
            if self.take_interval > 0:
                # no node-specific remapping or namespace of ours may apply twice: it takes the resolved names
                self.inbox = Node(f"_{self.get_name()}_inbox", namespace=self.get_namespace(), context=self.context,
                                  use_global_arguments=False, enable_rosout=False, start_parameter_services=False)
            for name, cls in available:
                qos = {topics.RUN_INFO: topics.latched_qos(), topics.ROBOT_DESCRIPTION: topics.latched_qos(),
                       topics.DIAGNOSTICS: 10, topics.PARAMETER_EVENTS: qos_profile_parameter_events,
                       topics.REFERENCE: topics.reference_qos(topics.SAMPLE_DEPTH)}.get(name, topics.sample_qos())
                resolved = self.resolve_topic_name(name)
                self.writer.add_topic(resolved, _TYPES[cls], qos if not isinstance(qos, int) else None)
                self.received[resolved] = 0
                self.lost[resolved] = 0
                events = SubscriptionEventCallbacks(message_lost=self._lost_callback(resolved))
                if self.inbox is None:
                    subscription = self.create_subscription(cls, name, self._callback(resolved),
                                                            qos, raw=True, event_callbacks=events)
                else:
                    subscription = self.inbox.create_subscription(cls, resolved, _never_called, qos, raw=True,
                                                                  event_callbacks=events)
                    for handler in subscription.event_handlers:   # lost-message reports still reach us
                        self.inbox.remove_waitable(handler)
                        self.add_waitable(handler)
                    self._batched.append((resolved, subscription))
                self.subscriptions_by_topic[resolved] = subscription
            self.frames_from = {self.resolve_topic_name(name): name for name in
                                (topics.ROBOT_DESCRIPTION, topics.JOINT_STATES)}
            self.tf = (BagTfWriter(self.writer, self.resolve_topic_name(topics.TF),
                                   live=self.create_publisher(MarkerArray, ARM_MARKERS, 1))
                       if set(self.frames_from) <= set(self.received) else None)
            if self.inbox is not None:
                self._empty_takes = 0
                self.take_timer = create_timer(self, self.take_interval, self._on_take_timer)
            self.ready_publisher = self.create_publisher(String, "~/ready", topics.latched_qos())
            # what has arrived so far, per topic (JSON), every 20 ms (batched: after each take) while it changes: a
            # lockstep publisher that outruns us would lose samples beyond the topics' depth, so vsc_manager paces
            # itself by this
            self.received_publisher = self.create_publisher(String, "~/received", 10)
            self._received_sent = None
            if self.inbox is None:
                self.received_timer = create_timer(self, 0.02, self.publish_received)
            self.ready = False
            self.ready_timer = create_timer(self, 0.05, self.check_ready)
            # its hardware is the bag it writes (it serves no arm of its own)
            self.diagnostics = DiagnosticsPublisher(self, self.collect_diagnostics,
                                                    hardware_id=str(self.writer.bag_dir))
            self.run_end = PlantEndWatch(self, "recorder")   # started by hand: the bag closes after the run
            self.exit_code = 0
            self.scheduling = taker_scheduling(self, self.get_parameter("thread_priority").value)
        except BaseException:
            # a Ctrl-C during start-up (rclpy's handler invalidates the context: the next create_* raises) or any
            # other failure here: the bag is already on disk, so close it rather than leave it open and empty
            self.writer.close()
            self._destroy_inbox()
            raise
        self.get_logger().info(f"recording {len(self.received)} topics to {bag_dir}")

    def _record(self, topic: str, data: bytes, log_time: int, publish_time: int) -> None:
        self.writer.write(topic, data, log_time, publish_time)
        self.received[topic] += 1
        if self.tf is not None and topic in self.frames_from:
            if self.frames_from[topic] == topics.JOINT_STATES:
                self.tf.on_joint_state(data, log_time, publish_time)
            else:
                self.tf.on_description(data)
                if self.tf.error:
                    self.loop_log.error(f"no /tf in the bag: {self.tf.error}")

    def _callback(self, topic: str):
        record = self._record

        def on_message(data: bytes) -> None:
            now = time.time_ns()
            record(topic, data, now, now)
        return on_message

    def _on_take_timer(self) -> None:
        """A take every ``take_interval`` while messages come; idle (``IDLE_AFTER_EMPTY`` empty takes in a row),
        one every ``IDLE_TAKE_EVERY`` intervals, until a take finds messages again: the timer's own wake-up and a
        take that asks every subscription cost about 0.03 core at 100 Hz here (an idle recorder 0.06-0.07 core
        against 0.04 with callbacks). The queues hold 1 s at 1 kHz and log times are the middleware's reception
        times, so the slower takes lose nothing."""
        if self.take_batch():
            self.publish_received()
            if self._empty_takes >= IDLE_AFTER_EMPTY:
                self.take_timer.timer_period_ns = round(self.take_interval * 1e9)
            self._empty_takes = 0
            return
        self._empty_takes += 1
        if self._empty_takes == IDLE_AFTER_EMPTY:
            self.take_timer.timer_period_ns = round(self.take_interval * IDLE_TAKE_EVERY * 1e9)

    def take_batch(self, final: bool = False) -> int:
        """Take every message queued on the inbox's subscriptions and write them in the order they came.

        The bag's log times stay in order across takes: a message received while this take runs (after its
        topic's queue was emptied, maybe before the last message taken from another topic) waits for the next
        take, so each take writes only what was received before it started (``final``: everything)."""
        cutoff = time.time_ns()
        batch, self._held = self._held, []
        for topic, subscription in self._batched:
            handle, msg_type = subscription.handle, subscription.msg_type
            with handle:
                while True:
                    taken = handle.take_message(msg_type, True)
                    if taken is None:
                        break
                    data, info = taken
                    # the middleware's reception time (the take itself is up to take_interval later) and send time
                    received = info.get("received_timestamp") or time.time_ns()
                    batch.append((received, topic, data, info.get("source_timestamp") or received))
        batch.sort(key=itemgetter(0))
        for item in batch:
            if item[0] >= cutoff and not final:
                self._held.append(item)
                continue
            self._record(item[1], item[2], item[0], item[3])
        return len(batch)

    def _lost_callback(self, topic: str):
        def on_lost(status) -> None:
            self.lost[topic] += status.total_count_change
            self.loop_log.error(f"{status.total_count_change} messages on {topic} lost before recording "
                                f"({self.lost[topic]} so far)", throttle_s=LOG_THROTTLE_S)
        return on_lost

    def check_ready(self) -> None:
        # a hot-standby pair's both controllers (command_publishers 2) on the command topics: the plant starts once
        # it sees both, and a bag that had matched only one would miss the other's first term
        # (docs/measurements/README.md, "Incidents behind the code")
        by_relative = {name: self.resolve_topic_name(name) for name, _ in
                       graph_topics(topics.CONTROLLER_NODES[self.get_parameter("controller").value])}
        commands = [by_relative[name] for name in (topics.EFFORT_COMMAND, topics.EFFORT_COMMANDS_ROS2_CONTROL)]
        wanted = self.get_parameter("command_publishers").value

        def matched(topic: str) -> bool:
            return self.subscriptions_by_topic[topic].get_publisher_count() >= (wanted if topic in commands else 1)

        if self.explicit_topics:
            ready = all(matched(t) for t in self.subscriptions_by_topic if not t.endswith(topics.DIAGNOSTICS))
        else:
            loop = [by_relative[name] for name in (topics.JOINT_STATES, topics.REFERENCE, topics.RUN_INFO)]
            ready = all(matched(t) for t in loop) and any(matched(t) for t in commands)
        if ready:
            self.ready = True
            schedule_late_delivery_threads(self, self.scheduling)   # the graph is up
            self.ready_publisher.publish(String(data="ready"))
            self.ready_timer.cancel()

    def publish_received(self) -> None:
        if self.received != self._received_sent:
            self._received_sent = dict(self.received)
            self.received_publisher.publish(String(data=json.dumps(self._received_sent)))

    def collect_diagnostics(self):
        lost = {t: n for t, n in self.lost.items() if n}
        newly_lost = self.diagnostics.new_since_last("lost", sum(lost.values()))
        # WARN while the middleware reports lost messages (the bag misses them); the total stays in the values
        level = DiagnosticStatus.WARN if newly_lost else DiagnosticStatus.OK
        return level, (f"lost {newly_lost} messages in the last second: {lost}" if newly_lost else "recording"), {
            "messages": self.writer.message_count, "ready": self.ready, "lost_total": sum(lost.values()),
            "lost": lost, "bag": str(self.writer.bag_dir)}

    def on_shutdown(self) -> None:
        if self.inbox is not None:
            try:
                self.take_batch(final=True)   # what arrived since the last take
            except Exception as error:  # noqa: BLE001 - the bag is closed in any case
                self.loop_log.error(f"last take before closing the bag failed: {error}")
        self.writer.close()
        report_counts(self.get_name(), {}, dict(self.received),
                      {"bag": str(self.writer.bag_dir), "lost": {t: n for t, n in self.lost.items() if n}})

    def destroy_node(self) -> None:
        self._destroy_inbox()
        super().destroy_node()

    def _destroy_inbox(self) -> None:
        """The inbox's subscriptions take their event handlers with them (rclpy removes them from the node
        that created them): give the handlers back first."""
        if getattr(self, "inbox", None) is None:
            return
        for _, subscription in self._batched:
            for handler in subscription.event_handlers:
                if handler in self.waitables:
                    self.remove_waitable(handler)
                    self.inbox.add_waitable(handler)
        self.inbox.destroy_node()
        self.inbox = None


#: batched takes: after this many empty takes in a row the recorder counts as idle ...
IDLE_AFTER_EMPTY = 10
#: ... and takes at this many times the interval until a take finds messages again
IDLE_TAKE_EVERY = 10


def _never_called(_data: bytes) -> None:
    """The inbox's subscriptions' callback: no executor spins the inbox (``take_batch`` takes its messages)."""


def main(args=None) -> int:
    return run_node(McapRecorder, args)


if __name__ == "__main__":
    raise SystemExit(main())
