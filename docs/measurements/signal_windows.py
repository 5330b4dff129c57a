"""How docs/ros-interface.md's "Does the new gain act?" figures were printed: the tracking error per second of a
run, from a CSV of a controller's ~/signals taken with the Jazzy ros2cli beside a running graph (no vsc_ros code
involved, so it checks the run from outside):

    ros2 topic echo --csv /tvsc_controller/signals > signals.csv      # while `vsc-ros run ... --mode realtime` runs
    python docs/measurements/signal_windows.py signals.csv START_TIME_NS

START_TIME_NS is the run's t_0 (`start_time_ns` of `ros2 topic echo --once --full-length /run_info`). A CSV row is
the message flattened: stamp sec, nanosec, frame_id, the names, then position (values), velocity, effort.
"""
import csv
import sys

import numpy as np

rows = list(csv.reader(open(sys.argv[1])))
start = int(sys.argv[2]) * 1e-9
size = (len(rows[0]) - 3) // 4                      # names, position, velocity, effort of one length
names = rows[0][3:3 + size]
t = np.array([int(r[0]) + int(r[1]) * 1e-9 for r in rows]) - start
values = np.array([[float(x) for x in r[3 + size:3 + 2 * size]] for r in rows])
errors = [i for i, name in enumerate(names) if name.startswith("error.")]
print(f"{len(t)} messages, {t[0]:.2f}-{t[-1]:.2f} s of the run; max |e| per second, rad: "
      + " / ".join(names[i] for i in errors))
for second in range(int(t[0]), int(t[-1]) + 1):
    inside = (t >= second) & (t < second + 1)
    if inside.any():
        print(f"{second:3d}-{second + 1:3d} s  " + "  ".join(f"{np.abs(values[inside, i]).max():9.4f}" for i in errors))
