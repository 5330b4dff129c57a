"""A ros2_control-style control loop in one thread: read -> the active controller's update -> write.

As ``controller_manager`` runs it: per period k (t_k = k Ts) the loop reads the hardware's state
(q_k, q_dot_k), samples the reference in-process (q_d, q_d_dot, q_d_ddot at t_k), runs the ACTIVE
controller's ``update()`` and writes its effort u_k to the hardware, which holds it over [t_k, t_k+1)
(zero-order hold). No middleware is on this path; what the outside world sees leaves through
``on_period`` (the ROS node hands it to a publisher thread).

Switching (:meth:`ControlLoop.switch`) takes effect at the next period. The handoff is the same for
every pair, in two parts:

1. memory: ``new.restore(old.state())`` (:class:`vsc_ros.core.control.base.ControllerMemory`): a
   controller of the same class continues exactly; between classes only what both hold is carried (the
   velocity estimate's previous sample, when both use backward differences);
2. bumpless offset: with u_new(t_s) the new law's first output and u_last the last command written,
   the loop writes u(t) = u_new(t) + (u_last - u_new(t_s)) exp(-(t - t_s) / T_b), T_b =
   ``blend_time``: the first new output equals the last command (no step at the switch), and the
   difference fades with time constant T_b (its rate, |offset| Ts / T_b per period, is bounded).

Why both, per pair (the laws of the scenarios): tvsc <-> model_smc share sigma = c e + e_dot and the
velocity history, but tau* from the tables and the full model's equivalent torque differ by the
table's cell error (several N m): offset. ivsc -> computed_torque: the IVSC integral state z has no
counterpart in computed torque (PD + feedforward), nothing to carry but the measured velocity: offset.
computed_torque -> ivsc: IVSC starts its integral state on its plane (``ivsc.integral_start``), so
sigma(t_s) = 0 and its first output is its equivalent control: offset for the rest. tvsc -> tvsc (a
rebuilt controller of the same class): the full memory, and the offset is 0 (same output).

Lockstep = :meth:`ControlLoop.update` called back to back without a clock: with a simulated arm
(:class:`SimulatedArm`, the plant integrator of :func:`vsc_ros.core.simulation.simulate`) it does the
same arithmetic as ``simulate`` in the same order, so its result equals it (tested against it).
Realtime: :class:`DeadlineSchedule` sleeps to absolute deadlines t_0 + k Ts (no drift), measures how
late each period started, and skips periods after an overrun (the arm advanced under the held effort).
:class:`LoopRunner` runs a loop to its end either way and keeps its timing (counts, tick lateness); the
same runner serves a loop thread and a loop process (:mod:`vsc_ros.runtime.loop_process`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from vsc_ros.core.simulation import PlantIntegrator, SimulationResult


class HardwareInterface(Protocol):
    """ros2_control's hardware interface, reduced to what an effort-controlled arm needs."""

    joint_names: tuple[str, ...]

    def read(self) -> tuple[float, np.ndarray, np.ndarray]:
        """(t_k in s of the arm's time, q_k, q_dot_k)."""

    def write(self, effort: np.ndarray) -> np.ndarray:
        """Apply ``effort`` over the coming period; returns the effort actually applied (after limits)."""


class SimulatedArm:
    """A :class:`~vsc_ros.core.simulation.PlantIntegrator` (or an engine with its interface, MuJoCo's) as hardware:
    ``write`` clips the effort to the limits and integrates one period with it held, so the arm's time is k Ts after k
    writes."""

    def __init__(self, integrator: PlantIntegrator):
        self.integrator = integrator
        self.joint_names = tuple(integrator.plant.joint_names)

    def read(self):
        return self.integrator.time, self.integrator.q, self.integrator.q_dot

    def write(self, effort):
        applied = self.integrator.clip(effort)
        self.integrator.advance(applied)
        return applied


@dataclass
class SwitchRecord:
    """One controller switch: when, from and to which controller, the effort before and after."""

    t: float
    from_controller: str
    to_controller: str
    effort_before: list
    effort_after: list
    handoff: str   # what was carried: "memory" keys restored, and the offset applied at t_s

    def to_dict(self) -> dict:
        return {"t_s": self.t, "from": self.from_controller, "to": self.to_controller,
                "effort_before": self.effort_before, "effort_after": self.effort_after, "handoff": self.handoff}


