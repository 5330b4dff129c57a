"""The scheduling class and priority of every thread of a running realtime run, and which threads use the CPU
(2026-12-24, docs/measurements/2026-12-24-scheduling.md).

    PYTHONPATH=. python docs/measurements/thread_policies.py --duration 8 --out /tmp/run   # [vsc-ros run options]

Starts ``vsc-ros run tvsc_two_link --mode realtime`` with the options given, waits until the plant's main thread is
SCHED_FIFO and 3 s more (the loop runs), prints ``ps -Lo pid,tid,cls,rtprio,ni,comm`` of the node processes and
each thread's CPU ticks (1/100 s) over the next 2 s, then the run's summary line.
"""
import os
import subprocess
import sys
import time
from pathlib import Path


def children(pid: int) -> dict[int, str]:
    found = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == pid:
                found[int(stat.parent.name)] = (stat.parent / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, IndexError, ValueError):
            continue
    return found


def ticks(pid: int) -> dict[int, tuple[str, int]]:
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            fields = open(f"/proc/{pid}/task/{tid}/stat").read().rsplit(")", 1)[1].split()
            out[int(tid)] = (open(f"/proc/{pid}/task/{tid}/comm").read().strip(), int(fields[11]) + int(fields[12]))
        except OSError:
            pass
    return out


def main() -> None:
    run = subprocess.Popen([sys.executable, "-m", "vsc_ros", "run", "tvsc_two_link", "--mode", "realtime",
                            "--no-figures", *sys.argv[1:]], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

    def nodes() -> dict[str, int]:
        return {command.split()[2].rsplit(".", 1)[-1]: pid for pid, command in children(run.pid).items()
                if "vsc_ros.ros.nodes" in command}

    while True:
        found = nodes()
        if "plant_sim" in found and os.sched_getscheduler(found["plant_sim"]) & 0xFF == os.SCHED_FIFO:
            break
        time.sleep(0.2)
    time.sleep(3)
    found = nodes()
    before = {name: ticks(pid) for name, pid in found.items()}
    ps = subprocess.run(["ps", "-Lo", "pid,tid,cls,rtprio,ni,comm", "-p", ",".join(map(str, found.values()))],
                        capture_output=True, text=True).stdout
    time.sleep(2)
    after = {name: ticks(pid) for name, pid in found.items()}
    print(ps)
    for name in found:
        busy = [(thread, used - before[name][tid][1]) for tid, (thread, used) in after[name].items()
                if tid in before[name] and used > before[name][tid][1]]
        print(name, "CPU ticks (1/100 s) over 2 s per thread:", busy)
    out = run.communicate()[0]
    print("\n".join(line for line in out.splitlines() if "ROS realtime" in line or "bag:" in line))


if __name__ == "__main__":
    main()
