"""``vsc_manager``: the arm, its controllers and the reference in one loop thread, as ros2_control's
controller_manager runs them (:mod:`vsc_ros.core.control_loop`); DDS is not on the loop.

A lifecycle node (``rclpy.lifecycle``): ``configure`` builds the simulated arm (the scenario's plant
integrator), the controllers of ``controllers`` and the reference; ``activate`` starts the loop thread
(first activation: the run's t_0); ``deactivate`` HOLDS POSITION: the loop goes on, the active controller
tracking q_d = q at the moment of deactivation with zero velocity and acceleration (a simulated arm stopped
in time would be no arm; zero effort would let it fall); ``activate`` again resumes the reference at the
present; ``cleanup``/``shutdown`` stop the loop. ``autostart`` (``vsc-ros run --manager``) configures and
activates at once and ends the process at the run's end.

The loop thread (realtime: :class:`~vsc_ros.core.control_loop.DeadlineSchedule`, absolute deadlines, no
executor timer; lockstep: back to back) does read -> update -> write and hands each period to the
publisher thread through a bounded queue with ``put_nowait``: a full queue drops the period and counts it
(as realtime_tools' RealtimePublisher skips a publish when its lock is taken); the loop never waits for DDS.
Lockstep alone waits for queue space, so no sample is lost. The publisher thread sends what the separate graph
sends, with the same names and types: ``joint_states`` (effort = applied over the period before),
``effort_command`` (stamped; and/or ros2_control's ``effort_controller/commands``), ``~/signals``,
``reference`` chunks ahead of the loop, latched ``run_info``, ``plant_sim/applied_effort`` for the last
period, ``~/switches`` (JSON per switch); ``/diagnostics`` at 1 Hz from the executor. So ``mcap_recorder``
records it and ``vsc-ros analyze`` reads the bag unchanged.

``active_controller`` (parameter) switches at the next period, bumpless (see the core module for the
handoff per pair); ``switch_schedule`` (``TIME=CONTROLLER``) switches at given times of the arm.
"""
from __future__ import annotations

import os
import threading
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from std_msgs.msg import String

from vsc_ros import scenarios
from vsc_ros.core.control_loop import DeadlineSchedule, parse_switch_schedule
from vsc_ros.core.statistics import summary
from vsc_ros.ros import interface as topics
from vsc_ros.ros import protocol
from vsc_ros.ros.diagnostics import DiagnosticsPublisher, report_counts
from vsc_ros.ros.params import ScenarioParameters, declare_own_parameters, own_change_error, require
from vsc_ros.ros.realtime_publisher import ManagerPublisher
from vsc_ros.ros.runtime import run_node

_OK = TransitionCallbackReturn.SUCCESS


