"""Real-time scheduling, applied in one place: ros2_control controller_manager's ``thread_priority``
(SCHED_FIFO 1-99; 0: normal scheduling; -1: this role's default, :data:`DEFAULT_THREAD_PRIORITY`),
``cpu_affinity`` (-1: any CPU) and ``lock_memory`` (mlockall); and ``cpu_dma_latency`` (the idle CPUs' wake-up
latency a loop node holds while it runs, -1: the machine's own).

Realtime runs only: a lockstep loop waits on its readers, and at SCHED_FIFO its waiting would preempt the very
processes it waits for. The priority goes to the thread that runs the loop alone (the caller of
:func:`apply_scheduling`), with ``SCHED_RESET_ON_FORK``: a thread it starts later (rclpy's, the middleware's)
runs at normal priority, as those started before it do. The plant and the controller nodes
(:func:`vsc_ros.ros.runtime.node_scheduling`), the manager's loop (its process, or its thread), the recorder's
taking thread and the benches all call :func:`apply_scheduling`; ``vsc-ros run`` and ``ros2 launch`` ask
:func:`fifo_refusal` once before starting the nodes, so that a machine that refuses SCHED_FIFO gets one warning.
"""
from __future__ import annotations

import ctypes
import os
import re
import resource
import struct
import threading
import time
from typing import Iterable, Mapping

from vsc_ros.runtime.process import LIBC

#: the options, by controller_manager's names, and the idle CPUs' wake-up latency a loop node holds (cyclictest's)
SCHEDULING_OPTIONS = ("thread_priority", "cpu_affinity", "lock_memory", "cpu_dma_latency")
#: Linux PM QoS: while a process keeps this file open with a value written, no CPU enters an idle state slower to
#: wake from than that many microseconds; the kernel drops the request when the file is closed (the process ends)
CPU_DMA_LATENCY = "/dev/cpu_dma_latency"
#: ``thread_priority`` -1: the role's default below (realtime runs); 0: normal scheduling
AUTO_PRIORITY = -1
#: SCHED_FIFO priority of each role's loop thread in a realtime run, unless set: the plant above the controller
#: (its tick is the run's clock, the controller answers the state the tick published, so on a shared core the
#: tick must preempt a late answer, not wait behind it); the controller at controller_manager's 50; the
#: manager's loop (plant and controller in one) at 50 too; the recorder's taking thread below both loop nodes
#: (above every normal-priority process, so busy neighbours cannot starve it, below the loop so it never delays
#: a period). Measured beside two busy loops: docs/measurements/2026-12-24-scheduling.md.
DEFAULT_THREAD_PRIORITY = {"plant": 60, "controller": 50, "manager": 50, "recorder": 10}
#: the CPUs this process may run on, as it started (a composed node pinning it first does not narrow the check)
START_AFFINITY = tuple(sorted(os.sched_getaffinity(0)))


def default_cpu_affinity(cpus: Iterable[int] = START_AFFINITY) -> dict[str, int]:
    """role -> the CPU a realtime run of separate processes (``vsc-ros run``, ``ros2 launch``) pins that loop
    node's threads to unless told otherwise (``cpu_affinity``): the plant and the controller each on a CPU of its
    own, the last two of ``cpus`` (those this process may use); none with fewer than two. Why: unpinned, the two
    loop threads moved between the cores beside busy work and found their caches cold; measured beside two busy
    loops on 2 cores, 10 interleaved pairs of 8 s runs: pinned 99.62-99.91 % fresh (10 of 10 at >= 99.5 %), unpinned
    99.05-99.94 % (8 of 10), fewer overruns in 6 (docs/measurements/2026-12-25-misses.md, "Each loop node on a CPU
    of its own"). Not for a hot-standby pair (two controllers; not measured) nor a composed process (one thread)."""
    cpus = sorted(cpus)
    return {"plant": cpus[-2], "controller": cpus[-1]} if len(cpus) >= 2 else {}
_MCL_CURRENT_FUTURE = 3
_CAP_SYS_NICE = 23
#: how to grant SCHED_FIFO, in the warning
GRANT = ("grant it with `@realtime - rtprio 98` and `@realtime - memlock unlimited` in "
         "/etc/security/limits.d/99-realtime.conf (a user of group realtime, new login), or CAP_SYS_NICE "
         "(`sudo setcap cap_sys_nice,cap_ipc_lock+ep $(readlink -f $(which python3))`, or a container's "
         "--cap-add SYS_NICE)")


