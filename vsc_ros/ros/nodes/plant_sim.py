"""``plant_sim``: the simulated arm. Publishes joint_states and /clock, applies effort commands.

lockstep (default): the plant owns simulated time; it publishes the state at t_k and advances one
period only after the effort command stamped t_k arrives (re-sending the state if nothing comes
back within ``resend_interval``; a ``command_timeout`` without a command is an error naming the
missing node); ``/clock`` every ``clock_every``-th sample. realtime: a 1 kHz wall-clock deadline loop
(not an rclpy timer: measured, it misses fewer periods) on wall time, no ``/clock``; state k is stamped
t_0 + k Ts, t_0 (``start_time_ns`` in ``run_info``) a moment after the graph connected; each tick applies
the latest command (a command not there by the tick is a deadline miss), and zero effort after
``command_timeout`` without one.

Per step the plant publishes only ``joint_states`` (its ``effort`` field is the effort applied over the
period before); ``~/applied_effort`` goes out every ``applied_effort_every``-th sample and for the last
one. ``run_info`` (latched) carries the scenario, the run's ``duration`` (the plant owns the run length:
the trajectory node follows it) and ``start_time_ns``.

With a hot standby (``standby``; :mod:`vsc_ros.core.redundancy`) the plant applies only commands of the newest
term (``header.frame_id`` ``<node>#<term>``) and logs each takeover in its report (``redundancy``). Beside it:
:mod:`vsc_ros.ros.plant_start` (the start), :mod:`vsc_ros.ros.plant_safe_stop`, :mod:`vsc_ros.ros.plant_report`.
"""
from __future__ import annotations

import json
import time

import numpy as np
import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from vsc_ros import scenarios
from vsc_ros.core.control import registry
from vsc_ros.core.redundancy import CommandArbiter
from vsc_ros.core.simulation import make_integrator
from vsc_ros.ros import protocol
from vsc_ros.ros import interface as topics
from vsc_ros.ros.diagnostics import DiagnosticsPublisher, DurationStats, ExclusiveGraph, RejectCounter, report_counts
from vsc_ros.ros.interface import stamp_to_ns
from vsc_ros.ros.messages import JointStateCodec, finite_vector, joint_order, ns_to_stamp
from vsc_ros.ros.params import ScenarioParameters, declare_own_parameters, own_change_error, require
from vsc_ros.ros.plant_report import judge_run, plant_diagnostics, plant_report
from vsc_ros.ros.plant_safe_stop import PlantSafeStop
from vsc_ros.ros.plant_start import PlantStart
from vsc_ros.ros.rclpy_compat import LoopLogger
from vsc_ros.ros.robot_description import publish_robot_description
from vsc_ros.ros.run_end import PlantEndAnnouncer
from vsc_ros.ros.runtime import node_scheduling, run_node, schedule_late_delivery_threads


