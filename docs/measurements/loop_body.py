"""How the loop-body figures of docs/measurements/README.md (read / reference / law / write, us of CPU per period)
were printed:
the manager's loop body, ControlLoop.update of a scenario, in a loop that sleeps to 1 kHz deadlines (cold caches,
as in the real loop) or back to back.

    .venv/bin/python docs/measurements/loop_body.py tvsc_two_link [nosleep]
"""
import sys
import time
import timeit

from vsc_ros import scenarios
from vsc_ros.scenarios.factories import build_control_loop

loop = build_control_loop(scenarios.load(sys.argv[1]))
controller, hardware = loop.controllers[loop.active], loop.hardware
steps, sleeping = 3000, len(sys.argv) < 3
spent = {"read": 0, "reference": 0, "law": 0, "write": 0}
clock = time.thread_time_ns
deadline = time.monotonic()


def wait():
    global deadline
    if sleeping:
        deadline += 1e-3
        remaining = deadline - time.monotonic()
        if remaining > 0:
            time.sleep(remaining)


for _ in range(steps):
    wait()
    a = clock()
    t, q, q_dot = hardware.read()
    b = clock()
    reference = loop.reference(t)
    c = clock()
    step = controller.update(q, q_dot, *reference)
    d = clock()
    hardware.write(step.effort)
    e = clock()
    spent["read"] += b - a
    spent["reference"] += c - b
    spent["law"] += d - c
    spent["write"] += e - d
start = clock()
for _ in range(steps):
    wait()
    loop.update()
spent["ControlLoop.update"] = clock() - start
for part, ns in spent.items():
    print(f"{part}: {ns / steps / 1e3:.1f} us")

# the law alone, back to back (timeit), on a state off the reference
t, q, q_dot = hardware.read()
reference, shifted, count = loop.reference(0.1), q + 0.1, 20000
spent_s = timeit.timeit(lambda: controller.update(shifted, q_dot, *reference), number=count)
print(f"law alone, back to back: {spent_s / count * 1e6:.1f} us")
