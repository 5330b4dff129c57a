"""The loopback profile's two Fast DDS timings (0.25 s announcements, 0.1 s heartbeats; ``vsc_ros/orchestration/
plan.py`` ``LOOPBACK_UDP_PROFILE``) against the profile without them, in interleaved ``bench faults`` runs of one
process (the module constant swapped between runs; same seed per pair, the order alternating per round).
One line per run: profile, fault, mode, the plant's deadline-miss share, periods without a fresh command, the
fault's outage in periods, the longest state gap after the fault (ms), final error within 0.01 rad, and each
fault's restart time (s). The 2026-12-24 figures of docs/measurements/README.md came from:

    .venv/bin/python docs/measurements/profile_ab.py 4 none,controller_kill respawn,standby OUT.json
    .venv/bin/python docs/measurements/profile_ab.py 8 controller_kill standby OUT.json
"""
import json
import sys

from late_joiner import variant   # the profile's variants, one definition (this directory is on sys.path)
from vsc_ros.bench import faults as bench
from vsc_ros.orchestration import plan

NEW = plan.LOOPBACK_UDP_PROFILE
OLD = variant("transport-only")
assert "leaseAnnouncement" not in OLD and "heartbeat" not in OLD and "useBuiltinTransports" in OLD

rounds, fault_list, modes, out = int(sys.argv[1]), sys.argv[2].split(","), sys.argv[3].split(","), sys.argv[4]
rows = []
for index in range(rounds):
    pair = (("old", OLD), ("new", NEW)) if index % 2 == 0 else (("new", NEW), ("old", OLD))
    for name, profile in pair:
        plan.LOOPBACK_UDP_PROFILE = profile
        for run in bench.bench_faults(repeat=1, faults=fault_list, modes=modes, seed=100 + index)["runs"]:
            run["profile"] = name
            rows.append(run)
            print(name, run["fault"], run["mode"], run["deadline_miss_ratio"], run["periods_without_fresh_command"],
                  run["outage_periods"], run["longest_state_gap_ms"], run["final_error_rad"] < 0.01,
                  [fault.get("restarted_after_s") for fault in run["faults"]], flush=True)
with open(out, "w") as file:
    json.dump(rows, file)