@dataclass
class Period:
    """What one period did: the state read, the reference, the command and the effort applied."""

    k: int
    t: float
    q: np.ndarray
    q_dot: np.ndarray
    reference: tuple
    command: np.ndarray
    applied: np.ndarray
    signals: dict = field(default_factory=dict)
    controller: str = ""


class ControlLoop:
    """read -> active controller's update -> write, once per :meth:`update`; switches at the next period.

    ``controllers``: name -> a core controller (``update(q, q_dot, q_ref, q_ref_dot, q_ref_ddot)`` returning
    a :class:`~vsc_ros.core.control.base.ControlStep`); ``reference(t)`` -> (q_d, q_d_dot, q_d_ddot);
    ``blend_time`` T_b of the bumpless offset (s, > 0).
    """

    def __init__(self, hardware: HardwareInterface, controllers: dict, active: str, reference,
                 blend_time: float = 0.05):
        if active not in controllers:
            raise ValueError(f"active controller {active!r} is not loaded (loaded: {', '.join(controllers)})")
        if not blend_time > 0:
            raise ValueError(f"blend_time must be > 0, got {blend_time}")
        self.hardware, self.controllers, self.reference = hardware, dict(controllers), reference
        self.blend_time = float(blend_time)
        self.active = active
        self.requested: str | None = None
        self.switches: list[SwitchRecord] = []
        self.k = 0
        self.last_command = None
        self._offset = None      # (t_s, u_last - u_new(t_s)) of the last switch, while it matters
        self._last_update_t = None   # the arm's time of the last update (elapsed after held periods)
        self._held = None            # (q, 0, 0) while holding position, else None
        for controller in self.controllers.values():
            controller.reset()

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self.hardware.joint_names)

    def hold_position(self) -> None:
        """From the next period on, the active controller tracks the position read now with zero velocity and
        acceleration (a lifecycle ``deactivate``: the arm held where it is, not dropped)."""
        _, q, _ = self.hardware.read()
        n = len(q)
        self._held = (np.array(q, dtype=float), np.zeros(n), np.zeros(n))

    def resume(self) -> None:
        """Back to the reference, at the present time (a lifecycle ``activate`` after ``deactivate``)."""
        self._held = None

    @property
    def holding(self) -> bool:
        return self._held is not None

    def switch(self, name: str) -> None:
        """Make ``name`` the active controller from the next period on (ValueError if not loaded)."""
        if name not in self.controllers:
            raise ValueError(f"controller {name!r} is not loaded (loaded: {', '.join(self.controllers)})")
        self.requested = name

    def update(self) -> Period:
        """One period: read, the active controller (after a pending switch), write."""
        t, q, q_dot = self.hardware.read()
        reference = self.reference(t) if self._held is None else self._held
        handoff = self._take_switch() if self.requested is not None else None
        # after periods that went by without an update (hold_period), the controller's backward difference
        # spans the time that really elapsed; never in lockstep (elapsed stays None: simulate's arithmetic)
        elapsed = None
        period_s = getattr(getattr(self.hardware, "integrator", None), "control_period", None)
        if self._last_update_t is not None and period_s and t - self._last_update_t > 1.5 * period_s:
            elapsed = t - self._last_update_t
        self._last_update_t = t
        step = self.controllers[self.active].update(q, q_dot, *reference, elapsed=elapsed)
        command = step.effort
        if handoff is not None:
            self._offset = (t, self.last_command - command)
            self.switches.append(SwitchRecord(t, handoff[0], self.active, handoff[1].tolist(),
                                              self.last_command.tolist(), handoff[2]))
        if self._offset is not None:
            command = self._offset_command(t, command)
        applied = self.hardware.write(command)
        self.last_command = command
        period = Period(self.k, t, q, q_dot, reference, command, applied, step.signals, self.active)
        self.k += 1
        return period

    def hold_period(self) -> np.ndarray:
        """A period that went by without an update (a late realtime loop): the arm advances under the last
        command, as a real arm goes on while its driver is late; returns the effort applied."""
        n = len(self.hardware.joint_names)
        command = np.zeros(n) if self.last_command is None else self.last_command
        applied = self.hardware.write(command)
        self.k += 1
        return applied

    def _take_switch(self):
        """Hand the old controller's memory to the new one; (old name, last command, what was carried)."""
        old, new = self.active, self.requested
        self.requested = None
        if new == old or self.last_command is None:   # nothing to hand over before the first period
            self.active = new
            return None
        state = self.controllers[old].state()
        self.controllers[new].restore(state)
        carried = [key for key in state if key != "controller" and key in self._holds(self.controllers[new])]
        self.active = new
        return old, np.array(self.last_command), f"memory: {', '.join(carried) or 'none'}; offset"

    @staticmethod
    def _holds(controller) -> set:
        return set(controller.state())

    def _offset_command(self, t: float, command: np.ndarray) -> np.ndarray:
        t_s, offset = self._offset
        weight = math.exp(-(t - t_s) / self.blend_time)
        if weight < 1e-12:
            self._offset = None
            return command
        return command + weight * offset


