"""The process itself, from the kernel: the one C library handle, its threads, timer slack, its parent's death."""
from __future__ import annotations

import ctypes
import os

#: the C library, for what Python's os module lacks (mlockall, prctl, POSIX timers): loaded once for all
LIBC = ctypes.CDLL(None, use_errno=True)
_PR_SET_PDEATHSIG = 1    # <linux/prctl.h>
_PR_SET_TIMERSLACK = 29


def process_threads() -> list[int]:
    """The thread ids this process has now (Linux /proc; elsewhere 0, the calling thread)."""
    return [int(tid) for tid in os.listdir("/proc/self/task")] if os.path.isdir("/proc/self/task") else [0]


def tight_timer_slack() -> None:
    """Linux wakes a thread from a timed wait up to its timer slack late (50 us by default); 1 us lets a
    deadline loop's wait return on time. Not fatal where prctl is missing."""
    try:
        LIBC.prctl(_PR_SET_TIMERSLACK, 1000, 0, 0, 0)   # ns
    except (OSError, AttributeError):
        pass


def end_with_parent(signum: int) -> None:
    """The kernel sends ``signum`` to this process when the thread that started it ends (PR_SET_PDEATHSIG);
    nothing where prctl is missing."""
    try:
        LIBC.prctl(_PR_SET_PDEATHSIG, signum)
    except (OSError, AttributeError):
        pass