class VscManager(LifecycleNode):
    def __init__(self):
        super().__init__(topics.MANAGER_NODE)
        self.scenario_parameters = ScenarioParameters(self, ("plant", "reference", "sliding_mode", "table",
                                                             "ivsc", "computed_torque"))
        self.own = declare_own_parameters(self, "manager")
        params = self.scenario_parameters.values()
        require(params, ("arm", "controller", "control_period", "duration"), self.get_name())
        self.params, self.mode = params, self.own["mode"]
        self.period = float(params["control_period"])
        self.steps = scenarios.sample_count(params)
        self.loaded = [k for k in self.own["controllers"] if k] or [params["controller"]]
        if params["controller"] not in self.loaded:
            self.loaded.insert(0, params["controller"])
        self.initial_controller = self.own["active_controller"] or params["controller"]
        try:
            self.schedule = parse_switch_schedule(self.own["switch_schedule"], self.period)
        except ValueError as error:
            raise SystemExit(f"{self.get_name()}: {error}") from None
        for name in [self.initial_controller, *self.schedule.values()]:
            if name not in self.loaded:
                raise SystemExit(f"{self.get_name()}: controller {name!r} is not loaded (controllers: "
                                 f"{', '.join(self.loaded)})")
        self.exit_code = 0
        self.loop = None
        self.publisher = None
        self.thread = None
        self.stop_event = threading.Event()
        self.done = threading.Event()
        self.reported = False
        # tick lateness per period (us), written by the loop thread only: preallocated, never resized (a
        # DurationStats' array would be resized under a reader in another thread)
        self.lateness = np.full(self.steps, np.nan)
        self.late_count = 0
        self.worst = (0.0, None)   # the worst lateness (s) and its deadline (monotonic s)
        self.counts = {"periods": 0, "updated": 0, "skipped": 0, "dropped": 0}
        self.loop_cpu = {}
        self._marks_written = set()
        self.start_ns = None
        self.status = "unconfigured"
        self.add_on_set_parameters_callback(self.on_parameters)
        self.diagnostics = DiagnosticsPublisher(self, self.collect_diagnostics)

    # --- lifecycle ----------------------------------------------------------------------------------
    def on_configure(self, state) -> TransitionCallbackReturn:
        try:
            self.loop = scenarios.build_control_loop({**self.params, "controller": self.params["controller"]},
                                                     self.loaded, blend_time=self.own["blend_time"])
        except scenarios.ScenarioError as error:
            self.get_logger().error(f"configure: {error}")
            return TransitionCallbackReturn.FAILURE
        if self.initial_controller != self.loop.active:
            self.loop.switch(self.initial_controller)
        self.reference = self.loop.reference
        self.publisher = ManagerPublisher(self, self.loop, self.own, self.steps)
        self.status = "configured"
        return _OK

    def on_activate(self, state) -> TransitionCallbackReturn:
        if self.thread is None:
            lead = self.own["start_lead"] if self.mode == "realtime" else 0.0
            self.start_ns = (self.get_clock().now().nanoseconds + int(lead * 1e9)) if self.mode == "realtime" else 0
            self.publisher.start(self.start_ns, self.params)
            first = time.monotonic() + lead
            self.thread = threading.Thread(target=self.run_loop, args=(first,), name="vsc_manager loop", daemon=True)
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
        self.loop = self.publisher = self.thread = None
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
                           "status": self.status})
        return None

    def stop_loop(self) -> None:
        self.stop_event.set()
        if self.thread is not None:
            self.thread.join(timeout=5.0)
        if self.publisher is not None:
            self.publisher.stop()

    # --- the loop thread ----------------------------------------------------------------------------
    def _pin_thread(self) -> None:
        """ros2_control's controller_manager options, for this thread (Linux: per thread)."""
        if self.own["cpu_affinity"] >= 0:
            try:
                os.sched_setaffinity(0, {self.own["cpu_affinity"]})
            except OSError as error:
                self.get_logger().warning(f"cpu_affinity {self.own['cpu_affinity']} not applied: {error}")
        if self.own["thread_priority"] > 0:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.own["thread_priority"]))
            except OSError as error:
                self.get_logger().warning(f"thread_priority {self.own['thread_priority']} not applied: {error}")
        if self.own["lock_memory"]:
            import ctypes

            if ctypes.CDLL(None, use_errno=True).mlockall(3) != 0:   # MCL_CURRENT | MCL_FUTURE
                self.get_logger().warning(f"lock_memory not applied: {os.strerror(ctypes.get_errno())}")

    def run_loop(self, first_tick: float) -> None:
        """read -> update -> write per period, each period handed to the publisher thread without waiting."""
        self._pin_thread()
        schedule = DeadlineSchedule(self.period, start=first_tick) if self.mode == "realtime" else None
        loop, hand_over, counts = self.loop, self.publisher.hand_over, self.counts
        self.mark("start")
        try:
            while loop.k < self.steps and not self.stop_event.is_set():
                if schedule is not None:
                    lateness, advanced = schedule.wait()
                    self.lateness[self.late_count] = lateness * 1e6
                    self.late_count += 1
                    if lateness > self.worst[0]:
                        self.worst = (lateness, schedule.deadline(schedule.index))
                    for _ in range(min(advanced - 1, self.steps - loop.k - 1)):   # periods gone by (overrun)
                        loop.hold_period()
                        counts["skipped"] += 1
                if loop.k in self.schedule:
                    loop.switch(self.schedule[loop.k])
                period = loop.update()
                counts["updated"] += 1
                if not hand_over(period, wait=schedule is None):
                    counts["dropped"] += 1
        except FloatingPointError as error:
            self.get_logger().error(str(error))
            self.exit_code = 1
        finally:
            self.mark("end")
            counts["periods"] = loop.k
            self.status = "done" if loop.k >= self.steps else self.status
            self.done.set()

    def mark(self, event: str) -> None:
        """Loop start/end (thread CPU, monotonic, process CPU); the main thread writes the stdout line (two
        threads printing at once would interleave their lines)."""
        self.loop_cpu[event] = (time.thread_time(), time.monotonic(), time.process_time())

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
                if self.loop is not None:
                    self.loop.switch(change.value)
                else:
                    self.initial_controller = change.value
            elif change.name in self.params:
                return SetParametersResult(successful=False, reason=(
                    f"{change.name}: the manager's scenario is fixed while it runs (cleanup, then configure)"))
        return SetParametersResult(successful=True)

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
        while rclpy.ok() and not (self.own["autostart"] and self.done.is_set()):
            executor.spin_once(timeout_sec=0.05)
            self.write_marks()
            if self.own["progress"] and self.loop is not None and time.monotonic() >= next_progress:
                next_progress = time.monotonic() + 1.0
                protocol.write_progress(self.loop.k * self.period, self.steps * self.period)
        self.write_marks()
        if self.publisher is not None:
            self.publisher.stop()   # everything handed over is published before the process drains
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
        settle = time.monotonic() + 0.3   # the recorder's side of discovery can trail ours
        while rclpy.ok() and time.monotonic() < settle:
            executor.spin_once(timeout_sec=0.05)

    # --- reporting -----------------------------------------------------------------------------------
    def timing(self) -> dict:
        counts = dict(self.counts)
        counts["dropped"] = self.counts["dropped"]
        result = {"mode": self.mode, "steps": counts["periods"], **counts,
                  "fresh_command_ratio": (counts["updated"] / max(1, counts["updated"] + counts["skipped"])),
                  "deadline_miss_ratio": counts["skipped"] / max(1, counts["updated"] + counts["skipped"])}
        if self.late_count:
            result["tick_lateness_us"] = summary(self.lateness[:self.late_count], (50, 99, 99.9), suffix="_us")
            late = self.lateness[:self.late_count]
            result["late_over_0.5ms"] = int(np.count_nonzero(late > 500.0))
            per_second = int(round(1.0 / self.period))   # the worst lateness in each second of the loop
            result["tick_lateness_max_per_s_us"] = [float(late[i:i + per_second].max())
                                                    for i in range(0, len(late), per_second)]
        if "start" in self.loop_cpu and "end" in self.loop_cpu:
            (thread0, wall0, cpu0), (thread1, wall1, cpu1) = self.loop_cpu["start"], self.loop_cpu["end"]
            result.update(loop_wall_s=wall1 - wall0, loop_cpu_s=cpu1 - cpu0, loop_thread_cpu_s=thread1 - thread0,
                          loop_thread_cores=(thread1 - thread0) / (wall1 - wall0) if wall1 > wall0 else None)
        if self.publisher is not None:
            result["queue"] = queue = self.publisher.queue_report()
            late_s, deadline = self.worst
            began = queue.pop("longest_publish_at")
            if deadline is not None and began is not None:
                # did the loop's worst tick fall inside the publisher thread's longest publish?
                result["worst_tick_during_longest_publish"] = bool(
                    began <= deadline + late_s and deadline <= began + queue["longest_period_publish_ms"] / 1e3)
        return result

    def collect_diagnostics(self):
        count = self.late_count
        late = summary(self.lateness[max(0, count - 1000):count], (50, 99), suffix="_us") if count else {}
        level = DiagnosticStatus.WARN if self.counts["dropped"] else DiagnosticStatus.OK
        return level, self.status, {"periods": self.loop.k if self.loop else 0, "mode": self.mode,
                                    "active_controller": self.loop.active if self.loop else "",
                                    "queue_drops": self.counts["dropped"], "skipped_periods": self.counts["skipped"],
                                    "tick_lateness": late}


def main(args=None) -> int:
    return run_node(VscManager, args)


if __name__ == "__main__":
    raise SystemExit(main())