def run_lockstep(loop: ControlLoop, steps: int, on_period: Callable[[Period], None] | None = None,
                 switch_at: dict | None = None) -> SimulationResult:
    """``steps`` periods back to back (no clock), every one recorded as :func:`simulate` records it.

    ``switch_at``: {k: controller name}, a switch requested before period k.
    """
    n = len(loop.hardware.joint_names)
    rows = {name: np.empty((steps, n)) for name in ("t", "q", "q_dot", "q_ref", "q_ref_dot", "effort", "commanded")}
    signals: dict[str, np.ndarray] = {}
    for k in range(steps):
        if switch_at and k in switch_at:
            loop.switch(switch_at[k])
        period = loop.update()
        for name, value in (("q", period.q), ("q_dot", period.q_dot), ("q_ref", period.reference[0]),
                            ("q_ref_dot", period.reference[1]), ("effort", period.applied),
                            ("commanded", period.command)):
            rows[name][k] = value
        for name, value in period.signals.items():
            signals.setdefault(name, np.full((steps, n), np.nan))[k] = value
        if on_period is not None:
            on_period(period)
    active = loop.controllers[loop.active]
    return SimulationResult(loop.hardware.joint_names, np.arange(steps) * _period_of(loop), rows["q"],
                            rows["q_dot"], rows["q_ref"], rows["q_ref_dot"], rows["effort"], rows["commanded"],
                            signals, getattr(active, "reaching_band", None))


def _period_of(loop: ControlLoop) -> float:
    integrator = getattr(loop.hardware, "integrator", None)
    return integrator.control_period if integrator is not None else float("nan")


def parse_switch_schedule(entries, period: float, steps: int | None = None) -> dict:
    """``["1.5=model_smc", ...]`` -> {period index: controller}; ValueError with the entry on a bad one: not
    TIME=CONTROLLER, at period 0 (the run starts with the scenario's ``controller``: give it there), two in one
    period (one would silently replace the other), or, given the run's ``steps``, at or after its end."""
    schedule, given = {}, {}
    for entry in entries:
        if not entry:
            continue
        at, sep, name = entry.partition("=")
        try:
            t = float(at)
        except ValueError:
            t = math.nan
        if not sep or not name.strip() or not math.isfinite(t) or t < 0:
            raise ValueError(f"switch {entry!r}: needs TIME=CONTROLLER with TIME >= 0 s (e.g. 1.5=model_smc)")
        k = int(round(t / period))
        if k == 0:
            raise ValueError(f"switch {entry!r}: at the run's start; the run starts with the scenario's controller: "
                             f"give it as controller (--set controller={name.strip()}), not as a switch")
        if steps is not None and k >= steps:
            raise ValueError(f"switch {entry!r}: at or after the run's end ({steps * period:g} s): a switch must "
                             f"fall inside the run")
        if k in schedule:
            raise ValueError(f"switches {given[k]!r} and {entry!r} fall in the same control period ({period:g} s): "
                             f"one at a time")
        schedule[k], given[k] = name.strip(), entry
    return schedule


