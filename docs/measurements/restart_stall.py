"""The plant's state stream around a controller's death and restart (issue 21, docs/measurements/README.md,
2026-12-23: the 333 ms
stall when the restarted process joins). One ``vsc-ros run tvsc_two_link --mode realtime`` with the given flags
(default ``--respawn``), the commanding controller SIGKILLed about 2 s into the loop; prints the run's timing and
the four longest gaps between recorded states.

    .venv/bin/python docs/measurements/restart_stall.py OUT_DIR [--respawn | --standby --respawn ...]

With ``PYTHONPATH=docs/measurements/stall_dump VSC_FH_DIR=DIR`` the plant dumps every thread's Python stack
every 0.1 s from 4.5 s after its start (``stall_dump/sitecustomize.py``): where its main thread sat in a stall.
2026-12-23 (`--respawn`): 334 ms gaps at 4.5-5.6 s in 4 of 6 runs at 19:53, in 0 of 6 at 20:17.
"""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from vsc_ros.analysis.run_data import load_run
from vsc_ros.ros import protocol

bag = Path(sys.argv[1]) / f"run-{time.time_ns()}"
flags = sys.argv[2:] or ["--respawn"]
run = subprocess.Popen([sys.executable, "-m", "vsc_ros", "run", "tvsc_two_link", "--mode", "realtime", *flags,
                        "--duration", "6", "--out", str(bag), "--no-figures", "--json", "--allow-degraded"],
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
log = bag / "log"
deadline = time.monotonic() + 120
while not ((log / "plant_sim.out").exists() and "VSC_ROS_LOOP start" in (log / "plant_sim.out").read_text()):
    if time.monotonic() > deadline or run.poll() is not None:
        sys.exit(f"the run did not start: {run.communicate()[1][-2000:]}")
    time.sleep(0.02)
time.sleep(2.0)


def controllers() -> dict[str, int]:
    found = {}
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            text = cmdline.read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if "vsc_ros.ros.nodes.tvsc_controller" in text:
            found["tvsc_controller_standby" if "tvsc_controller_standby" in text else "tvsc_controller"] = \
                int(cmdline.parent.name)
    return found


pids = controllers()
active = [name for name in pids if (protocol.roles((log / f"{name}.out").read_text()) or [("active",)])[-1][0]
          == "active"]
os.kill(pids[active[0]], signal.SIGKILL)
stdout, _ = run.communicate(timeout=120)
report = json.loads(stdout)
print("killed", active[0], "; timing", {k: report["timing"][k] for k in ("skipped_periods", "overruns",
                                                                         "fresh_command_ratio")})
stamps = load_run(bag).stamps_ns
gaps, t = np.diff(stamps) / 1e6, (stamps - stamps[0]) / 1e9
for i in np.argsort(gaps)[-4:][::-1]:
    print(f"state gap {gaps[i]:.0f} ms after t = {t[i]:.3f} s")
