"""``bench ros --load N``: N busy loops beside every entry, started and stopped by the bench itself.

Each is a child ``python -c`` that spins at normal priority (as ``python3 -c 'while 1: pass'``, the load of
issue 33's figures) until its own deadline: bounded in time even if the bench is killed with SIGKILL; it also
gets SIGKILL when the bench's thread that started it ends (PR_SET_PDEATHSIG), and :func:`busy_loops` ends and
reaps every one on the way out, also on Ctrl-C or an error. So the figure of a loaded machine is reproducible
by anyone on any machine, every entry beside its floor under the same load.
"""
from __future__ import annotations

import signal
import subprocess
import sys
from contextlib import contextmanager

from vsc_ros.runtime.process import end_with_parent

#: the busy loop: spins until its deadline (argv[1], s from its start), nothing else
_SPIN = "import sys, time\nend = time.monotonic() + float(sys.argv[1])\nwhile time.monotonic() < end:\n    pass\n"


def _child_setup() -> None:
    end_with_parent(signal.SIGKILL)


@contextmanager
def busy_loops(count: int, limit_s: float):
    """``count`` busy-loop processes for the body of the ``with`` (none for 0), each ending by itself after
    ``limit_s`` at the latest; yields their pids."""
    children = []
    try:
        for _ in range(max(0, int(count))):
            children.append(subprocess.Popen([sys.executable, "-c", _SPIN, repr(float(limit_s))],
                                             stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                             stderr=subprocess.DEVNULL, preexec_fn=_child_setup))
        yield [child.pid for child in children]
    finally:
        for child in children:
            if child.poll() is None:
                child.kill()
        for child in children:
            child.wait()


def still_running(pids) -> list[int]:
    """Which of ``pids`` are still processes (not zombies): a check that the load was cleaned up."""
    alive = []
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as stat:
                if stat.read().rsplit(")", 1)[1].split()[0] != "Z":
                    alive.append(pid)
        except OSError:
            pass
    return alive