class DeadlineSchedule:
    """Absolute deadlines t_0 + k Ts on the monotonic clock: :meth:`wait` sleeps to the next one and says
    how late it woke (s) and how many whole periods went by since the one before (1 normally; more after
    an overrun: the caller advances the arm under the held effort for the extra ones, as a real arm goes on
    while its driver is late, and the grid stays on wall time: no burst of catch-up periods)."""

    def __init__(self, period: float, start: float | None = None, clock=time.monotonic, sleep=time.sleep):
        if not period > 0:
            raise ValueError(f"period must be > 0, got {period}")
        self.period, self.clock, self.sleep = float(period), clock, sleep
        self.start = clock() if start is None else float(start)
        self.index = -1   # the last deadline waited for

    def deadline(self, index: int) -> float:
        return self.start + index * self.period

    def wait(self) -> tuple[float, int]:
        """Sleep to the next deadline not yet passed by more than a period; (lateness s, periods advanced)."""
        now = self.clock()
        target = self.index + 1
        behind = int((now - self.deadline(target)) / self.period)   # whole periods already missed
        if behind > 0:
            target += behind
        remaining = self.deadline(target) - now
        if remaining > 0:
            self.sleep(remaining)
        lateness = self.clock() - self.deadline(target)
        advanced = target - self.index
        self.index = target
        return max(lateness, 0.0), advanced


class LoopRunner:
    """One run of a :class:`ControlLoop` to period ``steps``: back to back (lockstep) or to the absolute
    deadlines of a :class:`DeadlineSchedule` from ``first_tick`` (realtime; monotonic s), the periods an
    overrun let go by held (:meth:`ControlLoop.hold_period`), switches of ``switch_at`` ({k: name}) requested
    before their period, each period handed over (``hand_over(period, wait)`` -> False when dropped; lockstep
    waits, realtime never does).

    Its bookkeeping is the loop's timing report (:meth:`report`): periods, updated (a command computed
    from that period's state: fresh), skipped (held after an overrun: not fresh), dropped (not handed over),
    the lateness of every tick (us; preallocated, never resized while another thread may read it), the
    worst tick and its deadline, and CPU marks at start and end.
    """

    def __init__(self, loop: ControlLoop, steps: int, period: float, realtime: bool,
                 first_tick: float | None = None, switch_at: dict | None = None):
        self.loop, self.steps, self.period, self.realtime = loop, int(steps), float(period), bool(realtime)
        self.first_tick = first_tick
        self.switch_at = dict(switch_at or {})
        self.lateness_us = np.full(self.steps, np.nan)
        self.late_count = 0
        self.worst = (0.0, None)   # (lateness s, its deadline in monotonic s)
        self.counts = {"periods": 0, "updated": 0, "skipped": 0, "dropped": 0}
        self.marks: dict[str, tuple[float, float, float]] = {}

    def run(self, hand_over: Callable, stop: Callable[[], bool], poll: Callable[[], None] | None = None) -> None:
        """Periods until ``steps`` or ``stop()``; ``poll()`` once per period before the update (commands from
        outside: switch, hold, resume). A FloatingPointError of a law ends the run (the caller reports it)."""
        loop, counts = self.loop, self.counts
        schedule = DeadlineSchedule(self.period, start=self.first_tick) if self.realtime else None
        self.mark("start")
        try:
            while loop.k < self.steps and not stop():
                if schedule is not None:
                    lateness, advanced = schedule.wait()
                    self.lateness_us[self.late_count] = lateness * 1e6
                    self.late_count += 1
                    if lateness > self.worst[0]:
                        self.worst = (lateness, schedule.deadline(schedule.index))
                    for _ in range(min(advanced - 1, self.steps - loop.k - 1)):   # periods gone by (overrun)
                        loop.hold_period()
                        counts["skipped"] += 1
                if poll is not None:
                    poll()
                if loop.k in self.switch_at:
                    loop.switch(self.switch_at[loop.k])
                period = loop.update()
                counts["updated"] += 1
                if not hand_over(period, schedule is None):
                    counts["dropped"] += 1
        finally:
            self.mark("end")
            counts["periods"] = loop.k

    def mark(self, event: str) -> None:
        self.marks[event] = (time.thread_time(), time.monotonic(), time.process_time())

    @property
    def finished(self) -> bool:
        return self.loop.k >= self.steps

    def report(self) -> dict:
        """Plain values (picklable): counts, ``lateness_us`` (an array, one value per tick), ``worst``, ``marks``."""
        return {"counts": dict(self.counts), "lateness_us": self.lateness_us[:self.late_count].copy(),
                "worst": self.worst, "marks": dict(self.marks), "finished": self.finished}
