"""The node shell shared by ``tvsc_controller``, ``ivsc_controller`` and ``baseline_controller``.

It only translates: joint_states in, the core controller's ``update()``, effort out on ``effort_command``
(stamped) and/or ``effort_controller/commands`` (ros2_control), per ``command_interface``; internals on
``~/signals`` every ``signals_every``-th sample. The node is its set-up and the path state -> step -> publish.
The reference is not on the loop: its chunks are queued on arrival and taken in off the state-to-command path
(:class:`vsc_ros.ros.reference_buffer.ReferenceBuffer`), sampled at each state's stamp. A state the reference
does not cover waits for it (lockstep) or gets the stale policy (realtime: ``stale_action`` zero = zero effort, hold
= the
reference held at its nearest end), counted and reported in diagnostics; before any reference came (a
restarted controller) it is not answered at all, so the plant's command-timeout action (brake) holds the arm
rather than a zero effort releasing it. Inputs are checked at the
boundary (names, sizes, NaN/Inf, stamp order, point times); a bad message is rejected, counted, reported
and logged, and never reaches the control law.

Hot standby (``redundancy`` primary | standby, realtime only): the node runs the law on every state and
publishes only while its role is active (:class:`vsc_ros.ros.standby.StandbyRole`, the rules of
:mod:`vsc_ros.core.redundancy`).
"""
from __future__ import annotations

import json
import math
import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from vsc_ros import scenarios
from vsc_ros.core.control import registry
from vsc_ros.ros import interface as topics
from vsc_ros.ros import protocol
from vsc_ros.ros.controller_report import controller_diagnostics, controller_report
from vsc_ros.ros.diagnostics import LOG_THROTTLE_S, DiagnosticsPublisher, DurationStats, RejectCounter, report_counts
from vsc_ros.ros.messages import EffortArrayCodec, JointStateCodec, state_vectors
from vsc_ros.ros.params import ScenarioParameters, declare_own_parameters, own_change_error, require
from vsc_ros.ros.rclpy_compat import LoopLogger
from vsc_ros.ros.reference_buffer import ReferenceBuffer
from vsc_ros.ros.run_end import PlantEndWatch
from vsc_ros.ros.runtime import (create_timer, node_scheduling, schedule_late_delivery_threads, steady_clock,
                                 until_shutdown)
from vsc_ros.ros.standby import CATCH_UP_DEPTH, StandbyRole




