"""Real-time scheduling, applied in one place: ros2_control controller_manager's ``thread_priority``
(SCHED_FIFO 1-99; 0: normal scheduling), ``cpu_affinity`` (-1: any CPU) and ``lock_memory`` (mlockall).

The nodes (plant, controller: every thread of their process, :func:`vsc_ros.ros.runtime.node_scheduling`), the
manager's loop (its process, or its thread) and the benches all call :func:`apply_scheduling`.
"""
from __future__ import annotations

import ctypes
import os
from typing import Iterable, Mapping

from vsc_ros.runtime.process import LIBC

#: the options, by controller_manager's names
SCHEDULING_OPTIONS = ("thread_priority", "cpu_affinity", "lock_memory")
#: the CPUs this process may run on, as it started (a composed node pinning it first does not narrow the check)
START_AFFINITY = tuple(sorted(os.sched_getaffinity(0)))
_MCL_CURRENT_FUTURE = 3


def check_cpu_affinity(cpu: int) -> None:
    """ValueError for a ``cpu_affinity`` this process may not run on (-1, any CPU, is always fine)."""
    if cpu >= 0 and cpu not in START_AFFINITY:
        raise ValueError(f"cpu_affinity {cpu} is not a CPU this process may run on "
                         f"(allowed: {', '.join(map(str, START_AFFINITY))}; -1 for any)")


def apply_scheduling(options: Mapping, threads: Iterable[int] = (0,)) -> tuple[dict, list[str]]:
    """``options`` (:data:`SCHEDULING_OPTIONS`; missing ones: as the process is) for ``threads`` (thread ids; 0:
    the calling thread; :func:`vsc_ros.runtime.process.process_threads`: every thread the process has now, and
    those started later inherit it). ``lock_memory`` is the whole process's. What the kernel refuses (no
    permission, a CPU not allowed) is a warning and the rest is applied: returns what was applied (every option,
    as a shutdown report states it) and the warnings."""
    applied, warnings = {"thread_priority": 0, "cpu_affinity": -1, "lock_memory": False}, []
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
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            applied["thread_priority"] = priority
        except OSError as error:
            warnings.append(f"thread_priority {priority} not applied (normal scheduling): {error}")
    if options.get("lock_memory"):
        if LIBC.mlockall(_MCL_CURRENT_FUTURE) != 0:
            warnings.append(f"lock_memory not applied: {os.strerror(ctypes.get_errno())}")
        else:
            applied["lock_memory"] = True
    return applied, warnings
