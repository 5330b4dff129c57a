"""``vsc_manager``: the arm, its controllers and the reference in one loop thread, as ros2_control's
controller_manager runs them (:mod:`vsc_ros.core.control_loop`); DDS is not on the loop.

A lifecycle node (``rclpy.lifecycle``): ``configure`` builds the simulated arm (the scenario's plant
integrator), the controllers of ``controllers`` and the reference; ``activate`` starts the loop thread
(first activation: the run's t_0); ``deactivate`` HOLDS POSITION: the loop goes on, the active controller
tracking q_d = q at the moment of deactivation with zero velocity and acceleration (a simulated arm stopped
in time would be no arm; zero effort would let it fall); ``activate`` again resumes the reference at the
present; ``cleanup``/``shutdown`` stop the loop. ``autostart`` (``vsc-ros run --manager``) configures and
activates at once and ends the process at the run's end.

The loop (:class:`~vsc_ros.core.control_loop.LoopRunner`; realtime: absolute deadlines, no executor timer;
lockstep: back to back) does read -> update -> write and hands each period to the publisher thread without
waiting: a full hand-over drops the period and counts it (as realtime_tools' RealtimePublisher skips a
publish when its lock is taken); the loop never waits for DDS. Lockstep alone waits for space, so no sample
is lost. By default (``loop_process: true``) the loop runs in a process of its own
(:class:`~vsc_ros.runtime.loop_process.LoopProcess`, periods through a shared-memory ring) under SCHED_FIFO
``thread_priority``: in a thread of this process it would share the GIL with rclpy's publishing (which
holds it inside DDS) and, under SCHED_FIFO, suffer priority inversion. ``loop_process: false`` runs it in a
thread here, through a bounded queue (the comparison ``vsc-ros bench ros --manager`` prints). The publisher thread sends
what the separate graph sends, with the same names and types: ``joint_states`` (effort = applied over the period
before), ``effort_command`` (stamped; and/or ros2_control's ``effort_controller/commands``), ``~/signals``,
``reference`` chunks ahead of the loop, latched ``run_info``, ``plant_sim/applied_effort`` for the last
period, ``~/switches`` (JSON per switch); ``/diagnostics`` at 1 Hz from the executor. So ``mcap_recorder``
records it and ``vsc-ros analyze`` reads the bag unchanged.

``active_controller`` (parameter) switches at the next period, bumpless (see the core module for the
handoff per pair); ``switch_schedule`` (``TIME=CONTROLLER``) switches at given times of the arm.
"""
from __future__ import annotations

import dataclasses
import functools
import threading
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.parameter import Parameter
from std_msgs.msg import String

from vsc_ros import scenarios
from vsc_ros.core.control_loop import LoopRunner, parse_switch_schedule
from vsc_ros.core.statistics import summary
from vsc_ros.core.control import registry
from vsc_ros.ros import interface as topics
from vsc_ros.ros import protocol
from vsc_ros.ros.lifecycle_guard import refuse_invalid_transitions
from vsc_ros.ros.diagnostics import DiagnosticsPublisher, report_counts
from vsc_ros.ros.node_parameters import NODE_PARAMETERS
from vsc_ros.ros.params import ScenarioParameters, declare_checked, declare_own_parameters, own_change_error, require
from vsc_ros.ros.realtime_publisher import STOP_DRAIN_S, ManagerPublisher
from vsc_ros.ros.runtime import run_node
from vsc_ros.runtime.loop_death import LOOP_DEATH_EXIT, loop_death_line
from vsc_ros.runtime.loop_process import LoopProcess
from vsc_ros.runtime.scheduling import apply_scheduling, resolve_priority

_OK = TransitionCallbackReturn.SUCCESS