class ControllerNode(Node):
    """A controller of ``kinds`` (scenario parameter ``controller``) around the scenario's nominal arm."""

    def __init__(self, node_name: str, kinds: tuple[str, ...] | None = None):
        """``kinds``: the registered laws this executable serves (``None``: any, the generic ``controller_node``);
        it declares the parameter groups of those laws."""
        super().__init__(node_name)
        self.loop_log = LoopLogger(self.get_logger())   # for what runs while the loop runs: tens of us a line, not 1 ms
        kinds = registry.names() if kinds is None else kinds
        self.scenario_parameters = ScenarioParameters(self, registry.groups(kinds))
        own = declare_own_parameters(self, "controller")
        self.scheduling = node_scheduling(self, own, "controller")
        self.mode, self.command_interface, self.signals_every = (
            own["mode"], own["command_interface"], own["signals_every"])
        params = self.scenario_parameters.values()
        require(params, ("arm", "controller", "control_period"), node_name)
        if params["controller"] not in kinds:
            raise SystemExit(f"{node_name}: controller {params['controller']!r} is not one of {list(kinds)}")
        try:
            self.model = scenarios.build_arm(params, nominal=True)
            self.controller = scenarios.build_controller(params, self.model)
        except scenarios.ScenarioError as error:
            raise SystemExit(f"{node_name}: {error}") from None
        self.params = params
        self.joint_names = list(self.model.joint_names)
        self.n = len(self.joint_names)
        self.period = params["control_period"]
        self.period_ns = round(self.period * 1e9)
        self.exit_code = 0
        # a hot-standby pair's controller: its role (the core's rules), its liveness lock, the commands it hears
        self.standby = None if own["redundancy"] == "none" else StandbyRole(self, own, self.period)
        self.role = None if self.standby is None else self.standby.role
        self.signals_topic = topics.SIGNALS if self.role is None else topics.signals_topic(node_name)

        self._create_interfaces()
        self._reset_counters()
        self.diagnostics = DiagnosticsPublisher(self, self.collect_diagnostics)
        self.watchdog = None
        self.start_watchdog(self.get_parameter("stale_periods").value)
        self.run_end = PlantEndWatch(self, "controller")

    def _create_interfaces(self) -> None:
        """Effort outputs per ``command_interface``, the inputs (state, reference chunks, run_info)."""
        qos = topics.sample_qos()
        self.command_publisher = self.array_publisher = self.signals_publisher = None
        if self.command_interface in ("stamped", "both"):
            self.command_publisher = self.create_publisher(JointState, topics.EFFORT_COMMAND, qos)
        if self.command_interface in ("array", "both"):
            self.array_publisher = self.create_publisher(Float64MultiArray, topics.EFFORT_COMMANDS_ROS2_CONTROL,
                                                         qos)
        if self.signals_every:   # a pair publishes on its primary's topic, whichever commands
            self.signals_publisher = self.create_publisher(JointState, self.signals_topic, qos)
        # realtime: the newest state wins (depth 1); a pair's controller keeps CATCH_UP_DEPTH and feeds the states
        # that queued up behind the newest to its law before answering that one (on_state_bytes)
        self.catch_up_depth = CATCH_UP_DEPTH if self.role is not None and self.mode == "realtime" else 0
        # realtime: best effort (a repair comes after its period), but in a pair (interface.realtime_input_qos)
        inputs = qos if self.mode == "lockstep" else topics.realtime_input_qos(max(1, self.catch_up_depth),
                                                                               reliable=self.catch_up_depth > 0)
        # raw: the state's CDR bytes read by the loop's codec (JointStateCodec), not built into an rclpy message
        # until_shutdown: a state answered while a Ctrl-C shuts the context down ends quietly (runtime.until_shutdown)
        self.state_subscription = self.create_subscription(JointState, topics.JOINT_STATES,
                                                           until_shutdown(self, self.on_state_bytes), inputs, raw=True)
        # raw: a chunk is only queued on arrival and taken in (deserialized, checked, spliced) right after the
        # next command went out, so its few hundred microseconds never sit between a state and its answer
        self.create_subscription(JointTrajectory, topics.REFERENCE, self.on_reference_bytes, topics.reference_qos(),
                                 raw=True)
        # latched: the time origin (ns, the chunks' header.stamp) of the reference chunks taken in, each time it
        # changes; plant_sim's realtime loop starts when every controller holds the reference from its t_0 (our
        # side of discovery with the trajectory node can trail the plant's by a second under load)
        self.ready_publisher = self.create_publisher(String, "~/ready", topics.latched_qos())
        # taking chunks in is a timer event of its own, a fifth of a period after an answer: in a composed
        # process the plant has taken the command by then, and the next state is most of a period away
        # (rclpy's EventsExecutor has no guard conditions)
        self._take_timer = create_timer(self, self.period / 5, self._take_reference_once, clock=steady_clock())
        self._take_timer.cancel()
        # ... and in any case within 20 periods of arrival (nothing to do if an answer took it in first)
        self._fallback_take_timer = create_timer(self, 20 * self.period, self._take_reference_once,
                                                      clock=steady_clock())
        self._fallback_take_timer.cancel()
        self.create_subscription(String, topics.RUN_INFO, self.on_run_info, topics.latched_qos())
        if self.standby is not None:   # the other controller's commands (and our own, heard back)
            self.standby.listen()
        self.add_on_set_parameters_callback(self.on_parameters)

    def _reset_counters(self) -> None:
        """The controller's run state and what it counts (the shutdown report and /diagnostics read them)."""
        self.answered = 0
        self.waiting_state = None          # lockstep: state waiting for its reference
        self.last_state_stamp = -1
        self.last_answer = None            # (stamp, effort): re-sent if the plant re-sends a state
        self.last_effort = np.zeros(self.n)
        self.last_state_wall = None
        self.stale = False
        self.stale_events = 0
        self.nonfinite_efforts = 0
        self.first_nonfinite_s = None   # state stamp (s) of the first one
        self.pending_controller = None
        self.compute = DurationStats()     # the control law alone (us)
        self.step_time = DurationStats()   # state callback entry to the last publish (us)
        self.rejects = RejectCounter(self)
        # each new time origin of the chunks taken in: latched on ~/ready (the plant waits for it)
        self.reference = ReferenceBuffer(self.joint_names, lambda why: self.rejects.reject(topics.REFERENCE, why),
                                         lambda origin: self.ready_publisher.publish(String(data=str(origin))))
        self.published = {"effort_command": 0, "effort_controller/commands": 0, "signals": 0}
        self.first_command_sent = False
        # both commands as CDR bytes: a rosidl message object is converted field by field at every publish
        self.codec = JointStateCodec(self.joint_names)   # joint_states in, effort_command out
        self.array_codec = EffortArrayCodec(self.n)   # effort_controller/commands out
        self._zeros = [0.0] * self.n
        self._signals: dict[tuple, tuple[JointStateCodec, list]] = {}   # per set of signal names: codec, zeros
        self.received = {"joint_states": 0, "reference": 0}
        self.started_wall = time.monotonic()
        self.arrived_ns: int | None = None   # when the states being handled arrived (on_state_bytes)

    # --- inputs ---------------------------------------------------------------------------------
    def on_run_info(self, msg: String) -> None:
        """The plant owns the period: a law discretised for another one would be silently wrong."""
        try:
            info = json.loads(msg.data)
            period = float(info["control_period"])
        except (ValueError, KeyError, TypeError):
            return
        if self.role is not None and isinstance(info.get("start_time_ns"), int):
            self.role.start_ns = info["start_time_ns"]
        schedule_late_delivery_threads(self, self.scheduling)   # the run starts: the graph is up
        if period != self.period:
            raise SystemExit(f"{self.get_name()}: {topics.PLANT_NODE} runs at control_period {period:g} s, this "
                             f"controller was built for {self.period:g} s: give both the same scenario file")

    def on_state_bytes(self, data: bytes) -> None:
        entered = time.perf_counter()
        if self.role is not None:
            # when these states arrived, on our own clock (rule 2 of a pair waits N periods on it too: a burst of
            # states missed while stopped is not N periods without a command)
            self.arrived_ns = time.monotonic_ns()
        if self.catch_up_depth:   # a pair's controller: the states queued behind this one first, unanswered
            backlog = self.standby.backlog(data, self.state_subscription, self.catch_up_depth)
            for older in backlog[:-1]:
                self._on_state_data(older, None, catch_up=True)
            data = backlog[-1]
        self._on_state_data(data, entered)

    def _on_state_data(self, data: bytes, entered: float | None, catch_up: bool = False) -> None:
        try:
            msg = self.codec.decode(data)
        except ValueError as error:
            self.received["joint_states"] += 1
            self.rejects.reject(topics.JOINT_STATES, str(error))
            return
        self.on_state(msg, entered, catch_up)

    def on_state(self, msg, entered: float | None = None, catch_up: bool = False) -> None:
        """A state: answered (per role and mode), or with ``catch_up`` only fed to the law's memory (an older
        state taken behind a newer one)."""
        entered = time.perf_counter() if entered is None else entered
        self.received["joint_states"] += 1
        header_stamp = msg.header.stamp   # the codec's view: ints already
        stamp = header_stamp.sec * 1_000_000_000 + header_stamp.nanosec
        try:
            q, q_dot = state_vectors(msg, self.model.joint_names)
            if stamp == self.last_state_stamp and self.last_answer is not None:
                if self.role is None or self.role.active:
                    self.publish_effort(*self.last_answer, signals=None)  # the plant re-sent this state
                return
            if stamp < self.last_state_stamp:
                raise ValueError(f"stamp {stamp} ns is older than the last state ({self.last_state_stamp} ns)")
        except ValueError as error:
            self.rejects.reject(topics.JOINT_STATES, str(error))
            return
        self.last_state_wall = time.monotonic()
        if catch_up:
            if self.role is not None:
                self.role.observe(stamp, self.arrived_ns)
            self.reference.take_for(stamp, self.last_state_stamp)
            reference = self.reference.sample(stamp)
            if reference is not None:   # else the newer state's elapsed time spans it
                self.step(stamp, q, q_dot, reference, publish=False, catch_up=True)
            return
        publish = True if self.standby is None else self.standby.on_state(stamp, self.arrived_ns)
        if self.stale:
            self.stale = False
            self.loop_log.info("state is fresh again; commanding", throttle_s=LOG_THROTTLE_S)
        if self.mode == "lockstep":
            self.waiting_state = (stamp, q, q_dot)
            self.try_lockstep(entered)
            if self.reference.pending:
                self._take_timer.reset()
            return
        reference = self.reference_for(stamp)
        if reference is None and self.reference.trajectory is None:
            # no reference yet (a restarted controller whose late-joiner chunks have not come: seconds, at worst;
            # docs/measurements/README.md): no command at all, so the plant keeps its command-timeout action (the
            # brakes of a --respawn run) instead of being released to a zero effort that drops the arm
            self.last_state_stamp = stamp   # counted in uncovered["none_yet"] (reference_for)
            return
        if reference is None:
            if self.get_parameter("stale_action").value == "hold":
                reference = self.reference.held_at_end(stamp)
            else:
                self.last_state_stamp = stamp
                if publish:
                    self.publish_effort(stamp, np.zeros(self.n), signals=None)
                return
        self.step(stamp, q, q_dot, reference, entered, publish)
        if self.reference.pending:
            self._take_timer.reset()   # after the answer: off the state-to-command path

    def on_reference_bytes(self, data: bytes) -> None:
        self.received["reference"] += 1
        self.reference.queue(data)
        if self.mode == "lockstep":
            self.try_lockstep(None)
        if self.last_state_wall is None or time.monotonic() - self.last_state_wall > 2 * self.period:
            self._take_timer.reset()   # no loop running: no answer will take it in soon
        else:
            self._fallback_take_timer.reset()   # the loop may stop before the next answer: take it anyway

    def _take_reference_once(self) -> None:
        self._take_timer.cancel()
        self._fallback_take_timer.cancel()
        self.reference.take(self.last_state_stamp)

    def reference_for(self, stamp: int):
        """The reference at ``stamp``, or ``None`` (counted by why, a warning) when the held trajectory misses it."""
        reference, why = self.reference.reference_for(stamp, self.last_state_stamp)
        if why is not None:
            action = ("waiting for it" if self.mode == "lockstep"
                      else f"stale_action {self.get_parameter('stale_action').value}")
            self.loop_log.warning(f"no reference for the state at {stamp / 1e9:.3f} s ({why}): {action} "
                                  f"({sum(self.reference.uncovered.values())} such states so far)", throttle_s=1.0)
        return reference

    def try_lockstep(self, entered) -> None:
        if self.waiting_state is None:
            return
        stamp, q, q_dot = self.waiting_state
        self.reference.take_for(stamp, self.last_state_stamp)
        reference = self.reference.sample(stamp)
        if reference is None:
            return
        self.waiting_state = None
        self.step(stamp, q, q_dot, reference, entered)

    # --- the control step -----------------------------------------------------------------------
    def step(self, stamp: int, q, q_dot, reference, entered=None, publish: bool = True,
             catch_up: bool = False) -> None:
        if self.pending_controller is not None:
            self.pending_controller.restore(self.controller.state())
            self.controller, self.pending_controller = self.pending_controller, None
        # a real-time loop may skip states: then the backward difference and the integral must span the
        # time actually elapsed, not one period (lockstep never skips: elapsed stays None)
        elapsed = None
        gap_ns = stamp - self.last_state_stamp
        if self.last_state_stamp >= 0 and 2 * gap_ns >= 3 * self.period_ns:   # round(gap / period) > 1
            elapsed = round(gap_ns / self.period_ns) * self.period
        start = time.perf_counter()
        try:
            result = self.controller.update(q, q_dot, *reference, elapsed=elapsed)
        except ValueError as error:  # e.g. velocity_source 'measured' without a velocity
            self.rejects.reject(topics.JOINT_STATES, str(error))
            return
        compute_us = (time.perf_counter() - start) * 1e6
        self.compute.add(compute_us)
        effort = result.effort
        if not all(map(math.isfinite, effort.tolist())):
            self.nonfinite_efforts += 1
            if self.first_nonfinite_s is None:
                self.first_nonfinite_s = stamp / 1e9
            self.loop_log.error(f"control law produced a non-finite effort {effort.tolist()} at "
                                f"t = {stamp / 1e9:.3f} s; sending zero effort "
                                f"({self.nonfinite_efforts} so far)", throttle_s=LOG_THROTTLE_S)
            effort = np.zeros(self.n)
        self.last_state_stamp = stamp
        if catch_up:   # memory only: neither an answer nor a state the law answered
            self.standby.caught_up_states += 1
            return
        self.last_answer = (stamp, effort)
        self.answered += 1
        if not publish:   # a passive controller of a pair: the law ran (its memory is current), nothing goes out
            self.standby.passive_states += 1
            return
        every = self.signals_every
        signals = (result.signals, compute_us) if every and (self.answered - 1) % every == 0 else None
        self.publish_effort(stamp, effort, signals=signals)
        if entered is not None:
            self.step_time.add((time.perf_counter() - entered) * 1e6)

    def publish_effort(self, stamp: int, effort, signals) -> None:
        if not self.first_command_sent:
            self.first_command_sent = True
            protocol.write_active()   # the bring-up times a restarted controller by it
        values = effort.tolist()
        # count each message right after its publish: a shutdown can interrupt between the two
        if self.command_publisher is not None:
            self.command_publisher.publish(self.codec.encode(stamp, self._zeros, self._zeros, values,
                                                             self.role.tag if self.role is not None else ""))
            self.published["effort_command"] += 1
        if self.array_publisher is not None:
            self.array_publisher.publish(self.array_codec.encode(values))
            self.published["effort_controller/commands"] += 1
        self.last_effort = effort
        if signals is None or self.signals_publisher is None:
            return
        values, compute_us = signals
        layout = tuple(values)
        encoding = self._signals.get(layout)
        if encoding is None:   # one codec per set of signal names: the names' CDR block built once
            names = [f"{name}.{joint}" for name in layout for joint in self.joint_names] + ["compute_time_us"]
            encoding = self._signals[layout] = (JointStateCodec(names), [0.0] * len(names))
        codec, zeros = encoding
        # the bytes rclpy would make of the message (a test holds them equal), without its conversion of a
        # message object every period (JointStateCodec: publishing bytes saves about a third of a publish's CPU)
        data = np.concatenate([*values.values(), [compute_us]]).tolist()
        self.signals_publisher.publish(codec.encode(stamp, data, zeros, zeros))
        self.published["signals"] += 1

    # --- stale state ----------------------------------------------------------------------------
    def start_watchdog(self, stale_periods: int) -> None:
        """Check for stale state four times per stale limit (a 1 kHz watchdog would cost as much CPU as
        the control loop itself); while stale, zero/hold efforts go out at that rate."""
        if self.watchdog is not None:
            self.destroy_timer(self.watchdog)
        period = max(self.period, stale_periods * self.period / 4)
        self.watchdog = create_timer(self, period, self.check_stale, clock=steady_clock())

    def check_stale(self) -> None:
        self.reference.take(self.last_state_stamp)   # no states coming (yet): the chunks are still taken in
        if self.last_state_wall is None:
            return
        limit = self.get_parameter("stale_periods").value * self.period
        if time.monotonic() - self.last_state_wall <= limit:
            return
        if not self.stale:
            self.stale = True
            self.stale_events += 1
            action = ("lockstep: waiting for the plant" if self.mode == "lockstep"
                      else f"{self.get_parameter('stale_action').value} effort until it returns")
            self.loop_log.warning(f"no joint_states for more than {limit:.3f} s: {action} "
                                  f"({self.stale_events} times so far)", throttle_s=LOG_THROTTLE_S)
        if self.mode == "lockstep" or self.role is not None or not self.first_command_sent:
            # lockstep: the plant applies nothing unasked; a pair: the plant's safe stop, not two voices; not
            # commanded yet (no reference yet): nothing to hold, and a zero would release the plant's brakes
            return
        if self.get_parameter("stale_action").value == "zero":
            effort = np.zeros(self.n)
        else:
            effort = self.last_effort
        self.publish_effort(self.last_state_stamp if self.last_state_stamp >= 0 else 0, effort, signals=None)

    # --- parameters -----------------------------------------------------------------------------
    def on_parameters(self, changes) -> SetParametersResult:
        """Validate, rebuild the law (its ``from_parameters``, reusing what did not change, e.g. TVSC's tables),
        swap it in at the next sample."""
        refused = own_change_error("controller", changes)
        if refused:
            return SetParametersResult(successful=False, reason=refused)
        for change in changes:
            if change.name == "stale_periods":
                self.start_watchdog(change.value)
        scenario_changes = [c for c in changes if c.name in self.params or "." in c.name]
        if not scenario_changes:
            return SetParametersResult(successful=True)
        try:
            merged = ScenarioParameters.merged(self.params, scenario_changes)
            # a change not yet applied (pending) may have rebuilt parts of the law: build on those
            current = self.pending_controller if self.pending_controller is not None else self.controller
            refused = registry.law(merged["controller"]).live_change_error(merged, self.model, previous=current)
            if refused:
                return SetParametersResult(successful=False, reason=refused)
            controller = scenarios.build_controller(merged, self.model, previous=current)
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        self.params = merged
        self.pending_controller = controller
        return SetParametersResult(successful=True)

    # --- reporting ------------------------------------------------------------------------------
    def collect_diagnostics(self):
        return controller_diagnostics(self)

    def on_shutdown(self) -> None:
        report_counts(self.get_name(), self.published, self.received, controller_report(self))
        if self.standby is not None:
            self.standby.close()   # this node commands no more: its peer may take over at once (rule 2a)
