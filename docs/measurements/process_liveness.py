"""How soon vsc_ros.runtime.liveness sees a SIGKILLed controller-like process gone, and what a probe costs (issue 21).
A child imports what a controller imports (rclpy, numpy, Pinocchio via the controller module), creates a node,
takes its lock; it is killed and probed in a tight loop: gone (the queued SIGKILL, PF_EXITING or the lock), the
holder marked exiting (PF_EXITING or a zombie: what the probe read before 2026-12-23), the lock alone. Then a
starved victim (SCHED_IDLE beside a busy loop on its CPU): how long it stays unmarked after the kill.

    .venv/bin/python docs/measurements/process_liveness.py
"""
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from vsc_ros.runtime import liveness
from vsc_ros.runtime.liveness import ProcessLiveness

directory = Path(tempfile.mkdtemp())
observer = ProcessLiveness(directory, "observer")
code = ("import time, rclpy; from pathlib import Path; from vsc_ros.runtime.liveness import ProcessLiveness; "
        "import vsc_ros.ros.nodes.tvsc_controller; rclpy.init(); node = rclpy.create_node('holder'); "
        f"ProcessLiveness(Path({str(directory)!r}), 'holder'); print('locked', flush=True); time.sleep(60)")
for run in range(5):
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "locked"
    time.sleep(0.5)
    start = time.perf_counter()
    for _ in range(1000):
        observer.is_gone("holder")
    probe_us = (time.perf_counter() - start) * 1e3
    killed = time.perf_counter()
    os.kill(child.pid, signal.SIGKILL)
    while not observer.is_gone("holder"):
        pass
    gone_ms = (time.perf_counter() - killed) * 1e3
    while (stat := liveness._proc_stat(child.pid)) is not None and not (
            stat[0] in ("Z", "X") or stat[1] & liveness.PF_EXITING):
        pass
    exiting_ms = (time.perf_counter() - killed) * 1e3
    original, liveness.ProcessLiveness._holder_state = liveness.ProcessLiveness._holder_state, lambda *_: "alive"
    while not observer.is_gone("holder"):   # the lock alone
        pass
    liveness.ProcessLiveness._holder_state = original
    lock_ms = (time.perf_counter() - killed) * 1e3
    child.wait()
    print(f"alive probe {probe_us:.1f} us; gone after {gone_ms:.3f} ms, marked exiting after {exiting_ms:.2f} ms, "
          f"the lock freed after {lock_ms:.2f} ms")

cpu = max(os.sched_getaffinity(0))
hog = subprocess.Popen([sys.executable, "-c", f"import os; os.sched_setaffinity(0, {{{cpu}}})\nwhile True: pass"])
for run in range(3):
    starved = subprocess.Popen([sys.executable, "-c", (
        f"import os, time; os.sched_setaffinity(0, {{{cpu}}}); "
        "os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))\nwhile True: time.sleep(0.001)")])
    time.sleep(0.5)
    killed = time.perf_counter()
    os.kill(starved.pid, signal.SIGKILL)
    pending_ms = None
    while (stat := liveness._proc_stat(starved.pid)) is not None and not (
            stat[0] in ("Z", "X") or stat[1] & liveness.PF_EXITING):
        if pending_ms is None and stat[3] & liveness.SIGKILL_PENDING:
            pending_ms = (time.perf_counter() - killed) * 1e3
    exiting_ms = (time.perf_counter() - killed) * 1e3
    starved.wait()
    print(f"starved victim: SIGKILL pending after {pending_ms} ms, marked exiting after {exiting_ms:.1f} ms")
hog.kill()
hog.wait()
