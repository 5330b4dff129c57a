"""What happens to the node processes of a run while it runs: deaths, stalls, restarts (``vsc-ros run``).

:class:`Supervisor` is polled by the bring-up (every ``graph.CpuMeter.POLL_S``, 50 ms) and records a
:class:`Fault` for

* a node process that ended before the run did (``event`` ``killed`` with the signal, or ``exited``
  with its status): with ``respawn`` a controller or the trajectory node is started again with the
  same command (as launch's ``respawn``); its ``restarted_after_s`` is the time from the death until
  the new process published again (its first effort command or reference chunk, the
  ``VSC_ROS_ACTIVE`` line of its output), at most ``max_restarts`` times. With a hot standby (``pair``) a
  controller's death that is not restarted does not end the run while the other controller of the pair
  lives (``covered``: the other one takes over). Any other death ends the run;
* a node process stopped (``SIGSTOP``, state ``T`` in ``/proc/<pid>/stat``): ``event`` ``stopped``,
  ``resumed_after_s`` once it runs again.

``t_s`` is the time of the event in the run: seconds since the plant's loop started (both sides read
CLOCK_MONOTONIC; negative before the loop started), known to one poll period.
"""
from __future__ import annotations

import signal
import time
from dataclasses import dataclass, field

import psutil


@dataclass
class Fault:
    node: str
    event: str                        # killed | exited | stopped
    t_s: float
    restarted_after_s: float | None = None
    signal: str | None = None         # killed: the signal's name
    status: int | None = None         # exited: the exit status
    resumed_after_s: float | None = None   # stopped: how long it was stopped
    restarted: bool = False
    covered: bool = False             # a controller of a hot-standby pair whose other controller lives on
    at_monotonic: float = field(default=0.0, repr=False)

    def to_dict(self) -> dict:
        out = {"node": self.node, "event": self.event, "t_s": round(self.t_s, 3),
               "restarted_after_s": None if self.restarted_after_s is None else round(self.restarted_after_s, 3),
               "restarted": self.restarted, **({"covered": True} if self.covered else {})}
        for key in ("signal", "status", "resumed_after_s"):
            value = getattr(self, key)
            if value is not None:
                out[key] = round(value, 3) if isinstance(value, float) else value
        return out

    def describe(self) -> str:
        what = {"killed": f"was killed ({self.signal})", "exited": f"exited with status {self.status}",
                "stopped": f"was stopped ({self.signal or 'SIGSTOP'})"}[self.event]
        text = f"{self.node} {what} at t = {self.t_s:.3f} s"
        if self.event == "stopped":
            text += (f", resumed after {self.resumed_after_s:.3f} s" if self.resumed_after_s is not None
                     else ", still stopped at the end")
        elif self.restarted and self.covered:   # it comes back passive: timed by its first role line
            text += (f", restarted, following as the pair's standby after {self.restarted_after_s:.3f} s"
                     if self.restarted_after_s is not None else ", restarted, but never followed the state again")
        elif self.restarted:
            text += (f", restarted, publishing again after {self.restarted_after_s:.3f} s"
                     if self.restarted_after_s is not None else ", restarted, but never published again")
        elif self.covered:
            text += ", not restarted; the other controller of the pair commands"
        return text


def process_state(pid: int) -> str | None:
    """The state letter of a live process (R, S, D, T stopped, t traced, Z zombie), ``None`` if gone."""
    try:
        status = psutil.Process(pid).status()
    except psutil.Error:
        return None
    return _STATE_LETTER.get(status, "?")


#: psutil's status names -> the kernel's state letters (``/proc/<pid>/stat``)
_STATE_LETTER = {psutil.STATUS_RUNNING: "R", psutil.STATUS_SLEEPING: "S", psutil.STATUS_DISK_SLEEP: "D",
                 psutil.STATUS_STOPPED: "T", psutil.STATUS_TRACING_STOP: "t", psutil.STATUS_ZOMBIE: "Z",
                 psutil.STATUS_DEAD: "X", psutil.STATUS_IDLE: "I", psutil.STATUS_PARKED: "P"}