class PlantSim(PlantSafeStop, Node):
    def __init__(self):
        super().__init__(topics.PLANT_NODE)
        self.loop_log = LoopLogger(self.get_logger())   # for what runs while the loop runs: tens of us a line, not 1 ms
        # all groups: run_info then documents the whole scenario for analysis from the bag alone
        self.scenario_parameters = ScenarioParameters(self, ("plant", "reference", *registry.groups()))
        own = declare_own_parameters(self, "plant")
        self.scheduling = node_scheduling(self, own, "plant")
        self.progress, self.clock_every, self.applied_effort_every = (
            own["progress"], own["clock_every"], own["applied_effort_every"])
        self.respawn_allowance, self.start_lead = own["respawn_allowance"], own["start_lead"]
        self.on_command_timeout, self.brake_timeout_periods = own["on_command_timeout"], own["brake_timeout_periods"]
        self.standby = own["standby"]
        params = self.scenario_parameters.values()
        require(params, ("arm", "control_period", "duration"), self.get_name())
        self.mode = own["mode"]
        try:
            self.arm = scenarios.build_arm(params, nominal=False)
            self.integrator = make_integrator(self.arm, **scenarios.plant_options(params, self.arm.n_joints))
        except (scenarios.ScenarioError, ValueError) as error:
            raise SystemExit(f"{self.get_name()}: {error}") from None
        self.params = params
        self.period_ns = int(round(params["control_period"] * 1e9))
        self.steps = scenarios.sample_count(params)
        self.joint_names = list(self.arm.joint_names)
        self.n = len(self.joint_names)
        self.exit_code = 0
        self.handshake = PlantStart(self)   # waiting for the graph, the realtime t_0 handshake
        self._create_interfaces(own)
        self._reset_counters()
        self.diagnostics = DiagnosticsPublisher(self, lambda: plant_diagnostics(self))
        self.publish_run_info()
        self.description_publisher = publish_robot_description(self, params)   # the arm for RViz / Foxglove
        self.run_end = PlantEndAnnouncer(self)   # plant_sim/finished for nodes started by hand (ros2 run)
        # one run: this plant, one controller, one trajectory node (a second is another run on the domain)
        # the plant's own topics stay at one: a second plant is a second run
        restartable = 1 + self.respawn_allowance + int(self.standby)
        self.exclusive = ExclusiveGraph(self, {topics.JOINT_STATES: 1, topics.CLOCK: 1, topics.RUN_INFO: 1,
                                               topics.EFFORT_COMMAND: restartable,
                                               topics.EFFORT_COMMANDS_ROS2_CONTROL: restartable,
                                               topics.REFERENCE: restartable})

    def _create_interfaces(self, own: dict) -> None:
        """Publishers and subscriptions per mode and command interface."""
        qos = topics.sample_qos()
        self.clock_publisher = (self.create_publisher(Clock, topics.CLOCK, qos)
                                if self.mode == "lockstep" and self.clock_every else None)
        self.state_publisher = self.create_publisher(JointState, topics.JOINT_STATES, qos)
        self.applied_publisher = self.create_publisher(JointState, "~/applied_effort", qos)
        self.info_publisher = self.create_publisher(String, topics.RUN_INFO, topics.latched_qos())
        inputs = qos if self.mode == "lockstep" else topics.realtime_input_qos()
        # one command input only: every subscription costs a Python callback per period
        self.command_interface = own["command_interface"]
        if self.command_interface == "stamped":
            # raw: the command's CDR bytes read by the loop's codec, not built into an rclpy message first
            self.create_subscription(JointState, topics.EFFORT_COMMAND, self.on_stamped_command_bytes, inputs,
                                     raw=True)
        elif self.command_interface == "array" and self.mode == "realtime":
            self.create_subscription(Float64MultiArray, topics.EFFORT_COMMANDS_ROS2_CONTROL,
                                     self.on_array_command, inputs)
        else:
            raise SystemExit(f"{self.get_name()}: command_interface must be 'stamped', or 'array' in realtime "
                             f"mode (lockstep pairs commands with states by stamp), got "
                             f"{self.command_interface!r} in {self.mode}")
        self.add_on_set_parameters_callback(self.on_parameters)
        self.handshake.listen(own["wait_for_recorder"])

    def _reset_counters(self) -> None:
        """What the run counts and measures (the shutdown report and /diagnostics read them)."""
        self.rejects = RejectCounter(self)
        self.published = {"joint_states": 0, "applied_effort": 0, "clock": 0}
        self.received = {"effort_command": 0, "effort_controller/commands": 0}  # only one is subscribed
        self.pending: dict[int, np.ndarray] = {}   # stamped commands by state stamp (lockstep)
        self.latest_command = np.zeros(self.n)
        self.latest_command_wall = None
        self.fresh_array_command = False
        self.state_sent_wall: dict[int, float] = {}
        self.latency = DurationStats()
        self.tick_lateness = DurationStats()   # realtime: how late each tick started (us)
        # every control period of a realtime run is one of three (fresh + stale + skipped = steps):
        self.fresh_periods = 0     # the effort applied was computed from the state published at its start
        self.deadline_misses = 0   # stale: a state went out, its command was not there by the next tick
        self.skipped_periods = 0   # no state at its start (after an overrun): the arm went on under the last effort
        self.overruns = 0   # realtime periods that ended after the next tick was due
        self.skip_periods = 0      # periods to go by without a state at the next tick (after an overrun)
        self.missed_in_a_row = 0   # realtime periods since the last fresh command
        self.reset_safe_stop()
        self.last_applied = np.zeros(self.n)
        self.last_applied_stamp = None
        self.arbiter = CommandArbiter(self.period_ns)   # the newest term of a hot-standby pair only
        self.codec = JointStateCodec(self.joint_names)   # joint_states out, effort_command in, as CDR bytes
        self.status = "starting"
        self.start_ns = 0 if self.mode == "lockstep" else None   # stamp of state 0
        self.loop_cpu = {}

    # --- commands -----------------------------------------------------------------------------
    def on_stamped_command_bytes(self, data: bytes) -> None:
        try:
            msg = self.codec.decode(data)
        except ValueError as error:
            self.received["effort_command"] += 1
            self.rejects.reject(topics.EFFORT_COMMAND, str(error))
            return
        self.on_stamped_command(msg)

    def on_stamped_command(self, msg) -> None:
        self.received["effort_command"] += 1
        try:
            order = joint_order(self.arm.joint_names, msg.name)
            effort = finite_vector(msg.effort, self.n, "effort")
            if order is not None:
                effort = effort[order]
        except ValueError as error:
            self.rejects.reject(topics.EFFORT_COMMAND, str(error))
            return
        stamp_ns = stamp_to_ns(msg.header.stamp)
        admitted, new_term = self.arbiter.admit(stamp_ns, msg.header.frame_id)
        if not admitted:
            return   # an older term's: the other controller of the pair took over (counted)
        if new_term:
            self.pending.clear()   # answers of the old term wait no more
            self.loop_log.info(f"takeover: {self.arbiter.takeovers[-1] if self.arbiter.takeovers else ''}")
        self._accept(stamp_ns, effort)

    def on_array_command(self, msg: Float64MultiArray) -> None:
        """ros2_control-style command (no stamp), ``command_interface: array`` in realtime mode."""
        self.received["effort_controller/commands"] += 1
        try:
            effort = finite_vector(msg.data, self.n, "data")
        except ValueError as error:
            self.rejects.reject(topics.EFFORT_COMMANDS_ROS2_CONTROL, str(error))
            return
        self._accept(None, effort)

    def _accept(self, stamp_ns, effort) -> None:
        now = time.monotonic()
        if self.start_ns is None:   # realtime before t_0: no state of this run to answer yet (it crashed stamp_of)
            return self.rejects.reject(self.command_topic, "a command before the run's start (no state to answer yet)")
        if stamp_ns is None:  # ros2_control-style: answers the latest state, whichever it was
            self.fresh_array_command = True
            if self.state_sent_wall:
                self.latency.add((now - self.state_sent_wall[max(self.state_sent_wall)]) * 1e6)
        else:
            if stamp_ns == self.last_applied_stamp:
                return  # a second answer to a re-sent state: already applied
            sent = self.state_sent_wall.pop(stamp_ns, None)
            if sent is None and self.mode == "lockstep" and stamp_ns != self.stamp_of(self.integrator.step_index):
                self.rejects.reject(topics.EFFORT_COMMAND, f"stale or unknown stamp: {stamp_ns} ns")
                return
            if sent is not None:
                self.latency.add((now - sent) * 1e6)
            self.pending[stamp_ns] = effort
        self.latest_command = effort
        self.latest_command_wall = now

    # --- parameters ------------------------------------------------------------------------------
    def on_parameters(self, changes) -> SetParametersResult:
        """Effort limits and the disturbance change at the next period; the controller's and the
        reference's parameters are declared here only to document the run (``run_info``)."""
        refused = own_change_error("plant", changes)
        if refused:
            return SetParametersResult(successful=False, reason=refused)
        plant_changes = [c for c in changes if c.name.startswith("plant.") or c.name == "duration"]
        others = [c.name for c in changes if c.name in scenarios.PARAMETERS and c not in plant_changes]
        if others:
            return SetParametersResult(successful=False, reason=(
                f"{', '.join(others)}: plant_sim only records these in run_info; set them on the node "
                "that uses them (controller or trajectory_publisher)"))
        try:
            merged = ScenarioParameters.merged(self.params, plant_changes)
            options = scenarios.plant_options(merged, self.n)
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        self.integrator.set_effort_limits(options["effort_limits"])
        self.integrator.disturbance = options["disturbance"]
        if any(c.name == "duration" for c in plant_changes):
            self.steps = scenarios.sample_count(merged)
        self.params = merged
        self.publish_run_info()
        return SetParametersResult(successful=True)

    def publish_run_info(self) -> None:
        self.info_publisher.publish(String(data=json.dumps({**self.params, "start_time_ns": self.start_ns,
                                                            "mode": self.mode})))

    # --- stepping --------------------------------------------------------------------------------
    def stamp_of(self, step: int) -> int:
        return self.start_ns + step * self.period_ns

    def publish_state(self) -> int:
        """/clock first (lockstep, every ``clock_every``-th sample), then the state."""
        step = self.integrator.step_index
        stamp_ns = self.stamp_of(step)
        # the CDR bytes of the JointState, encoded here: rclpy's conversion of a message object costs more
        state = self.codec.encode(stamp_ns, self.integrator.q.tolist(), self.integrator.q_dot.tolist(),
                                  self.last_applied.tolist())
        if self.mode == "lockstep" and self.clock_every and step % self.clock_every == 0:
            clock = Clock()
            ns_to_stamp(stamp_ns, clock.clock)
            self.clock_publisher.publish(clock)
            self.published["clock"] += 1  # counted right after each publish (shutdown can interrupt)
        self.state_sent_wall[stamp_ns] = time.monotonic()
        self.state_publisher.publish(state)
        self.published["joint_states"] += 1
        return stamp_ns

    def apply(self, stamp_ns: int, effort) -> tuple:
        """Clip and apply ``effort`` for one period; returns what ``~/applied_effort`` would say of it, which
        the caller publishes (if due) after the next state (the loop waits for the state, not this record)."""
        applied = self.integrator.clip(effort)
        record = (stamp_ns, self.integrator.q, self.integrator.q_dot, applied)
        try:
            self.integrator.advance(applied)
        except FloatingPointError as error:
            raise SystemExit(f"{self.get_name()}: {error}") from None
        self.last_applied = applied
        self.last_applied_stamp = stamp_ns
        self.arbiter.history.append(applied)
        if len(self.state_sent_wall) > 100:  # states never answered (realtime misses)
            for old in [k for k in self.state_sent_wall if k < stamp_ns]:
                del self.state_sent_wall[old]
        return record

    def publish_applied(self, record: tuple | None, last: bool = False) -> None:
        every = self.applied_effort_every
        if record is not None and (last or (every and (self.integrator.step_index - 1) % every == 0)):
            stamp_ns, q, q_dot, applied = record
            msg = JointState(name=self.joint_names, position=q.tolist(), velocity=q_dot.tolist(),
                             effort=applied.tolist())
            ns_to_stamp(stamp_ns, msg.header.stamp)
            self.applied_publisher.publish(msg)
            self.published["applied_effort"] += 1

    @property
    def command_topic(self) -> str:
        """The topic the commands come on (``command_interface``: stamped, or ros2_control's array)."""
        return topics.EFFORT_COMMAND if self.command_interface == "stamped" else topics.EFFORT_COMMANDS_ROS2_CONTROL

    def report_progress(self) -> None:
        if not self.progress:
            return
        now = time.monotonic()
        if now >= getattr(self, "_next_progress", 0.0):
            self._next_progress = now + 1.0
            protocol.write_progress(self.integrator.time, self.steps * self.period_ns / 1e9)

    def mark_loop(self, event: str) -> None:
        """Loop start/end with this process's CPU time, for the bring-up's CPU-per-wall-second figure."""
        self.loop_cpu[event] = (time.process_time(), time.monotonic())
        if self.progress:
            protocol.write_loop(event, *self.loop_cpu[event])

    def run_lockstep(self) -> None:
        self.handshake.wait_for_graph()
        self.status = "running"
        self.mark_loop("start")
        timeout = self.get_parameter("command_timeout").value
        resend = self.get_parameter("resend_interval").value
        applied = None
        for _ in range(self.steps):
            self.report_progress()
            self.exclusive.check()
            stamp_ns = self.publish_state()
            self.publish_applied(applied)
            started = last_sent = time.monotonic()
            while stamp_ns not in self.pending:
                self.loop_executor.spin_once(timeout_sec=resend / 4)
                now = time.monotonic()
                if not rclpy.ok():
                    return
                if now - started > timeout:
                    raise SystemExit(f"{self.get_name()}: no effort command for t = {stamp_ns / 1e9:.3f} s "
                                     f"within {timeout} s: {self.handshake.missing_node_hint()}")
                if now - last_sent > resend:
                    self.publish_state()  # a first message can be lost before discovery settles
                    last_sent = now
            applied = self.apply(stamp_ns, self.pending.pop(stamp_ns))
            self.fresh_periods += 1   # lockstep waits for the command of the state it published
            self.pending.clear()
        self.exclusive.check(force=True)  # a graph discovered late still voids the run
        self.mark_loop("end")
        self.publish_applied(applied, last=True)
        self.status = "done"

    def run_realtime(self) -> None:
        """The real-time loop: one state per tick of the wall-time grid, the latest command applied.

        One function of about 75 lines on purpose: it is the per-period path, read top to bottom as one
        period runs, and every call it would be split into costs a Python call per period at 1 kHz.
        """
        self.handshake.wait_for_graph()
        schedule_late_delivery_threads(self, self.scheduling)
        self.status = "running"
        timeout = self.get_parameter("command_timeout").value
        period = self.period_ns / 1e9
        self.previous_stamp = None
        done = []
        first_tick = self.handshake.announce_t0()   # t_0 once every controller holds the reference from it
        if first_tick is None:
            return

        def tick():
            applied = None
            if self.previous_stamp is not None:
                effort = self.pending.pop(self.previous_stamp, None)
                if effort is None and self.fresh_array_command:
                    effort = self.latest_command  # an unstamped command that came in since the last tick
                self.fresh_array_command = False
                if effort is None:
                    self.deadline_misses += 1
                    self.missed_in_a_row += 1
                    effort = self.on_missing_command(timeout)
                else:
                    self.fresh_periods += 1
                    if self.arbiter.awaiting_fresh:   # the new term's first fresh command: complete its takeover
                        limits = self.integrator.effort_limits
                        self.arbiter.on_fresh(self.missed_in_a_row, np.clip(effort, -limits, limits), self.last_applied,
                                             self.previous_stamp)
                    self.missed_in_a_row = 0
                    if self.braked:
                        self.release_brakes()
                self.pending.clear()
                applied = (self.apply_braked if self.braked else self.apply)(self.previous_stamp, effort)
                # periods that went by without a tick (an overrun): the arm went on under this effort, and
                # none of them had a fresh command (a drive's brakes do not wait for a late plant loop)
                skips = min(self.skip_periods, self.steps - self.integrator.step_index)
                for index in range(skips):
                    self.skipped_periods += 1   # counted as they go by (the last overrun may end the run)
                    self.missed_in_a_row += 1
                    if not self.braked and self.brake_due(periods_before_now=skips - 1 - index):
                        self.engage_brakes()
                    applied = (self.apply_braked if self.braked else self.apply)(
                        self.stamp_of(self.integrator.step_index), effort)
            self.skip_periods = 0
            self.report_progress()
            if self.integrator.step_index >= self.steps:
                self.publish_applied(applied, last=True)
                done.append(True)
                return
            self.previous_stamp = self.publish_state()
            self.publish_applied(applied)

        # a deadline loop instead of an rclpy timer: wait for commands until the next tick is due,
        # then tick; the timer would add its own pass through the executor every period
        next_tick = first_tick
        self.mark_loop("start")
        context = self.context
        while not done:
            remaining = next_tick - time.monotonic()
            if remaining > 0:
                if remaining > 5e-4:
                    self.exclusive.check()  # at most once a second, and only with time to spare
                # spin, not sleep, even once this period's command is in: composed, the other nodes' callbacks
                # (the trajectory node's timer, the recorder) run only here (a sleep starved them:
                # docs/measurements/README.md, "Incidents behind the code")
                self.loop_executor.spin_once(timeout_sec=remaining)
                continue
            if not context.ok():   # once per tick: the check takes a lock, a few us
                break
            self.tick_lateness.add(-remaining * 1e6)
            tick()
            next_tick += period
            now = time.monotonic()
            if now > next_tick:
                # overrun: the next tick is already due. Ticking at once would publish the next state
                # before the controller could answer this one (a miss, and with depth-1 inputs this state
                # would never be answered). Instead the next tick is the next one of the wall-time grid,
                # and the periods in between go by without a state, the arm under the effort it has (a
                # real arm does not wait for a late driver): the plant's time stays on wall time, so the
                # reference published ahead of wall time does not run away from it
                self.overruns += 1
                behind = int((now - next_tick) / period) + 1
                self.skip_periods = behind
                next_tick += behind * period
        self.exclusive.check(force=True)  # a graph discovered late still voids the run
        self.mark_loop("end")
        self.status = "done"

    def drive(self, executor) -> None:
        """Run the loop on ``executor`` (this process's, shared with any composed nodes) to the end."""
        self.loop_executor = executor
        if self.mode == "lockstep":
            self.run_lockstep()
        else:
            self.run_realtime()
        self.run_end.announce()
        judge_run(self)

    def on_shutdown(self) -> None:
        self.run_end.announce()   # also after a failure or a stop: the run is over either way
        report_counts(self.get_name(), self.published, self.received, plant_report(self))


def main(args=None) -> int:
    return run_node(PlantSim, args)


if __name__ == "__main__":
    raise SystemExit(main())
