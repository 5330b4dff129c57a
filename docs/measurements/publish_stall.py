"""A bare 1 kHz reliable JointState publisher (depth DEPTH) with an in-process reader; a subscriber process
(RELIABILITY) joins at 1 s and is SIGKILLed at 2.5 s, another joins at 4.5 s: the longest publish() per phase (issue
21: it did not reproduce the plant's 333 ms stall, 2026-12-23: 0.1-4.7 ms).

    FASTDDS_BUILTIN_TRANSPORTS=UDPv4 .venv/bin/python docs/measurements/publish_stall.py 1000 RELIABLE
"""
import os
import subprocess
import sys
import time

import rclpy
from rclpy.qos import QoSProfile, HistoryPolicy, ReliabilityPolicy, DurabilityPolicy
from sensor_msgs.msg import JointState

depth = int(sys.argv[1])
first_rel = sys.argv[2]
rclpy.init()
node = rclpy.create_node("plantlike")
qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.VOLATILE)
pub = node.create_publisher(JointState, "joint_states", qos)
node.create_subscription(JointState, "joint_states", lambda m: None, qos)   # a live reader that acks (the recorder)


def sub(rel):
    return subprocess.Popen([sys.executable, "-c", (
        "import rclpy, time; from sensor_msgs.msg import JointState; "
        "from rclpy.qos import QoSProfile, HistoryPolicy, ReliabilityPolicy;"
        "rclpy.init(); n = rclpy.create_node('joiner'); "
        f"q = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.{rel});"
        "n.create_subscription(JointState, 'joint_states', lambda m: None, q)\n"
        "while True: rclpy.spin_once(n, timeout_sec=0.01)")], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


msg = JointState(name=["a", "b"], position=[0.0, 0.0], velocity=[0.0, 0.0], effort=[0.0, 0.0])
t0 = time.monotonic()
nxt = t0
events = {}
worst = {}
phase = "start"
while time.monotonic() - t0 < 8:
    now = time.monotonic()
    if now < nxt:
        rclpy.spin_once(node, timeout_sec=max(0.0, nxt - now))
        continue
    nxt += 0.001
    a = time.perf_counter()
    pub.publish(msg)
    d = time.perf_counter() - a
    t = time.monotonic() - t0
    if t > 1 and "first" not in events:
        events["first"] = sub(first_rel)
        phase = "first joined"
    if t > 2.5 and "killed" not in events:
        events["matched_at_kill"] = pub.get_subscription_count()
        events["first"].kill()
        events["killed"] = 1
        phase = "first killed"
    if t > 4.5 and "second" not in events:
        events["second"] = sub("RELIABLE")
        phase = "second joined"
    worst[phase] = max(worst.get(phase, 0), d)
    if nxt < time.monotonic() - 0.05:
        nxt = time.monotonic()
events["second"].kill()
print(f"matched at kill {events['matched_at_kill']}, at end {pub.get_subscription_count()}; depth {depth}, "
      f"first subscriber {first_rel}: longest publish per phase (ms):",
      {k: round(v * 1e3, 1) for k, v in worst.items()}, os.environ.get("FASTDDS_BUILTIN_TRANSPORTS"))