#: the middleware's threads that deliver a node's messages (thread names, /proc/<pid>/task/<tid>/comm): Fast DDS's
#: receive threads (``dds.udp.<port>``, ``dds.shm.<port>``; 2.13 and later), Cyclone DDS's (``recvUC``,
#: ``recvMC``, ``recv``) and its user delivery queue (``dq.user``). They wake the loop's thread (the executor's
#: events come from their listeners), so they are on the loop's path: at normal scheduling beside busy processes
#: a state waited up to a scheduler slice (ms) before the controller saw it. Their event, discovery, watchdog
#: and asynchronous-writer threads are not, and stay at normal scheduling.
DELIVERY_THREADS = re.compile(r"^(dds\.(udp|shm)\.\d+|recvUC|recvMC|recv|dq\.user)$")


def _wait_until_every_thread_ran(pid: int | str, timeout_s: float = 0.5) -> None:
    """Wait (``timeout_s`` at most) until every thread of ``pid`` has been switched out once (``/proc`` status's
    context switches). Why: Fast DDS's threads name themselves once they first run, so a thread just created,
    still waiting for a CPU on a loaded machine, shows the process's name and was missed (a fresh-clone
    rehearsal found the plant's ``dds.udp.<port>`` at normal scheduling in its loop)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            tids = os.listdir(f"/proc/{pid}/task")
        except OSError:
            return
        waiting = False
        for tid in tids:
            try:
                with open(f"/proc/{pid}/task/{tid}/status") as status:
                    switches = sum(int(line.split()[1]) for line in status if "ctxt_switches" in line)
            except (OSError, ValueError, IndexError):   # the thread ended meanwhile
                continue
            waiting = waiting or switches == 0
        if not waiting:
            return
        time.sleep(0.002)


def delivery_threads(pid: int | str = "self") -> list[int]:
    """The thread ids of process ``pid`` that :data:`DELIVERY_THREADS` names (none where /proc is missing), once
    every thread has run (:func:`_wait_until_every_thread_ran`)."""
    _wait_until_every_thread_ran(pid)
    found = []
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return found
    for tid in tids:
        try:
            with open(f"/proc/{pid}/task/{tid}/comm") as comm:
                if DELIVERY_THREADS.match(comm.read().strip()):
                    found.append(int(tid))
        except OSError:   # the thread ended meanwhile
            pass
    return sorted(found)


def check_cpu_affinity(cpu: int) -> None:
    """ValueError for a ``cpu_affinity`` this process may not run on (-1, any CPU, is always fine)."""
    if cpu >= 0 and cpu not in START_AFFINITY:
        raise ValueError(f"cpu_affinity {cpu} is not a CPU this process may run on "
                         f"(allowed: {', '.join(map(str, START_AFFINITY))}; -1 for any)")


def resolve_priority(value: int, role: str, realtime: bool = True) -> int:
    """The SCHED_FIFO priority ``thread_priority`` ``value`` means for ``role``: -1 its
    :data:`DEFAULT_THREAD_PRIORITY` (0 for a role without one), 0 none, 1-99 itself; always 0 in lockstep."""
    if not realtime:
        return 0
    value = int(value)
    return DEFAULT_THREAD_PRIORITY.get(role, 0) if value == AUTO_PRIORITY else value


def has_cap_sys_nice() -> bool:
    """Whether this process's effective capabilities hold CAP_SYS_NICE (Linux /proc; False elsewhere)."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("CapEff:"):
                    return bool(int(line.split()[1], 16) >> _CAP_SYS_NICE & 1)
    except OSError:
        pass
    return False


def what_is_missing() -> str:
    """Why this process may not take SCHED_FIFO, in words: the capability and the rtprio limit it lacks."""
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    missing = [] if has_cap_sys_nice() else ["no CAP_SYS_NICE"]
    if soft != resource.RLIM_INFINITY and soft < 99:
        missing.append(f"RLIMIT_RTPRIO {soft}")
    return " and ".join(missing) or "refused by the kernel"


def refusal_line(priority: int, error: OSError) -> str:
    """The one warning line for a refused SCHED_FIFO ``priority``: what is missing, how to grant it."""
    return (f"SCHED_FIFO {priority} refused ({os.strerror(error.errno or 1)}: {what_is_missing()}): the loop runs "
            f"at normal priority; {GRANT}")


def fifo_refusal(priority: int = max(DEFAULT_THREAD_PRIORITY.values())) -> str | None:
    """None if this process may put a thread at SCHED_FIFO ``priority``, else :func:`refusal_line` (probed in a
    thread of its own that ends at once: nothing here changes)."""
    outcome: list = []

    def probe() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            outcome.append(None)
        except OSError as error:
            outcome.append(refusal_line(priority, error))

    thread = threading.Thread(target=probe, name="fifo probe")
    thread.start()
    thread.join()
    return outcome[0] if outcome else "SCHED_FIFO probe failed"


