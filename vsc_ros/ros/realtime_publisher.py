"""The manager's publisher thread: what the loop thread hands over goes out on the graph's topics.

As realtime_tools' RealtimePublisher: the loop never waits on it. :meth:`ManagerPublisher.hand_over` is a
``put_nowait`` into a bounded queue (``queue_depth`` periods); a full queue drops that period's messages
and the caller counts it. Lockstep hands over with ``wait=True`` (nothing is lost; the loop then runs at
the pace of the publisher). Every message is built and published in this thread, refilled rather than
rebuilt (a rosidl constructor checks every field); messages of one period share its stamp
t_0 + k Ts. Lockstep with a recorder (``wait_for_recorder``) is flow-controlled: period k goes out only once
the recorder reported (``mcap_recorder/received``) joint_states up to k - ``RECORDER_WINDOW``, so it never
falls more than the topics' depth (``SAMPLE_DEPTH``) behind and loses nothing, composed in this process or
not; without a recorder lockstep publishes at most ``lockstep_rate`` periods per wall second.
``wait_for_all_acked`` is no pacing: with Fast DDS it returns with the next heartbeat, seconds later
(measured: 3,000 periods in 88 s).
"""
from __future__ import annotations

import json
import math
import queue
import threading
import time

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from vsc_ros.ros import interface as topics
from vsc_ros.ros.messages import EffortArrayCodec, ns_to_stamp, reference_chunk_bytes
from vsc_ros.ros.rclpy_compat import LoopLogger
from vsc_ros.ros.robot_description import publish_robot_description
from vsc_ros.ros.runtime import shutting_down

#: lockstep: periods the publisher may run ahead of what the recorder has received (half the topics' depth)
RECORDER_WINDOW = topics.SAMPLE_DEPTH // 2
#: s without the recorder's count moving before lockstep stops waiting for it (and says so)
RECORDER_STALL_S = 10.0

#: s a stopped publisher (the run interrupted) goes on publishing what the loop handed over before it
#: discards the rest (counted): a lockstep ring holds up to ``queue_depth`` periods, seconds of publishing
STOP_DRAIN_S = 0.1

#: reference chunk size and how far ahead of the loop the chunks go (as trajectory_publisher's defaults)
CHUNK_POINTS = 20
HORIZON_S = 0.5