class VscManager(LifecycleNode):
    def __init__(self):
        super().__init__(topics.MANAGER_NODE)
        self.scenario_parameters = ScenarioParameters(self, ("plant", "reference", *registry.groups()))
        self.own = declare_own_parameters(self, "manager", skip=("active_controller",))
        params = self.scenario_parameters.values()
        require(params, ("arm", "controller", "control_period", "duration"), self.get_name())
        self.params, self.mode = params, self.own["mode"]
        self.period = float(params["control_period"])
        self.steps = scenarios.sample_count(params)
        self.loaded = [k for k in self.own["controllers"] if k] or [params["controller"]]
        if params["controller"] not in self.loaded:
            self.loaded.insert(0, params["controller"])
        # active_controller's choices are the controllers loaded here (ros2 param describe lists them)
        spec = dataclasses.replace(NODE_PARAMETERS["manager"]["active_controller"].spec, choices=tuple(self.loaded))
        self.own["active_controller"] = declare_checked(self, spec, params["controller"])
        self.initial_controller = self.own["active_controller"] or params["controller"]
        try:
            self.schedule = parse_switch_schedule(self.own["switch_schedule"], self.period, self.steps)
        except ValueError as error:
            raise SystemExit(f"{self.get_name()}: {error}") from None
        for name in [self.initial_controller, *self.schedule.values()]:
            if name not in self.loaded:
                raise SystemExit(f"{self.get_name()}: controller {name!r} is not loaded (controllers: "
                                 f"{', '.join(self.loaded)})")
        self.exit_code = 0
        self.loop_death = None  # the loop process died without its end report: what, when (loop_death_line)
        self.loop = None
        self.publisher = None
        self.thread = None      # the loop thread (loop_process: false)
        self.started = False    # the loop was started (first activation)
        self.ran_since = None   # t_0 of the run this process started (kept through cleanup: one run per process)
        self.stop_event = threading.Event()
        self.done = threading.Event()
        self.reported = False
        self.runner = None          # the loop thread's LoopRunner (loop_process: false)
        self.loop_cpu = {}          # loop start/end: (loop thread CPU s, monotonic s, CPU s of the loop's processes)
        self.applied = {"thread_priority": 0}   # the scheduling options as applied to the loop
        self._marks_written = set()
        self.start_ns = None
        self.status = "unconfigured"
        self.add_on_set_parameters_callback(self.on_parameters)
        refuse_invalid_transitions(self)   # a transition the state has not: success=false, not a dead process
        self.diagnostics = DiagnosticsPublisher(self, self.collect_diagnostics)

    # --- lifecycle ----------------------------------------------------------------------------------
    def on_configure(self, state) -> TransitionCallbackReturn:
        if self.ran_since is not None:
            # cleanup ended the arm of this run: a new configure would start another from t = 0 under the same
            # run_info topic into the bag being recorded (two runs in one bag); a new run is a new process
            self.get_logger().error(
                f"configure refused: this process already ran its run (t_0 = {self.ran_since} ns) and cleanup "
                f"ended it; a second run would be written into the same bag from t = 0: start a new run "
                f"(vsc-ros run / ros2 launch, its own bag)")
            return TransitionCallbackReturn.FAILURE
        build = functools.partial(scenarios.build_control_loop, dict(self.params), list(self.loaded),
                                  blend_time=self.own["blend_time"])
        try:
            local = build()   # here too: a bad scenario fails configure with its reason; the reference chunks
        except scenarios.ScenarioError as error:
            self.get_logger().error(f"configure: {error}")
            return TransitionCallbackReturn.FAILURE
        self.reference = local.reference
        if self.own["loop_process"]:
            try:
                self.loop = LoopProcess(build, self.steps, self.period, realtime=self.mode == "realtime",
                                        initial=self.initial_controller, switch_at=self.schedule,
                                        scheduling=self._scheduling(), capacity=self.own["queue_depth"],
                                        start_timeout=self.own["start_timeout"])
            except RuntimeError as error:
                self.get_logger().error(f"configure: the control-loop process: {error}")
                return TransitionCallbackReturn.FAILURE
        else:
            self.loop = local
            if self.initial_controller != self.loop.active:
                self.loop.switch(self.initial_controller)
        self.publisher = ManagerPublisher(self, self.loop, self.own, self.steps)
        self.status = "configured"
        return _OK

    def on_activate(self, state) -> TransitionCallbackReturn:
        if not self.started:
            self.started = True
            lead = self.own["start_lead"] if self.mode == "realtime" else 0.0
            self.start_ns = (self.get_clock().now().nanoseconds + int(lead * 1e9)) if self.mode == "realtime" else 0
            self.publisher.start(self.start_ns, self.params)
            self.ran_since = self.start_ns
            first = time.monotonic() + lead
            if isinstance(self.loop, LoopProcess):
                self.loop.start(first)
            else:
                self.thread = threading.Thread(target=self.run_loop, args=(first,), name="vsc_manager loop",
                                               daemon=True)
                self.thread.start()
        self.loop.resume()
        self.status = "active"
        return super().on_activate(state)

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        if self.loop is not None:
            self.loop.hold_position()
        self.status = "inactive (holding position)"
        return super().on_deactivate(state)

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self.stop_loop()
        self.loop = self.publisher = self.thread = self.runner = None
        self.started = False
        self.loop_cpu = {}
        self.done.clear()
        self.stop_event.clear()
        self.status = "unconfigured"
        return _OK

    def on_shutdown(self, state=None):
        """Lifecycle ``shutdown`` (with a state), and the process's end (run_nodes: the shutdown report)."""
        self.stop_loop()
        if state is not None:
            return _OK
        if not self.reported:
            self.reported = True
            report_counts(self.get_name(), self.publisher.published if self.publisher else {}, {},
                          {"timing": self.timing(), "switches": [s.to_dict() for s in (self.loop.switches
                                                                                       if self.loop else [])],
                           "status": self.status,
                           **({"loop_death": self.loop_death} if self.loop_death else {})})
        return None

    def stop_loop(self) -> None:
        self.stop_event.set()
        if isinstance(self.loop, LoopProcess):
            self.loop.stop_loop()
        elif isinstance(self.thread, threading.Thread):
            self.thread.join(timeout=5.0)
        if self.publisher is not None:
            self.publisher.stop()
        if isinstance(self.loop, LoopProcess):
            self.loop.stop()
            self.loop_finished()

    # --- the loop ----------------------------------------------------------------------------------
    def _scheduling(self) -> dict:
        options = {key: self.own[key] for key in ("thread_priority", "cpu_affinity", "lock_memory")}
        return {**options, "thread_priority": resolve_priority(options["thread_priority"], "manager")}

    def run_loop(self, first_tick: float) -> None:
        """``loop_process: false``: the loop in this thread, each period queued for the publisher thread."""
        self.applied, warnings = apply_scheduling(self._scheduling())
        for warning in warnings:
            self.get_logger().warning(warning)
        self.runner = runner = LoopRunner(self.loop, self.steps, self.period, self.mode == "realtime",
                                          first_tick=first_tick, switch_at=self.schedule)
        self.loop_cpu = runner.marks
        try:
            runner.run(self.publisher.hand_over, stop=self.stop_event.is_set)
        except FloatingPointError as error:
            self.get_logger().error(str(error))
            self.exit_code = 1
        finally:
            self.status = "done" if runner.finished else self.status
            self.done.set()

    def loop_finished(self) -> bool:
        """Whether the loop ended (its thread, or its process's end report); the process's marks and status
        are taken from that report once."""
        if not isinstance(self.loop, LoopProcess):
            return self.done.is_set()
        loop = self.loop
        if not isinstance(self.thread, threading.Thread) and self.publisher is not None and not self.publisher.running:
            loop.poll(0.0)   # the publisher thread (which reads the child's events) is not running
        if loop.scheduling and self.applied.get("scheduling_read") is None:
            self.applied = {**loop.scheduling, "scheduling_read": True}
            for warning in loop.warnings:
                self.get_logger().warning(warning)
        if "start" not in self.loop_cpu and loop.k > 0:
            self.loop_cpu["start"] = (0.0, time.monotonic(), self._processes_cpu())
        if not self.done.is_set() and loop.done:
            death = loop.death()
            if death is not None:
                self.loop_death = {**death, "period": loop.k, "periods": self.steps}
                self.loop_death["line"] = loop_death_line(self.loop_death)
                self.get_logger().error(self.loop_death["line"])
                self.exit_code = LOOP_DEATH_EXIT
                self.status = self.loop_death["line"]
                if self.context.ok():
                    self.diagnostics.publish()   # now: the process ends before the next 1 Hz status
            if loop.error is not None:
                self.get_logger().error(f"control loop: {loop.error}")
                self.exit_code = 1
            result = loop.result or {}
            marks = result.get("marks", {})
            if "start" in marks and "end" in marks:
                # the child's own marks: its loop thread's CPU and monotonic time (one clock for both)
                cpu = self._processes_cpu()
                self.loop_cpu = {"start": (marks["start"][0], marks["start"][1],
                                           cpu - (marks["end"][2] - marks["start"][2])),
                                 "end": (marks["end"][0], marks["end"][1], cpu)}
            self.status = "done" if result.get("finished") else self.status
            self.done.set()
        return self.done.is_set()

    def _processes_cpu(self) -> float:
        """CPU s of this process and the loop's (the bring-up's CPU meter reads the driver's marks)."""
        import psutil

        cpu = time.process_time()
        try:
            times = psutil.Process(self.loop.process.pid).cpu_times()
            cpu += times.user + times.system
        except (psutil.Error, AttributeError):
            pass
        return cpu

    def write_marks(self) -> None:
        if not self.own["progress"]:
            return
        for event in ("start", "end"):
            if event in self.loop_cpu and event not in self._marks_written:
                self._marks_written.add(event)
                protocol.write_loop(event, self.loop_cpu[event][2], self.loop_cpu[event][1])

    # --- parameters, running the process -----------------------------------------------------------
    def on_parameters(self, changes) -> SetParametersResult:
        refused = own_change_error("manager", changes)
        if refused:
            return SetParametersResult(successful=False, reason=refused)
        for change in changes:
            if change.name == "active_controller":
                if change.value not in self.loaded:
                    return SetParametersResult(successful=False, reason=(
                        f"active_controller {change.value!r} is not loaded (controllers: {', '.join(self.loaded)})"))
                if self.loop is not None and change.value != self.loop.active:   # not the mirror's own write
                    self.loop.switch(change.value)
                else:
                    self.initial_controller = change.value
            elif change.name in scenarios.PARAMETERS:
                return SetParametersResult(successful=False, reason=(
                    f"{change.name}: the manager's scenario is fixed while it runs (cleanup, then configure)"))
        return SetParametersResult(successful=True)

    def mirror_active_controller(self) -> None:
        """``active_controller`` reads back what the loop runs: a switch it made (``switch_schedule``) is written
        back, and so logged and on /parameter_events like a ``ros2 param set``."""
        active = self.loop.active if self.loop is not None else None
        if active is None or active == getattr(self, "_mirrored", None):
            return
        self._mirrored = active
        if self.get_parameter("active_controller").value != active:
            self.set_parameters([Parameter("active_controller", value=active)])

    def drive(self, executor) -> None:
        """The process's main thread: the executor (parameters, lifecycle services, diagnostics) in a
        ``spin_once`` loop; with ``autostart``, configure + activate (after the recorder) and end with the run."""
        self.loop_executor = executor
        if self.own["autostart"]:
            # configure first: the recorder is ready once every topic it records has a publisher
            if self.trigger_configure() != _OK:
                raise SystemExit(f"{self.get_name()}: could not configure (see the log)")
            self.wait_for_recorder(executor)
            if self.trigger_activate() != _OK:
                raise SystemExit(f"{self.get_name()}: could not activate (see the log)")
        next_progress = 0.0
        while rclpy.ok() and not (self.loop_finished() and self.own["autostart"]):
            executor.spin_once(timeout_sec=0.05)
            self.write_marks()
            self.mirror_active_controller()
            if self.own["progress"] and self.loop is not None and time.monotonic() >= next_progress:
                next_progress = time.monotonic() + 1.0
                protocol.write_progress(self.loop.k * self.period, self.steps * self.period)
        self.write_marks()
        if not self.done.is_set():   # a shutdown before the run's end: the loop stops at its next period
            self.stop_event.set()
            if isinstance(self.loop, LoopProcess):
                self.loop.stop_loop()
        if self.publisher is not None:
            # everything handed over is published before the process drains (an interrupted run: for
            # STOP_DRAIN_S at most, a lockstep ring can hold seconds of it); the executor turns meanwhile
            self.publisher.stop(spin=lambda: executor.spin_once(timeout_sec=0.01),
                                drain_s=None if self.done.is_set() else STOP_DRAIN_S)
        self.spin_until_idle(executor)

    @staticmethod
    def spin_until_idle(executor, idle_s: float = 0.5, timeout_s: float = 60.0) -> None:
        """Spin until ``idle_s`` without an event: a node composed in this process (the recorder) takes in
        everything still queued for it, however far behind the loop it fell."""
        end = time.monotonic() + timeout_s
        idle_since = time.monotonic()
        while rclpy.ok() and time.monotonic() < end and time.monotonic() - idle_since < idle_s:
            began = time.monotonic()
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() - began < 0.045:   # returned before its timeout: it ran a callback
                idle_since = time.monotonic()

    def wait_for_recorder(self, executor) -> None:
        if not self.own["wait_for_recorder"]:
            return
        ready = []
        self.create_subscription(String, f"{topics.RECORDER_NODE}/ready", lambda msg: ready.append(1),
                                 topics.latched_qos())
        deadline = time.monotonic() + self.own["start_timeout"]
        while rclpy.ok() and not ready:
            if time.monotonic() > deadline:
                raise SystemExit(f"{self.get_name()}: mcap_recorder not ready after start_timeout "
                                 f"({self.own['start_timeout']} s)")
            executor.spin_once(timeout_sec=0.05)
        # ready means the recorder's readers matched our writers; ours must match theirs too, or the first
        # (volatile) samples are lost, and lockstep, which waits for the recorder's counts, would stall on them
        volatile = [self.publisher.state_pub, self.publisher.command_pub or self.publisher.array_pub]
        while rclpy.ok() and not all(pub.get_subscription_count() >= 1 for pub in volatile):
            if time.monotonic() > deadline:
                raise SystemExit(f"{self.get_name()}: the recorder is ready but our joint_states / effort command "
                                 f"publishers saw no subscriber within start_timeout ({self.own['start_timeout']} s)")
            executor.spin_once(timeout_sec=0.05)
        settle = time.monotonic() + 0.3   # the rest of the recorder's side of discovery can trail ours
        while rclpy.ok() and time.monotonic() < settle:
            executor.spin_once(timeout_sec=0.05)

    # --- reporting -----------------------------------------------------------------------------------
    def _loop_report(self) -> dict:
        """The loop's counts, tick lateness (us), worst tick and marks: live from the loop thread's runner,
        or the loop process's end report (live counts from its ring while it runs)."""
        if isinstance(self.loop, LoopProcess):
            if self.loop.result is not None:
                return self.loop.result
            return {"counts": self.loop.counts(), "lateness_us": np.empty(0), "worst": (0.0, None), "marks": {}}
        if self.runner is not None:
            runner = self.runner
            return {"counts": dict(runner.counts), "lateness_us": runner.lateness_us[:runner.late_count],
                    "worst": runner.worst, "marks": runner.marks}
        return {"counts": {"periods": 0, "updated": 0, "skipped": 0, "dropped": 0}, "lateness_us": np.empty(0),
                "worst": (0.0, None), "marks": {}}

    def timing(self) -> dict:
        report = self._loop_report()
        counts = report["counts"]
        ticks = counts["updated"] + counts["skipped"]
        result = {"mode": self.mode, "steps": counts["periods"], **counts,
                  "loop": "process" if isinstance(self.loop, LoopProcess) else "thread",
                  "thread_priority": self.applied.get("thread_priority", 0),
                  # over the run's periods: a loop that ended early did not command the rest
                  "fresh_command_ratio": counts["updated"] / max(1, ticks, self.steps),
                  "deadline_miss_ratio": counts["skipped"] / max(1, ticks, self.steps)}
        late = report["lateness_us"]
        if len(late):
            result["tick_lateness_us"] = summary(late, (50, 99, 99.9), suffix="_us")
            result["late_over_0.5ms"] = int(np.count_nonzero(late > 500.0))
            per_second = int(round(1.0 / self.period))   # the worst lateness in each second of the loop
            result["tick_lateness_max_per_s_us"] = [float(late[i:i + per_second].max())
                                                    for i in range(0, len(late), per_second)]
        marks = report["marks"] or self.loop_cpu
        if "start" in marks and "end" in marks:
            (thread0, wall0, cpu0), (thread1, wall1, cpu1) = marks["start"], marks["end"]
            result.update(loop_wall_s=wall1 - wall0, loop_cpu_s=cpu1 - cpu0, loop_thread_cpu_s=thread1 - thread0,
                          loop_thread_cores=(thread1 - thread0) / (wall1 - wall0) if wall1 > wall0 else None)
        if self.publisher is not None:
            result["queue"] = queue = self.publisher.queue_report()
            late_s, deadline = report["worst"]
            began = queue.pop("longest_publish_at")
            if deadline is not None and began is not None:
                # did the loop's worst tick fall inside the publisher thread's longest publish?
                result["worst_tick_during_longest_publish"] = bool(
                    began <= deadline + late_s and deadline <= began + queue["longest_period_publish_ms"] / 1e3)
        return result

    def collect_diagnostics(self):
        report = self._loop_report()
        counts, late = report["counts"], report["lateness_us"]
        recent = summary(late[-1000:], (50, 99), suffix="_us") if len(late) else {}
        dropped = self.diagnostics.new_since_last("dropped", counts["dropped"])
        level = DiagnosticStatus.WARN if dropped else DiagnosticStatus.OK
        message = f"{self.status}; {dropped} samples dropped in the last second" if dropped else self.status
        if self.loop_death is not None:
            level, message = DiagnosticStatus.ERROR, self.loop_death["line"]
        return level, message, {"periods": self.loop.k if self.loop else 0, "mode": self.mode,
                                "active_controller": self.loop.active if self.loop else "",
                                "queue_drops": counts["dropped"], "skipped_periods": counts["skipped"],
                                "tick_lateness": recent}


def main(args=None) -> int:
    return run_node(VscManager, args)


if __name__ == "__main__":
    raise SystemExit(main())
