"""How soon vsc_ros.ros.liveness sees a SIGKILLed controller-like process gone, and what a probe costs (issue 21;
the README's 0.4-4.9 ms by PF_EXITING, 8-13 ms for the lock alone, 45 us an alive probe). A child imports what a
controller imports (rclpy, numpy, Pinocchio via the controller module), creates a node, takes its lock; it is
killed and probed in a tight loop.

    .venv/bin/python docs/measurements/process_liveness.py
"""
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from vsc_ros.ros import liveness
from vsc_ros.ros.liveness import ProcessLiveness

directory = Path(tempfile.mkdtemp())
observer = ProcessLiveness(directory, "observer")
code = ("import time, rclpy; from pathlib import Path; from vsc_ros.ros.liveness import ProcessLiveness; "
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
    original, liveness.ProcessLiveness._exiting = liveness.ProcessLiveness._exiting, lambda *_: False
    while not observer.is_gone("holder"):   # the lock alone
        pass
    liveness.ProcessLiveness._exiting = original
    lock_ms = (time.perf_counter() - killed) * 1e3
    child.wait()
    print(f"alive probe {probe_us:.0f} us; gone after {gone_ms:.2f} ms (PF_EXITING or the lock), "
          f"the lock freed after {lock_ms:.2f} ms")
