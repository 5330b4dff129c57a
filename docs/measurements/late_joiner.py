"""How long a node started into a running ``--respawn`` graph takes to meet it (2026-12-24: the Fast DDS timings of
``vsc_ros/orchestration/plan.py`` ``LOOPBACK_UDP_PROFILE``). One ``vsc-ros run tvsc_two_link --mode realtime
--respawn --duration 40`` on domain DOMAIN; then TRIES times, one after the other, a bare rclpy process (the run's
environment: its profile file, ``SUBNET``) subscribes ``run_info`` (latched) and ``joint_states`` and prints, from
its own process start, ``init`` (rclpy up), ``graph`` (it knows the plant's state writer), ``run_info`` and
``state`` (the first of each) as one JSON line; a summary line at the end. ``--profile shipped`` runs the graph
and the probes with the profile as it is; ``transport-only`` without its two timings (the profile before
2026-12-24: Fast DDS's 3 s announcement and heartbeat periods); ``announce-only`` with the 0.25 s announcement
alone.

    .venv/bin/python docs/measurements/late_joiner.py --profile transport-only --domain 78 --tries 15

Measured 2026-12-24 (quiet machine), first state after the start: transport-only 0.29-3.41 s (the plant met
2.1-3.3 s late in 4 of 15), announce-only 0.44-1.13 s, shipped 0.32-0.66 s.
"""
import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PROBE = r"""
import json, sys, time
t0 = float(sys.argv[1])
import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String
rclpy.init()
marks = {"init": time.monotonic() - t0}
node = Node("late_joiner")
latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)
node.create_subscription(String, "run_info", lambda m: marks.setdefault("run_info", time.monotonic() - t0), latched)
node.create_subscription(JointState, "joint_states", lambda m: marks.setdefault("state", time.monotonic() - t0), 10)
deadline = time.monotonic() + 6
while time.monotonic() < deadline and not ("run_info" in marks and "state" in marks):
    rclpy.spin_once(node, timeout_sec=0.01)
    if "graph" not in marks and node.count_publishers("/joint_states"):
        marks["graph"] = time.monotonic() - t0
print(json.dumps({k: round(v, 3) for k, v in marks.items()}), flush=True)
node.destroy_node()
rclpy.shutdown()
"""


def variant(name: str) -> str:
    from vsc_ros.orchestration import plan

    profile = plan.LOOPBACK_UDP_PROFILE
    if name in ("transport-only", "announce-only"):
        profile = re.sub(r"\s*<data_writer .*?</data_writer>", "", profile, flags=re.S)
    if name == "transport-only":
        profile = re.sub(r"\s*<builtin>.*?</builtin>", "", profile, flags=re.S)
    return profile


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--profile", choices=("shipped", "transport-only", "announce-only"), default="shipped")
    parser.add_argument("--domain", type=int, default=78)
    parser.add_argument("--tries", type=int, default=15)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="late_joiner-") as tmp:
        bag = Path(tmp) / "bag"
        # the run's own bring-up with the chosen profile (the module constant, swapped in its process)
        launcher = (f"from vsc_ros.orchestration import plan; plan.LOOPBACK_UDP_PROFILE = {variant(args.profile)!r}\n"
                    "from vsc_ros.cli.main import main; raise SystemExit(main(sys.argv[1:]))")
        run = subprocess.Popen([sys.executable, "-c", "import sys\n" + launcher, "run", "tvsc_two_link", "--mode",
                                "realtime", "--respawn", "--duration", "40", "--out", str(bag), "--domain-id",
                                str(args.domain), "--no-figures"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            profile = bag / "log" / "fastdds_udpv4_loopback.xml"
            deadline = time.monotonic() + 60
            while not (bag / "log" / "plant_sim.out").exists() or "VSC_ROS_LOOP start" not in \
                    (bag / "log" / "plant_sim.out").read_text():
                assert run.poll() is None and time.monotonic() < deadline, "the run did not start"
                time.sleep(0.1)
            env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain), ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET",
                       FASTRTPS_DEFAULT_PROFILES_FILE=str(profile))
            firsts = []
            for _ in range(args.tries):
                out = subprocess.run([sys.executable, "-c", PROBE, repr(time.monotonic())], env=env,
                                     capture_output=True, text=True, timeout=30).stdout.strip().splitlines()
                marks = json.loads(out[-1]) if out else {}
                print(json.dumps(marks), flush=True)
                firsts.append(marks.get("state", float("inf")))
            print(f"{args.profile}: first state {min(firsts):.2f}-{max(firsts):.2f} s after the start "
                  f"({args.tries} tries)")
        finally:
            if run.poll() is None:
                run.terminate()
                run.wait(timeout=60)


if __name__ == "__main__":
    main()