def apply_scheduling(options: Mapping, threads: Iterable[int] = (0,)) -> tuple[dict, list[str]]:
    """``options`` (:data:`SCHEDULING_OPTIONS`, ``thread_priority`` already resolved: :func:`resolve_priority`;
    missing ones: as the process is) for ``threads`` (thread ids; 0: the calling thread, the loop's). The
    priority carries ``SCHED_RESET_ON_FORK``: threads those start later run at normal scheduling. ``lock_memory``
    is the whole process's. What the kernel refuses (no permission, a CPU not allowed) is a warning (one line
    each; SCHED_FIFO's: :func:`refusal_line`) and the rest is applied: returns what was applied (every option, as
    a shutdown report states it) and the warnings."""
    applied, warnings = {"thread_priority": 0, "cpu_affinity": -1, "lock_memory": False, "cpu_dma_latency": -1}, []
    threads = list(threads)
    cpu = int(options.get("cpu_affinity", -1))
    if cpu >= 0:
        try:
            for tid in threads:
                os.sched_setaffinity(tid, {cpu})
            applied["cpu_affinity"] = cpu
        except OSError as error:
            warnings.append(f"cpu_affinity {cpu} not applied: {error}")
    priority = int(options.get("thread_priority", 0))
    if priority > 0:
        try:
            for tid in threads:
                os.sched_setscheduler(tid, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(priority))
            applied["thread_priority"] = priority
        except OSError as error:
            warnings.append(refusal_line(priority, error))
    latency = int(options.get("cpu_dma_latency", -1))
    if latency >= 0:
        refusal = hold_cpu_dma_latency(latency)
        if refusal is None:
            applied["cpu_dma_latency"] = latency
        else:
            warnings.append(refusal)
    if options.get("lock_memory"):
        if LIBC.mlockall(_MCL_CURRENT_FUTURE) != 0:
            warnings.append(f"lock_memory not applied: mlockall: {os.strerror(ctypes.get_errno())} (RLIMIT_MEMLOCK "
                            f"{resource.getrlimit(resource.RLIMIT_MEMLOCK)[0]} B, no CAP_IPC_LOCK?)")
        else:
            applied["lock_memory"] = True
    return applied, warnings


_held_latency: list[int] = []   # the open CPU_DMA_LATENCY file, for the process's life


def hold_cpu_dma_latency(microseconds: int) -> str | None:
    """Ask that no CPU take longer than ``microseconds`` to wake from idle, for the rest of this process's life (Linux
    PM QoS, :data:`CPU_DMA_LATENCY`, as cyclictest holds it); None, or the one warning line when refused. Once per
    process (a composed one: the first node's). Why: on a virtual machine an idle CPU halts, and waking it for the
    next state or command costs the period; measured quiet here, 4 interleaved pairs of 8 s realtime runs: 99.39-99.65
    % fresh periods with 0 held against 94.94-99.02 % without (docs/measurements/2026-12-25-misses.md, "Idle CPUs
    that halt"). The price: idle CPUs poll (power) while a realtime run is up."""
    if _held_latency:
        return None
    try:
        descriptor = os.open(CPU_DMA_LATENCY, os.O_WRONLY | os.O_CLOEXEC)
    except OSError as error:
        return (f"cpu_dma_latency {microseconds} us not held ({CPU_DMA_LATENCY}: {os.strerror(error.errno or 1)}; "
                f"root's by default): idle CPUs may halt between periods; run as root or let the realtime group "
                f"write it (a udev rule: KERNEL==\"cpu_dma_latency\", GROUP=\"realtime\", MODE=\"0660\")")
    os.write(descriptor, struct.pack("i", microseconds))
    _held_latency.append(descriptor)
    return None


def thread_policies(pid: int) -> dict[int, tuple[int, int]]:
    """tid -> (policy without SCHED_RESET_ON_FORK, priority) of every thread of process ``pid``, from the kernel."""
    policies = {}
    for tid in (int(name) for name in os.listdir(f"/proc/{pid}/task")):
        try:
            policy = os.sched_getscheduler(tid) & ~os.SCHED_RESET_ON_FORK
            policies[tid] = (policy, os.sched_getparam(tid).sched_priority)
        except OSError:   # the thread ended meanwhile
            pass
    return policies
