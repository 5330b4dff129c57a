#!/usr/bin/env python3
"""Does a peer killed by SIGKILL (Fast DDS shared memory) hang a survivor's teardown or its publishes? One hypothesis
for the teardown hang of docs/known-limits.md: a process killed while it held its shared-memory port's mutex leaves it
locked, and a survivor's next push to that port (its teardown's ros_discovery_info write) waits forever, GIL held.

Each round: a 'sink' process (subscribes to /chatter, answers each on /answer) and a 'source' process
(publishes /chatter from a 0.5 ms timer, subscribes /answer), the EventsExecutor, default transports (shared memory +
UDP). 1 s into the run the sink gets SIGKILL, 1 s later the source gets SIGINT; its teardown is
executor.shutdown(), destroy_node(), rclpy.shutdown(), as vsc_ros's nodes do. A source that prints no
progress in the 1 s after the kill has stalled; one not exited 5 s after its SIGINT is hung: gdb's backtrace
of every thread into DIR/hung_<round>.txt.

    ROS_DOMAIN_ID=174 .venv/bin/python docs/measurements/teardown_dead_peer.py driver 40 /tmp/dead_peer

Measured 2026-12-25 12:21 UTC (quiet machine, rclpy 7.1.5, Fast DDS 2.14.5): 40 of 40 rounds ok (stop 0.08-0.10 s), no
stall after the kill: the hypothesis not shown.
"""
import os
import signal
import subprocess
import sys
import tempfile
import time

ROLE = sys.argv[1] if len(sys.argv) > 1 else "driver"


def node_main(role):
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    rclpy.init()
    node = rclpy.create_node(role)
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    ex = EventsExecutor()
    payload = "x" * 200
    if role == "sink":
        pub = node.create_publisher(String, "answer", qos)
        node.create_subscription(String, "chatter", lambda m: pub.publish(m), qos)
    else:
        pub = node.create_publisher(String, "chatter", qos)
        node.create_subscription(String, "answer", lambda m: None, qos)
        count = [0]

        def tick():
            pub.publish(String(data=payload))
            count[0] += 1
            if count[0] % 200 == 0:
                print(f"sent {count[0]}", flush=True)
        node.create_timer(0.0005, tick)
    ex.add_node(node)
    ctx = rclpy.get_default_context()
    try:
        while ctx.ok():
            ex.spin_once(timeout_sec=0.1)
    except Exception:
        pass
    print("TEARDOWN", flush=True)
    ex.shutdown()
    node.destroy_node()
    if rclpy.ok():
        rclpy.shutdown()
    print("EXITED", flush=True)


def gdb(pid, out):
    r = subprocess.run(["gdb", "-p", str(pid), "-batch", "-nx", "-ex", "thread apply all bt"],
                       capture_output=True, text=True, timeout=120)
    open(out, "w").write(r.stdout)


def driver(rounds, run_s, after_s, out_dir):
    os.makedirs(out_dir, exist_ok=True)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    hung = 0
    for i in range(rounds):
        sink = subprocess.Popen([sys.executable, __file__, "sink"], env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        source = subprocess.Popen([sys.executable, __file__, "source"], env=env, stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True)
        os.set_blocking(source.stdout.fileno(), False)
        text = ""

        def read():
            nonlocal text
            try:
                chunk = source.stdout.read()
            except (TypeError, OSError):
                chunk = None
            if chunk:
                text += chunk
        start = time.monotonic()
        while time.monotonic() - start < 20 and "sent 400" not in text:
            read()
            time.sleep(0.02)
        time.sleep(run_s)
        sink.kill()
        sink.wait()
        # mid-run: progress after the kill?
        t_kill = time.monotonic()
        last = text.count("sent ")
        stalled = False
        while time.monotonic() - t_kill < after_s:
            read()
            time.sleep(0.05)
        read()
        if text.count("sent ") == last:
            stalled = True
        source.send_signal(signal.SIGINT)
        t_int = time.monotonic()
        while source.poll() is None and time.monotonic() - t_int < 5:
            time.sleep(0.02)
        read()
        took = time.monotonic() - t_int
        verdict = "ok"
        if source.poll() is None:
            verdict = "HUNG at teardown" if "TEARDOWN" in text else "HUNG before teardown"
            hung += 1
            gdb(source.pid, os.path.join(out_dir, f"hung_{i}.txt"))
            source.kill()
            source.wait()
        elif stalled:
            verdict = "stalled after the kill"
        print(f"round {i}: {verdict}, stop {took:.2f} s, sent {text.count('sent ') * 200} msgs", flush=True)
    print(f"hung {hung} of {rounds}")


if __name__ == "__main__":
    if ROLE in ("sink", "source"):
        node_main(ROLE)
    else:
        driver(int(sys.argv[2]) if len(sys.argv) > 2 else 20, 1.0, 1.0,
               sys.argv[3] if len(sys.argv) > 3 else tempfile.mkdtemp(prefix="dead_peer-"))