class Supervisor:
    """Fault bookkeeping of one run's processes (see the module docstring).

    :param graph: the bring-up's ``Graph`` (``processes``, ``driver``, ``loop_marks()``, ``restart(name)``,
        ``active_since(name)``).
    :param respawnable: nodes that ``respawn`` restarts.
    """

    def __init__(self, graph, respawn: bool, respawnable=(), max_restarts: int = 3, pair=()):
        self.graph = graph
        self.pair = set(pair)
        self.respawn = respawn
        self.respawnable = set(respawnable)
        self.max_restarts = max_restarts
        self.restarts: dict[str, int] = {}
        self.faults: list[Fault] = []
        self._stopped: dict[str, Fault] = {}
        self._awaiting: dict[str, Fault] = {}   # restarted, not publishing yet
        self._started = time.monotonic()

    def t_s(self, now: float) -> float:
        start = self.graph.loop_marks().get("start")
        return now - (start[1] if start else self._started)

    def poll(self, restart: bool = True) -> Fault | None:
        """Record what changed; restart what may be; the fault that ends the run, if one does."""
        now = time.monotonic()
        fatal = None
        for name, process in list(self.graph.processes.items()):
            if name == self.graph.driver:
                continue
            code = process.poll()
            if code is None:
                self._watch_running(name, process.pid, now)
                continue
            self._stopped.pop(name, None)    # killed while stopped: the death is the news
            self._awaiting.pop(name, None)
            fault = Fault(name, "killed" if code < 0 else "exited", self.t_s(now), at_monotonic=now,
                          signal=_signal_name(-code) if code < 0 else None, status=code if code >= 0 else None)
            self.faults.append(fault)
            fault.covered = name in self.pair and any(
                other in self.graph.processes and self.graph.processes[other].poll() is None
                for other in self.pair - {name})
            if (restart and self.respawn and name in self.respawnable
                    and self.restarts.get(name, 0) < self.max_restarts):
                self.restarts[name] = self.restarts.get(name, 0) + 1
                self.graph.restart(name)
                fault.restarted = True
                self._awaiting[name] = fault
            else:
                if not fault.covered and fatal is None:
                    fatal = fault
                del self.graph.processes[name]   # gone: never stopped or counted again
                self.graph.dead[name] = process
        return fatal

    def driver_fault(self) -> Fault | None:
        """The plant (or container) that ended by a signal, as a fault."""
        process = self.graph.processes[self.graph.driver]
        code = process.returncode
        if code is None or code >= 0:
            return None
        now = time.monotonic()
        fault = Fault(self.graph.driver, "killed", self.t_s(now), signal=_signal_name(-code), at_monotonic=now)
        self.faults.append(fault)
        return fault

    def _watch_running(self, name: str, pid: int, now: float) -> None:
        state = process_state(pid)
        if state in ("T", "t"):
            if name not in self._stopped:
                fault = Fault(name, "stopped", self.t_s(now), signal="SIGSTOP", at_monotonic=now)
                self._stopped[name] = fault
                self.faults.append(fault)
        elif name in self._stopped:
            fault = self._stopped.pop(name)
            fault.resumed_after_s = now - fault.at_monotonic
        waiting = self._awaiting.get(name)
        if waiting is not None:
            active = self.graph.active_since(name)
            if active is not None:
                waiting.restarted_after_s = max(0.0, active - waiting.at_monotonic)
                del self._awaiting[name]


def _signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


def consequences(reports: dict) -> list[str]:
    """What the nodes' shutdown reports say the graph did about faults (zero effort, stale handling)."""
    from vsc_ros.ros import interface as topics

    lines = []
    plant = reports.get(topics.PLANT_NODE, {})
    zeroed = (plant.get("zero_effort_samples") or 0) - (plant.get("zero_effort_before_first_command") or 0)
    if zeroed:
        lines.append(f"{topics.PLANT_NODE} applied zero effort on {zeroed} samples (no command within its "
                     f"command timeout)")
    brakes = plant.get("brakes") or {}
    if brakes.get("engaged"):
        held = ", ".join(f"{e['engaged_at_s']:.3f}-" + (f"{e['released_at_s']:.3f} s" if e.get("released_at_s")
                                                         is not None else "end")
                         for e in brakes["events"])
        torque = ", ".join(f"{t:.1f}" for t in brakes["max_brake_torque_nm"])
        lines.append(f"{topics.PLANT_NODE} braked the joints {brakes['engaged']} time(s) ({held}; "
                     f"{brakes['braked_samples']} periods, brake torque up to [{torque}] N m)")
    primaries = list(topics.CONTROLLER_EXECUTABLES)
    for node in primaries + [topics.standby_name(name) for name in primaries]:
        report = reports.get(node)
        if not report:
            continue
        action = report.get("stale_action", "zero")
        uncovered = sum((report.get("reference_not_covering") or {}).values())
        if uncovered:
            lines.append(f"{node}: {uncovered} states without a reference, given the stale action ({action})")
        stale = report.get("stale_events_recovered") or 0
        if stale:
            lines.append(f"{node}: state went stale {stale} time(s), {action} effort until it came back")
    return lines


def fault_summary(faults, reports: dict) -> list[str]:
    """One line per fault, then the consequences, for ``vsc-ros run``'s summary (nothing without a fault:
    the zero effort before the first command and the like are no news)."""
    return [fault.describe() for fault in faults] + consequences(reports) if faults else []


def fault_message(fatal: Fault, faults, reports: dict, bag) -> str:
    """The one-line error of a run that a fault ended."""
    parts = [fatal.describe() + " (not restarted)" if fatal.event != "stopped" else fatal.describe()]
    parts += [fault.describe() for fault in faults if fault is not fatal]
    parts += consequences(reports)
    parts.append("the run was stopped")
    if bag is not None:
        parts.append(bag_state(bag))
    return "; ".join(parts)


def bag_state(bag) -> str:
    """Whether the run's bag was closed (or ``no bag``), in a few words for a run's error line."""
    from vsc_ros.bag.reader import BagError, open_bag

    if bag is None:
        return "no bag"
    try:
        closed = open_bag(bag).closed
    except BagError as error:
        return f"bag {bag} unreadable: {error}"
    return f"bag closed: {bag}" if closed else f"bag NOT closed: `vsc-ros bag recover {bag}` makes it whole"


def ended_early(reports: dict) -> str | None:
    """The line of a node whose loop died mid-run (``vsc_manager``'s ``loop_death``), or None."""
    for report in reports.values():
        death = report.get("loop_death")
        if death:
            return death.get("line") or f"{report.get('node')}: its control loop died mid-run"
    return None
