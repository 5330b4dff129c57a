"""Replay a hot-standby takeover of a recorded run through the ROS-free law (issue 21, docs/measurements/README.md,
2026-12-23).

The recorded states (``/joint_states``) go through the scenario's controller twice: once every state (what a
standby that saw them all computes), once without the ``missed`` states right before the takeover (what a standby
that did not get them computes: a backward difference over the gap). Both are printed beside the first command
of the new term in the bag, and the effort the plant held before it.

    .venv/bin/python docs/measurements/takeover_replay.py BAG [MISSED]
    .venv/bin/python docs/measurements/takeover_replay.py BAG --window FROM_S TO_S

With ``--window`` the law runs over every recorded state (``elapsed`` over a gap in their stamps, as the node
does) and its effort is printed beside the bag's commands for each state stamped FROM_S-TO_S after the first.
2026-12-23 evening, a bench faults bag (seed 33, kill run 6), ``--window 1.936 1.947``: the law gives the bag's
commands to the hundredth, -4.17 N m at 1.939 s, -15.57 at 1.943 s after a 4-period gap, then 0.21, 3.16.

2026-12-23, a bench faults bag (seed 47, run 7): 40.677 N m in the bag, 40.677 after the gap, 27.893 over every
state, 27.672 held.
"""
import sys

import numpy as np

from vsc_ros import scenarios
from vsc_ros.bag.reader import open_bag
from vsc_ros.ros import interface as T

bag_path = sys.argv[1]
window = (float(sys.argv[3]), float(sys.argv[4])) if len(sys.argv) > 2 and sys.argv[2] == "--window" else None
missed = int(sys.argv[2]) if len(sys.argv) > 2 and window is None else 3
params = scenarios.load("tvsc_two_link")
reference = scenarios.build(params).reference
states, commands = [], []
for topic, _, msg in open_bag(bag_path).messages(["/joint_states", "/" + T.EFFORT_COMMAND]):
    stamp = T.stamp_to_ns(msg.header.stamp)
    if topic == "/joint_states":
        states.append((stamp, np.array(msg.position)))
    else:
        commands.append((stamp, msg.header.frame_id, np.array(msg.effort)))
t0 = states[0][0]
if window is not None:
    by_stamp = {}
    for stamp, frame, effort in commands:
        by_stamp.setdefault(stamp, []).append((frame, np.round(effort, 2).tolist()))
    controller, last = scenarios.build(params).controller, None
    for stamp, q in states:
        periods = None if last is None else round((stamp - last) / 1e6)
        elapsed = None if not periods or periods <= 1 else periods * 1e-3
        effort = controller.update(q, None, *reference((stamp - t0) / 1e9), elapsed=elapsed).effort
        last = stamp
        if window[0] <= (stamp - t0) / 1e9 <= window[1]:
            print(f"{(stamp - t0) / 1e9:.3f} s, {periods} period(s) after the previous state: law "
                  f"{np.round(effort, 2).tolist()}, bag {by_stamp.get(stamp)}")
    sys.exit(0)
first_term = commands[0][1].rpartition("#")[2]
takeover = next(c for c in commands if c[1].rpartition("#")[2] != first_term)
held = [c for c in commands if c[0] < takeover[0]][-1]


def law(skipped):
    controller = scenarios.build(params).controller
    last, effort = None, None
    for stamp, q in states:
        if stamp > takeover[0]:
            break
        if stamp in skipped:
            continue
        periods = None if last is None else round((stamp - last) / 1e6)
        elapsed = None if not periods or periods <= 1 else periods * 1e-3
        effort = controller.update(q, None, *reference((stamp - t0) / 1e9), elapsed=elapsed).effort
        last = stamp
    return effort


before = [stamp for stamp, _ in states if stamp < takeover[0]][-missed:]
print(f"takeover at t = {(takeover[0] - t0) / 1e9:.3f} s by {takeover[1]}: in the bag {takeover[2]}")
print(f"held before it: {held[2]} ({held[1]})")
print(f"the law over every state: {law(set())}")
print(f"the law without the {missed} states before it: {law(set(before))}")
