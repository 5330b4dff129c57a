"""Bare rclpy ping-pong: the floor for a state -> command loop through two rclpy processes.

``python -m vsc_ros.pingpong echo`` answers every ``ping`` (sensor_msgs/JointState) with a
``pong`` (std_msgs/Float64MultiArray); :func:`measure` sends ``count`` pings one at a time and
returns the round-trip times. Same QoS as the graph's sample topics, default executor.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np


def _echo() -> None:
    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from vsc_ros import topics

    rclpy.init()
    node = rclpy.create_node("pingpong_echo")
    publisher = node.create_publisher(Float64MultiArray, "pong", topics.sample_qos())
    node.create_subscription(JointState, "ping",
                             lambda msg: publisher.publish(Float64MultiArray(data=list(msg.position))),
                             topics.sample_qos())
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


def measure(count: int = 2000, domain_id: int = 77) -> dict:
    """Round trips (ms) through an echo process, in an isolated domain."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    echo = subprocess.Popen([sys.executable, "-m", "vsc_ros.pingpong", "echo"], env=env)
    saved = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from vsc_ros import topics

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("pingpong", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    answers = []
    node.create_subscription(Float64MultiArray, "pong", lambda msg: answers.append(time.perf_counter()),
                             topics.sample_qos())
    publisher = node.create_publisher(JointState, "ping", topics.sample_qos())
    try:
        deadline = time.monotonic() + 20
        while publisher.get_subscription_count() == 0 or node.count_publishers("pong") == 0:
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise RuntimeError("ping-pong echo process did not connect")
        time.sleep(0.5)
        rtts = []
        message = JointState(name=["a", "b"], position=[0.1, 0.2], velocity=[0.0, 0.0], effort=[0.0, 0.0])
        for _ in range(count + 50):
            answers.clear()
            sent = time.perf_counter()
            publisher.publish(message)
            while not answers:
                executor.spin_once(timeout_sec=1.0)
            rtts.append((answers[0] - sent) * 1e3)
        data = np.asarray(rtts[50:])  # the first round trips still settle discovery
        return {"round_trips": count, "p50": float(np.percentile(data, 50)),
                "p99": float(np.percentile(data, 99)), "max": float(data.max())}
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
        echo.terminate()
        echo.wait(timeout=10)
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


if __name__ == "__main__":
    if sys.argv[1:] == ["echo"]:
        _echo()
