"""Where a node's loop thread waits: its off-CPU intervals with their native stacks, from Linux perf (2026-12-25).

    python docs/measurements/offcpu_stacks.py record PID SECONDS OUT.data   # perf record of PID's main thread
    python docs/measurements/offcpu_stacks.py summary OUT.data PID          # the waits, grouped by where

``record`` takes every ``sched:sched_switch`` of the thread PID (a node process's main thread: the loop's) with a
DWARF call graph (16 KiB of stack per switch: about 400 MB for 6 s of a 1 kHz loop); run it as root while the
run is inside its loop. ``summary`` pairs each switch out of the thread with the next switch back in, and groups
the intervals by the first frame that is not libc's futex / pthread machinery (the lock or wait it is in), with
their count, total, longest and how many exceeded 0.4 ms (most of a 1 ms period). The many waits in
``cfunction_call`` are the loop's own waits for its next tick or state (rclpy's C functions, no symbols).

How the 2026-12-25 figures came (2026-12-25-misses.md): ``vsc-ros run tvsc_two_link --mode realtime
--duration 15`` beside two ``python3 -c 'while 1: pass'``, ``record`` 4 s into the run, ``summary``.
"""
import collections
import re
import subprocess
import sys

SWITCH = re.compile(r"^\s*(\S.*?)\s+(\d+)\s+\[(\d+)\]\s+([\d.]+):\s+sched:sched_switch:\s+(.*)$")
PLUMBING = re.compile(r"futex|pthread|lll_|^\[unknown\]|clocklock|__GI_|syscall|nanosleep")


def record(pid: int, seconds: float, out: str) -> None:
    subprocess.run(["perf", "record", "-a", "-e", "sched:sched_switch", "--filter",
                    f"prev_pid == {pid} || next_pid == {pid}", "--call-graph", "dwarf,16384", "-o", out,
                    "--", "sleep", str(seconds)], check=True)


def switches(data: str):
    """(time s, fields, user-space frames) of every switch in ``data``."""
    text = subprocess.run(["perf", "script", "-i", data, "-F", "comm,tid,cpu,time,event,trace,ip,sym,dso"],
                          capture_output=True, text=True, check=True).stdout
    current = None
    for line in text.splitlines():
        match = SWITCH.match(line)
        if match:
            if current is not None:
                yield current
            current = (float(match[4]), dict(re.findall(r"(\w+)=(\S+)", match[5])), [])
        elif current is not None and line.strip() and "kernel.kallsyms" not in line:
            parts = line.split(None, 1)
            if len(parts) == 2:
                current[2].append(parts[1].strip().split(" (")[0])
    if current is not None:
        yield current


def summary(data: str, pid: int) -> None:
    left, waits = None, collections.defaultdict(list)
    for at, fields, frames in switches(data):
        if int(fields.get("prev_pid", -1)) == pid:
            where = next((frame for frame in frames if not PLUMBING.search(frame)), "?")
            left = (at, fields.get("prev_state"), where)
        elif int(fields.get("next_pid", -1)) == pid and left is not None:
            waits[left[1:]].append((at - left[0]) * 1e3)
            left = None
    total = sum(len(values) for values in waits.values())
    print(f"{total} off-CPU intervals of thread {pid}; by state and where (ms):")
    for (state, where), values in sorted(waits.items(), key=lambda item: -max(item[1]))[:14]:
        print(f"{state} {len(values):6d} x  total {sum(values):8.1f}  max {max(values):6.2f}  "
              f"> 0.4: {sum(v > 0.4 for v in values):5d}  {where[:100]}")


if __name__ == "__main__":
    if sys.argv[1] == "record":
        record(int(sys.argv[2]), float(sys.argv[3]), sys.argv[4])
    else:
        summary(sys.argv[2], int(sys.argv[3]))
