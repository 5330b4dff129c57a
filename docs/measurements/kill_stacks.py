"""Where the plant's and the surviving controller's main threads sleep right after a controller's SIGKILL (issue
21: the 1 s takeover delay, found with this on 2026-12-23). One ``vsc-ros run tvsc_two_link --mode realtime
--standby --duration 4``; the active controller is SIGKILLed 1.5 s into the loop; then every 5 ms for 1.6 s the
state (``R``/``S``/``D``) and, when asleep, the kernel stack (``/proc/PID/task/PID/stack``, root) of both main
threads are pickled into OUT/dumps.pkl; the takeover the plant logged is printed. Found: both in ``futex_wait``
from 7 ms to 1.004 s after the kill, woken together (Fast DDS's shared-memory port health check of the dead
reader, 1,000 ms; the runs were on shared memory although they set ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``, see
``vsc_ros/orchestration/plan.py`` ``transport_environment``). Two ``python3 -c "while True: pass"`` beside it
made the delay show in about 1 of 8 runs.

    .venv/bin/python docs/measurements/kill_stacks.py OUT_DIR
"""

import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

from vsc_ros.ros import protocol

out = Path(sys.argv[1])
out.mkdir(parents=True, exist_ok=True)
bag = out / "bag"
run = subprocess.Popen([sys.executable, "-m", "vsc_ros", "run", "tvsc_two_link", "--mode", "realtime", "--standby",
                        "--duration", "4", "--out", str(bag), "--no-figures", "--json", "--allow-degraded"],
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
log = bag / "log"
deadline = time.monotonic() + 120
while not ((log / "plant_sim.out").exists() and "VSC_ROS_LOOP start" in (log / "plant_sim.out").read_text()):
    assert time.monotonic() < deadline and run.poll() is None
    time.sleep(0.02)
time.sleep(1.5)
pids = {}
for c in Path("/proc").glob("[0-9]*/cmdline"):
    try:
        t = c.read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        continue
    if "vsc_ros.ros.nodes.tvsc_controller " in t and str(bag) in t:   # this run's (its params file is in bag/log)
        name = "tvsc_controller_standby" if "__node:=tvsc_controller_standby" in t else "tvsc_controller"
        pids[name] = int(c.parent.name)
active = [n for n in pids if (protocol.roles((log / f"{n}.out").read_text()) or [("x",)])[-1][0] == "active"]
killed = active[0]
survivor = ({"tvsc_controller", "tvsc_controller_standby"} - {killed}).pop()
os.kill(pids[killed], signal.SIGKILL)
t_kill = time.monotonic()
dumps = []
plant = None
for c in Path("/proc").glob("[0-9]*/cmdline"):
    try:
        t = c.read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        continue
    if "vsc_ros.ros.nodes.plant_sim " in t and str(bag) in t:
        plant = int(c.parent.name)
procs = {"S": pids[survivor], "P": plant}
files = {k: (open(f"/proc/{p}/task/{p}/stat"), f"/proc/{p}/task/{p}/stack") for k, p in procs.items()}
while time.monotonic() - t_kill < 1.6:
    t = time.monotonic()
    row = []
    for k, (fs, stackpath) in files.items():
        try:
            fs.seek(0)
            state = fs.read().rsplit(")", 1)[1].split()[0]
            st = open(stackpath).read() if state in "SD" else ""
        except OSError as e:
            state, st = "?", str(e)
        row.append((k, state, " < ".join(line.split()[1].split("+")[0] for line in st.splitlines()[:8])))
    dumps.append((t - t_kill, row))
    time.sleep(0.005)
stdout, stderr = run.communicate(timeout=120)
rep = json.loads(stdout)
tk = rep["takeovers"][-1]
print("killed", killed, "takeover", {k: tk[k] for k in ("t_s", "last_command_t_s", "periods_without_command")})
pickle.dump((procs, dumps), open(out / "dumps.pkl", "wb"))
print("dumps", len(dumps))