class ManagerPublisher:
    """Publishers of the manager's topics and the thread that feeds them from the loop's queue."""

    def __init__(self, node, loop, own: dict, steps: int):
        self.node, self.loop, self.steps = node, loop, steps
        self.log = LoopLogger(node.get_logger())
        self.joint_names = list(loop.joint_names)
        self.n = len(self.joint_names)
        self.period = float(node.period)
        self.period_ns = int(round(self.period * 1e9))
        self.signals_every = own["signals_every"]
        self.lockstep = own["mode"] == "lockstep"
        self.lockstep_rate = own["lockstep_rate"]
        qos = topics.sample_qos()
        interface = own["command_interface"]
        self.state_pub = node.create_publisher(JointState, topics.JOINT_STATES, qos)
        self.command_pub = (node.create_publisher(JointState, topics.EFFORT_COMMAND, qos)
                            if interface in ("stamped", "both") else None)
        self.array_pub = (node.create_publisher(Float64MultiArray, topics.EFFORT_COMMANDS_ROS2_CONTROL, qos)
                          if interface in ("array", "both") else None)
        self.signals_pub = node.create_publisher(JointState, topics.SIGNALS, qos) if self.signals_every else None
        self.reference_pub = node.create_publisher(JointTrajectory, topics.REFERENCE, topics.reference_qos())
        self.info_pub = node.create_publisher(String, topics.RUN_INFO, topics.latched_qos())
        self.description_pub = publish_robot_description(node, node.params)   # the arm for RViz / Foxglove
        self.applied_pub = node.create_publisher(JointState, topics.APPLIED_EFFORT, qos)
        self.switch_pub = node.create_publisher(String, topics.SWITCHES, qos)
        self.recorder_received = None   # joint_states the recorder reported received (lockstep flow control)
        if self.lockstep and own["wait_for_recorder"]:
            self.recorder_received = 0
            node.create_subscription(String, f"{topics.RECORDER_NODE}/received", self._on_recorder_received, 10)
        self.recorder_waits = 0
        self.final_recorder_wait_s = 0.0   # after the last period, for the recorder to have every state (lockstep)
        self.queue: queue.Queue = queue.Queue(maxsize=own["queue_depth"])
        self.published = {"joint_states": 0, "effort_command": 0, "effort_controller/commands": 0, "signals": 0,
                          "reference": 0, "applied_effort": 0, "switches": 0}
        self.high_water = 0
        # the longest one period's publishing took, and when it began (monotonic s): rclpy's publish holds the
        # GIL while rcl_publish runs (it does not release it), so a publish blocked inside DDS stalls every
        # other Python thread of the process, the loop thread too
        self.publish_max_s, self.publish_max_at = 0.0, None
        self._stopping = threading.Event()
        self._discard_after = None   # monotonic s after which a stopped publisher discards what is left
        self.discarded = 0           # periods handed over but not published (the run was interrupted)
        self._thread = None
        self._next_reference = 0
        self._switches_sent = 0
        self._previous_applied = np.zeros(self.n)
        self._state = JointState(name=self.joint_names)
        self._command = JointState(name=self.joint_names)
        self._array_codec = EffortArrayCodec(self.n)
        self._signals: dict[tuple, JointState] = {}

    def _on_recorder_received(self, message: String) -> None:
        try:
            counts = json.loads(message.data)
        except ValueError:
            return
        key = next((topic for topic in counts if topic.rsplit("/", 1)[-1] == topics.JOINT_STATES), None)
        received = self.recorder_received
        # None: no recorder to wait for, or lockstep gave up on it after RECORDER_STALL_S; late counts change nothing
        if key is not None and received is not None:
            self.recorder_received = max(received, int(counts[key]))

    def _wait_for_recorder(self, k: int) -> None:
        """Lockstep flow control: hold period k back until the recorder is within ``RECORDER_WINDOW``."""
        if self.recorder_received is None or self.recorder_received >= k - RECORDER_WINDOW:
            return
        self.recorder_waits += 1
        last, since = self.recorder_received, time.monotonic()
        while self.recorder_received < k - RECORDER_WINDOW and not self._abandoned():
            time.sleep(5e-4)
            if self.recorder_received != last:
                last, since = self.recorder_received, time.monotonic()
            elif time.monotonic() - since > RECORDER_STALL_S:
                self.log.error(f"the recorder reported nothing new for {RECORDER_STALL_S:g} s "
                               f"(at {last} joint_states): lockstep no longer waits for it")
                self.recorder_received = None
                return

    def _abandoned(self) -> bool:
        return shutting_down(self.node)

    # --- the loop's side -------------------------------------------------------------------------
    def hand_over(self, period, wait: bool = False) -> bool:
        """Queue one period for publishing; False when the queue is full (the period is dropped)."""
        try:
            if wait:
                self.queue.put(period)
            else:
                self.queue.put_nowait(period)
        except queue.Full:
            return False
        return True

    # --- the thread ------------------------------------------------------------------------------
    def start(self, start_ns: int, params: dict) -> None:
        self.start_ns = start_ns
        self.info_pub.publish(String(data=json.dumps({**params, "start_time_ns": start_ns,
                                                      "mode": "lockstep" if self.lockstep else "realtime",
                                                      "run_by": topics.MANAGER_NODE})))
        self.publish_reference_to(0)
        self._thread = threading.Thread(target=self._run, name="vsc_manager publisher", daemon=True)
        self._thread.start()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def stop(self, spin=None, timeout: float = 30.0, drain_s: float | None = None) -> None:
        """Publish what is queued, then end the thread. ``spin()``: one turn of the process's executor, called
        while the thread finishes. Lockstep needs it: the thread may be waiting for the recorder's counts, which
        arrive (and, composed, are even produced) only while the executor spins; a bare join then waited for
        them until RECORDER_STALL_S gave up on the recorder, and a composed recorder lost the periods published
        after that (seen once the loop ran faster than its publishing: the loop ended first). ``drain_s``: an
        interrupted run publishes for that long at most, then discards what is left (``discarded``), so a stop
        does not wait seconds for a full lockstep ring to go out; None: everything is published."""
        if drain_s is not None and self._discard_after is None:
            self._discard_after = time.monotonic() + drain_s
        self._stopping.set()
        if self._thread is not None:
            end = time.monotonic() + timeout
            while spin is not None and self._thread.is_alive() and time.monotonic() < end:
                spin()
            self._thread.join(timeout=max(0.0, end - time.monotonic()))
            self._thread = None

    def _periods(self):
        """Periods as the loop hands them over, until stopped with nothing left: from the loop process's
        ring (``take``; its events read while waiting) or from the loop thread's queue."""
        take = getattr(self.loop, "take", None)
        while True:
            if take is not None:
                self.loop.poll(0.0)       # the child's events: switch records (sent before the next period), the end
                done = self.loop.done     # read before taking: what was written before the end is in the ring
                periods = take()
                if periods and self._discarding():
                    self.discarded += len(periods)
                    continue
                if not periods:
                    if self._stopping.is_set() and done:
                        if len(self.loop.switches) > self._switches_sent:
                            self.publish_switches()
                        return
                    self.loop.poll(0.001)   # the child's events (switch records, the end report), or a pause
                    continue
                self.high_water = max(self.high_water, len(periods))
                for index, period in enumerate(periods):
                    if self._discarding():   # stopped meanwhile: a batch can be a whole ring
                        self.discarded += len(periods) - index
                        break
                    yield period
            else:
                try:
                    period = self.queue.get(timeout=0.05)
                except queue.Empty:
                    if self._stopping.is_set():
                        return
                    continue
                self.high_water = max(self.high_water, self.queue.qsize() + 1)
                if self._discarding():
                    self.discarded += 1
                    continue
                yield period

    def _discarding(self) -> bool:
        return self._discard_after is not None and time.monotonic() > self._discard_after

    def _run(self) -> None:
        pace = time.monotonic()
        for period in self._periods():
            try:
                began = time.monotonic()
                self.publish_period(period)
                took = time.monotonic() - began
                if took > self.publish_max_s:
                    self.publish_max_s, self.publish_max_at = took, began
            except Exception:   # noqa: BLE001 - rclpy's RCLError / InvalidHandle once the process shuts down
                if not shutting_down(self.node):
                    raise
                return
            if self.lockstep and self.recorder_received is None:   # no recorder to pace us: at most lockstep_rate
                pace += 1.0 / self.lockstep_rate
                ahead = pace - time.monotonic()
                if ahead > 0:
                    time.sleep(ahead)
                else:
                    pace = time.monotonic()
        if self.lockstep and self._discard_after is None:   # the run's end, not an interrupted run's stop
            self._wait_for_recorder_to_have_everything()

    def _wait_for_recorder_to_have_everything(self) -> None:
        """Lockstep, after the last period: wait until the recorder has every state (``RECORDER_STALL_S`` at most,
        as :meth:`_wait_for_recorder`). Why: a reliable writer resends what a reader missed only after its next
        heartbeat (Fast DDS's default: every 3 s), so a manager that ends right after its last publish can lose a
        run's last states for good (docs/measurements/README.md, "Incidents behind the code")."""
        began = time.monotonic()
        self._wait_for_recorder(self.published["joint_states"] + RECORDER_WINDOW)
        self.final_recorder_wait_s = time.monotonic() - began

    def publish_period(self, period) -> None:
        if self.lockstep:
            self._wait_for_recorder(period.k)
        stamp = self.start_ns + period.k * self.period_ns
        self.publish_reference_to(period.k)
        state = self._state
        state.position, state.velocity = period.q.tolist(), period.q_dot.tolist()
        state.effort = self._previous_applied.tolist()   # applied over the period before (zero at k = 0)
        ns_to_stamp(stamp, state.header.stamp)
        self.state_pub.publish(state)
        self.published["joint_states"] += 1
        self._previous_applied = period.applied
        effort = period.command.tolist()
        if self.command_pub is not None:
            self._command.effort = effort
            ns_to_stamp(stamp, self._command.header.stamp)
            self.command_pub.publish(self._command)
            self.published["effort_command"] += 1
        if self.array_pub is not None:
            self.array_pub.publish(self._array_codec.encode(effort))
            self.published["effort_controller/commands"] += 1
        if self.signals_pub is not None and period.k % self.signals_every == 0:
            self.publish_signals(stamp, period.signals)
        if len(self.loop.switches) > self._switches_sent:
            self.publish_switches()
        if period.k == self.steps - 1:   # the last period's applied effort (no state follows it)
            msg = JointState(name=self.joint_names, position=period.q.tolist(), velocity=period.q_dot.tolist(),
                             effort=period.applied.tolist())
            ns_to_stamp(stamp, msg.header.stamp)
            self.applied_pub.publish(msg)
            self.published["applied_effort"] += 1

    def publish_signals(self, stamp: int, values: dict) -> None:
        layout = tuple(values)
        message = self._signals.get(layout)
        if message is None:
            names = [f"{name}.{joint}" for name in layout for joint in self.joint_names]
            message = JointState(name=names, velocity=[0.0] * len(names), effort=[0.0] * len(names))
            self._signals[layout] = message
        message.position = np.concatenate([np.ravel(v) for v in values.values()]).tolist() if values else []
        ns_to_stamp(stamp, message.header.stamp)
        self.signals_pub.publish(message)
        self.published["signals"] += 1

    def publish_switches(self) -> None:
        for record in self.loop.switches[self._switches_sent:]:
            text = json.dumps(record.to_dict())
            self.switch_pub.publish(String(data=text))
            self.published["switches"] += 1
            self.log.info(f"switch: {text}")
        self._switches_sent = len(self.loop.switches)

    def publish_reference_to(self, k: int) -> None:
        """Reference chunks until they reach ``HORIZON_S`` past period k (or the run's end)."""
        wanted = min(self.steps, k + int(math.ceil(HORIZON_S / self.period)) + 1)
        while self._next_reference < wanted:
            first = self._next_reference
            count = min(CHUNK_POINTS, self.steps - first)
            trajectory = reference_chunk_bytes(self.node.reference, self.joint_names, self.start_ns, first, count,
                                               self.period)
            self.reference_pub.publish(trajectory)
            self.published["reference"] += 1
            self._next_reference += count

    def queue_report(self) -> dict:
        ring = getattr(self.loop, "ring", None)
        return {"depth": ring.capacity if ring is not None else self.queue.maxsize,
                "recorder_waits": self.recorder_waits, "final_recorder_wait_s": round(self.final_recorder_wait_s, 3),
                "high_water": self.high_water,
                **({"discarded_at_stop": self.discarded} if self.discarded else {}),
                "longest_period_publish_ms": self.publish_max_s * 1e3, "longest_publish_at": self.publish_max_at}
