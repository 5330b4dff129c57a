"""The control loop in a process of its own: no lock on the loop's path is shared with ROS, the GIL included.

Why a process and not a thread: in one Python process the loop thread and the thread that publishes share
the GIL, and rclpy holds it while ``rcl_publish`` runs. A publish that blocks inside DDS (a subscriber
being discovered: one period's publishing measured at 55 ms here) stalls the loop with it, and a
SCHED_FIFO loop thread that waits for the GIL held by a normal-priority thread the scheduler preempted is
a priority inversion (measured here, load 6 on 2 cores: 77 % fresh periods with SCHED_FIFO against 95 %
without). ros2_control's real-time thread shares nothing with its non-real-time side but realtime_tools'
try-locks; this module gives the Python loop the same: :class:`LoopProcess` starts a child process
(``python -m vsc_ros.runtime.loop_process``: a fresh interpreter that, unlike multiprocessing's ``spawn``, does
not re-import the caller's main script) that builds the loop from a picklable factory and runs it with
:class:`LoopRunner`
(absolute deadlines, its own SCHED_FIFO priority, CPU affinity and locked memory, as
controller_manager's ``thread_priority``, ``cpu_affinity``, ``lock_memory``), and hands every period to
the parent through :class:`PeriodRing`, a single-producer single-consumer ring in shared memory that
never blocks the writer (a full ring drops the period and counts it, as RealtimePublisher skips a
publish; lockstep alone waits for space, so nothing is lost).

Commands go to the child over a pipe (``switch``, ``hold``, ``resume``, ``stop``), each counted by the parent
in the ring's COMMANDS cell once sent: the child's once-per-period check is one read of that cell, and it
reads the pipe only when the count moved; events come back over the same pipe (``ready``, ``switch`` records, ``end``
with
the runner's report, ``error``): rare and small, so the child's writes never fill the pipe. The ring's
file is unlinked as soon as both sides mapped it: nothing is left in /dev/shm even if both are killed.
The child ends with its parent (PR_SET_PDEATHSIG) and ignores SIGINT (a Ctrl-C reaches the whole process
group; the parent stops the child in order).
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from copy import deepcopy
from multiprocessing.connection import Connection
from typing import Callable

import numpy as np

from vsc_ros.core.control_loop import LoopRunner, Period, SwitchRecord
from vsc_ros.runtime.process import end_with_parent, tight_timer_slack
from vsc_ros.runtime.scheduling import apply_scheduling

# header cells of the ring (int64): written by the child, except READ, COMMANDS (the parent's: how many
# commands it sent, so the child's once-per-period check is one memory read, not a poll of the pipe) and
# STOP (the parent's: set before a stop is sent, so a lockstep loop waiting for space in a full ring sees it)
WRITTEN, READ, DROPPED, UPDATED, SKIPPED, K, ACTIVE, HOLDING, COMMANDS, STOP = range(10)
_HEADER = 10
_SHM_DIR = "/dev/shm" if os.path.isdir("/dev/shm") else None


class PeriodRing:
    """Periods in a shared-memory ring: one row per period, [k, t, controller index, q, q_dot, q_d, q_d_dot,
    q_d_ddot, command, applied, signals], the signals flattened in the active controller's layout.

    One writer (the loop) and one reader (the publisher): the writer fills row ``written % capacity`` and
    then advances WRITTEN; the reader takes rows up to WRITTEN and then advances READ. Aligned int64
    stores are atomic and x86 keeps stores in order, so the reader never sees a row before its data.
    """

    def __init__(self, path: str, capacity: int, n_joints: int, signal_width: int, create: bool = False):
        self.capacity, self.n, self.signal_width = int(capacity), int(n_joints), int(signal_width)
        self.width = 3 + 7 * self.n + self.signal_width
        size = 8 * (_HEADER + self.capacity * self.width)
        if create:
            with open(path, "wb") as handle:
                handle.truncate(size)
        self._map = np.memmap(path, dtype=np.float64, mode="r+", shape=(size // 8,))
        # plain ndarray views: a slice of an np.memmap is a memmap too, and its bookkeeping made a period's
        # write cost 70 us here (the same write on ndarray views: under 10 us)
        flat = self._map.view(np.ndarray)
        self.header = flat[:_HEADER].view(np.int64)
        self.rows = flat[_HEADER:].reshape(self.capacity, self.width)

    # --- the writer (loop) ---------------------------------------------------------------------------
    def write(self, period: Period, controller_index: int, wait: bool = False) -> bool:
        """Put one period in; False (dropped, counted) when the ring is full and ``wait`` is False, or, waiting,
        once the reader set STOP (it takes no more: waiting on would hold the stop up until the run's end)."""
        header = self.header
        while header[WRITTEN] - header[READ] >= self.capacity:
            if not wait:
                header[DROPPED] += 1
                return False
            if header[STOP]:
                return False
            time.sleep(1e-3)
        row = self.rows[header[WRITTEN] % self.capacity]
        row[0], row[1], row[2] = period.k, period.t, controller_index
        q_d, q_d_dot, q_d_ddot = period.reference
        # one assignment of one concatenation: each slice assignment costs more than the copy itself
        values = np.concatenate((period.q, period.q_dot, q_d, q_d_dot, q_d_ddot, period.command, period.applied,
                                 *[np.ravel(v) for v in period.signals.values()]))
        if values.size > self.width - 3:
            raise ValueError(f"signals of {values.size - 7 * self.n} values do not fit the ring's "
                             f"{self.signal_width}")
        row[3:3 + values.size] = values
        header[WRITTEN] += 1
        return True

    # --- the reader (publisher) ----------------------------------------------------------------------
    def take(self, limit: int | None = None) -> np.ndarray:
        """Copies of the rows written and not yet taken (oldest first), at most ``limit``."""
        header = self.header
        read, written = int(header[READ]), int(header[WRITTEN])
        count = written - read if limit is None else min(limit, written - read)
        if count <= 0:
            return np.empty((0, self.width))
        indices = (np.arange(read, read + count)) % self.capacity
        rows = self.rows[indices].copy()
        header[READ] = read + count
        return rows

    def close(self) -> None:
        self._map._mmap.close()


def signal_layouts(loop) -> dict[str, list[tuple[str, int]]]:
    """Per loaded controller, the names and sizes of its signals, from one update of a copy of it on the
    arm's initial state (the loop and its controllers are left as they were)."""
    t, q, q_dot = loop.hardware.read()
    reference = loop.reference(t)
    layouts = {}
    for name, controller in loop.controllers.items():
        probe = deepcopy(controller)
        step = probe.update(np.array(q), np.array(q_dot), *reference)
        layouts[name] = [(key, int(np.size(value))) for key, value in step.signals.items()]
    return layouts


class RemoteHardware:
    """What the parent knows of the child's arm: its joint names."""

    def __init__(self, joint_names):
        self.joint_names = tuple(joint_names)


class LoopProcess:
    """A :class:`~vsc_ros.core.control_loop.ControlLoop` run in a child process; the parent's handle offers
    what a node needs of a loop (``k``, ``active``, ``switches``, ``holding``, ``switch``, ``hold_position``,
    ``resume``) and :meth:`take` for the periods.

    ``factory()`` builds the loop in the child (picklable: a module-level function or a ``functools.partial``
    of one); ``steps``, ``period``, ``realtime`` and ``switch_at`` as :class:`LoopRunner`; ``initial``:
    the controller active from the first period; ``scheduling``: ``thread_priority`` (SCHED_FIFO, 0: none),
    ``cpu_affinity`` (-1: any), ``lock_memory``, applied in the child; ``capacity``: ring rows.
    Construction waits until the child built the loop (``start_timeout`` s): an error building it is
    raised here as RuntimeError with the child's message.
    """

    def __init__(self, factory: Callable, steps: int, period: float, realtime: bool, initial: str | None = None,
                 switch_at: dict | None = None, scheduling: dict | None = None, capacity: int = 2000,
                 start_timeout: float = 60.0):
        self.steps, self.period, self.realtime = int(steps), float(period), bool(realtime)
        ours, theirs = socket.socketpair()
        config = {"steps": self.steps, "period": self.period, "realtime": self.realtime, "initial": initial,
                  "switch_at": dict(switch_at or {}), "scheduling": dict(scheduling or {})}
        self.process = subprocess.Popen([sys.executable, "-m", "vsc_ros.runtime.loop_process", str(theirs.fileno())],
                                        pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL)
        theirs.close()
        self._conn = Connection(ours.detach())
        self._conn.send((factory, config))
        self.switches: list[SwitchRecord] = []
        self.scheduling: dict = {}
        self.warnings: list[str] = []
        self.result: dict | None = None
        self.error: str | None = None
        self.ended = False                # its end message came (a stop before the start reports None)
        self._eof = False                 # the child's end of the pipe closed (it exited, or was killed)
        self._poll_lock = threading.Lock()   # the publisher thread and the node's main thread both poll
        self._send_lock = threading.Lock()   # a command and its count go together
        self.ring = None
        info = self._expect("ready", start_timeout)
        self.controller_names = list(info["controllers"])
        self.layouts = {name: list(layout) for name, layout in info["layouts"].items()}
        self.hardware = RemoteHardware(info["joint_names"])
        self.joint_names = self.hardware.joint_names
        self._initial_active = info["active"]
        width = max((sum(size for _, size in layout) for layout in self.layouts.values()), default=0)
        handle, path = tempfile.mkstemp(prefix="vsc_ros_loop-", dir=_SHM_DIR)
        os.close(handle)
        try:
            self.ring = PeriodRing(path, capacity, len(self.joint_names), width, create=True)
            self._conn.send(("ring", path, capacity, len(self.joint_names), width))
            self._expect("attached", start_timeout)
        finally:
            os.unlink(path)   # both sides have it mapped: nothing stays behind, whatever happens next

    # --- commands ------------------------------------------------------------------------------------
    def start(self, first_tick: float) -> None:
        """Run the loop; realtime: its first period at ``first_tick`` (monotonic s, the same clock in both
        processes)."""
        self._conn.send(("start", float(first_tick)))

    def switch(self, name: str) -> None:
        if name not in self.controller_names:
            raise ValueError(f"controller {name!r} is not loaded (loaded: {', '.join(self.controller_names)})")
        self._send(("switch", name))

    def hold_position(self) -> None:
        self._send(("hold",))

    def resume(self) -> None:
        self._send(("resume",))

    def stop_loop(self) -> None:
        """Ask the loop to end at its next period (its end report follows; :meth:`poll` reads it)."""
        if self.ring is not None:
            self.ring.header[STOP] = 1
        self._send(("stop",))

    def stop(self, timeout: float = 10.0) -> None:
        """Stop the loop (if it runs), wait for its report, end the child."""
        if self.alive:
            self.stop_loop()
            end = time.monotonic() + timeout
            while self.result is None and self.error is None and time.monotonic() < end and self.alive:
                self.poll(0.05)
            try:
                self.process.wait(timeout=max(0.1, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        if self.alive:
            self.process.kill()
            self.process.wait(timeout=5.0)
        self.poll(0.0)

    @property
    def alive(self) -> bool:
        return self.process.poll() is None

    def _send(self, message) -> None:
        """A command: sent whole, then counted in the ring's COMMANDS cell, which the child reads each period."""
        with self._send_lock:
            try:
                self._conn.send(message)
            except (BrokenPipeError, OSError):
                return   # the child is gone: its end (or error) was or will be read by poll
            if self.ring is not None:
                self.ring.header[COMMANDS] += 1

    # --- state ---------------------------------------------------------------------------------------
    @property
    def k(self) -> int:
        return int(self.ring.header[K])

    @property
    def active(self) -> str:
        index = int(self.ring.header[ACTIVE])
        return self.controller_names[index] if index >= 0 else self._initial_active

    @property
    def holding(self) -> bool:
        return bool(self.ring.header[HOLDING])

    @property
    def done(self) -> bool:
        """The loop ended: its end report (or an error) was read, or the child is gone. Every period it wrote
        before is in the ring by then."""
        return self.ended or self.result is not None or self.error is not None or self._eof

    def death(self) -> dict | None:
        """The child's end when it died without its end report (killed, or exited on its own): ``pid`` and
        ``signal`` (its name) or ``exit_code``; None while it runs or after a report (or an error) came."""
        if not self._eof or self.ended or self.error is not None:
            return None
        try:
            code = self.process.wait(timeout=1.0)
        except subprocess.TimeoutExpired:
            code = None   # its pipe closed, the process lingers: still no report, so it is dead to us
        out = {"pid": self.process.pid}
        if code is not None and code < 0:
            try:
                out["signal"] = signal.Signals(-code).name
            except ValueError:
                out["signal"] = f"signal {-code}"
        else:
            out["exit_code"] = code
        return out

    def counts(self) -> dict:
        header = self.ring.header
        return {"periods": int(header[K]), "updated": int(header[UPDATED]), "skipped": int(header[SKIPPED]),
                "dropped": int(header[DROPPED])}

    def poll(self, timeout: float = 0.0) -> None:
        """Read the child's events (switch records, the end report, an error), waiting up to ``timeout`` s
        for the first."""
        if not self._poll_lock.acquire(timeout=max(timeout, 0.0) + 0.05):
            return
        try:
            while not self._eof and self._conn.poll(timeout):
                timeout = 0.0
                kind, *payload = self._conn.recv()
                if kind == "switch":
                    self.switches.append(SwitchRecord(**payload[0]))
                elif kind == "end":
                    self.result, self.ended = payload[0], True
                elif kind == "error":
                    self.error = payload[0]
                elif kind == "scheduling":
                    self.scheduling, warnings = payload
                    self.warnings.extend(warnings)
        except (EOFError, OSError):
            self._eof = True
        finally:
            self._poll_lock.release()

    def take(self) -> list[Period]:
        """The periods the loop wrote since the last call, as :class:`Period` (signals by the layout of the
        controller that computed them)."""
        rows = self.ring.take()
        n = self.ring.n
        periods = []
        for row in rows:
            name = self.controller_names[int(row[2])]
            parts = [row[3 + i * n:3 + (i + 1) * n] for i in range(7)]
            signals, offset = {}, 3 + 7 * n
            for key, size in self.layouts[name]:
                signals[key] = row[offset:offset + size]
                offset += size
            periods.append(Period(int(row[0]), float(row[1]), parts[0], parts[1], (parts[2], parts[3], parts[4]),
                                  parts[5], parts[6], signals, name))
        return periods

    def _expect(self, kind: str, timeout: float):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if not self._conn.poll(min(0.1, max(0.0, end - time.monotonic()))):
                if not self.alive and not self._conn.poll(0):
                    break
                continue
            try:
                got, *payload = self._conn.recv()
            except EOFError:
                break
            if got == "error":
                self.process.wait(timeout=5.0)
                raise RuntimeError(payload[0])
            if got == kind:
                return payload[0] if payload else None
        self.process.kill()
        raise RuntimeError(f"the control-loop process did not answer {kind!r} within {timeout:g} s "
                           f"(exit code {self.process.poll()})")


def _apply_command(loop, command) -> None:
    if command[0] == "switch":
        loop.switch(command[1])
    elif command[0] == "hold":
        loop.hold_position()
    elif command[0] == "resume":
        loop.resume()


def _child_main(conn) -> None:
    """The loop process: build, announce, map the ring, wait for start, run, report."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    end_with_parent(signal.SIGKILL)
    tight_timer_slack()
    try:
        factory, config = conn.recv()
        loop = factory()
        if config["initial"] and config["initial"] != loop.active:
            loop.switch(config["initial"])
            loop.active, loop.requested = config["initial"], None   # before the first period: nothing to hand over
        names = list(loop.controllers)
        conn.send(("ready", {"controllers": names, "layouts": signal_layouts(loop), "active": loop.active,
                             "joint_names": list(loop.joint_names)}))
        kind, path, capacity, n_joints, width = conn.recv()
        ring = PeriodRing(path, capacity, n_joints, width)
        ring.header[ACTIVE] = names.index(loop.active)
        conn.send(("attached",))
        received = 0   # commands taken (the parent counts those it sent in COMMANDS)
        while True:   # commands before the start apply to the first period; a stop ends the process
            message = conn.recv()
            if message[0] == "start":
                break
            received += 1
            if message[0] == "stop":
                conn.send(("end", None))
                return
            _apply_command(loop, message)
        first_tick = message[1]
        ring.header[HOLDING] = int(loop.holding)
    except (EOFError, BrokenPipeError, ConnectionResetError):
        return   # the parent is gone (or gave up on us): nothing to report to
    except Exception as error:   # noqa: BLE001 - the parent gets the reason, in one line
        try:
            conn.send(("error", f"{type(error).__name__}: {error}"))
        except OSError:
            pass
        return
    # realtime only: a lockstep loop waits on its reader, and at SCHED_FIFO its waiting would preempt the
    # very processes it waits for
    applied, warnings = apply_scheduling(config["scheduling"] if config["realtime"] else {})
    conn.send(("scheduling", applied, warnings))
    import gc

    gc.freeze()   # what start-up made stays: shorter collector pauses in the loop
    runner = LoopRunner(loop, config["steps"], config["period"], config["realtime"], first_tick=first_tick,
                        switch_at=config["switch_at"])
    state = {"stop": False, "switches_sent": 0, "received": received}
    header = ring.header

    def poll():
        if header[COMMANDS] == state["received"]:   # the common case: one read of shared memory
            return
        while state["received"] < header[COMMANDS]:   # each was sent whole before it was counted
            command = conn.recv()
            state["received"] += 1
            if command[0] == "stop":
                state["stop"] = True
            else:
                _apply_command(loop, command)
        header[HOLDING] = int(loop.holding)

    def hand_over(period, wait):
        header[ACTIVE] = names.index(loop.active)
        written = ring.write(period, names.index(period.controller), wait=wait)
        header[K], header[UPDATED], header[SKIPPED] = loop.k, runner.counts["updated"], runner.counts["skipped"]
        if len(loop.switches) > state["switches_sent"]:
            for record in loop.switches[state["switches_sent"]:]:
                conn.send(("switch", record.__dict__.copy()))
            state["switches_sent"] = len(loop.switches)
        return written

    try:
        runner.run(hand_over, stop=lambda: state["stop"] or bool(header[STOP]), poll=poll)
    except FloatingPointError as error:
        conn.send(("error", str(error)))
    header[K] = loop.k
    report = runner.report()
    report["counts"]["dropped"] = int(header[DROPPED])
    conn.send(("end", report))   # the parent keeps the ring mapped and reads it to its end


if __name__ == "__main__":
    _child_main(Connection(int(sys.argv[1])))
