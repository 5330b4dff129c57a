"""Bare rclpy ping-pong: the floor for a state -> command loop through two rclpy processes.

``python -m vsc_ros.bench.pingpong echo`` answers every ``ping`` (sensor_msgs/JointState) with a
``pong`` (std_msgs/Float64MultiArray); :func:`measure` sends ``count`` pings one at a time and
returns the round-trip times. Same QoS as the graph's sample topics, on the executor kind given
(``events`` or ``single``, both sides), so the baseline uses what the graph it is compared with uses.

:func:`plant_with_echo` runs the real ``plant_sim`` in realtime mode against an echo controller (zero
effort, answered at once, no trajectory node, no recorder): the floor of the real-time loop itself.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time

from vsc_ros.core.statistics import summary
from vsc_ros.ros import protocol


def _serve(node) -> None:
    """Spin ``node`` (the process's executor kind, ``VSC_ROS_EXECUTOR``) until Ctrl-C or shutdown."""
    import rclpy

    from vsc_ros.ros.runtime import make_executor, spin_until_shutdown

    executor = make_executor()
    executor.add_node(node)
    try:
        spin_until_shutdown(executor)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


def _echo() -> None:
    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from vsc_ros.ros import interface as topics

    rclpy.init()
    node = rclpy.create_node("pingpong_echo")
    publisher = node.create_publisher(Float64MultiArray, "pong", topics.sample_qos())
    node.create_subscription(JointState, "ping",
                             lambda msg: publisher.publish(Float64MultiArray(data=list(msg.position))),
                             topics.sample_qos())
    _serve(node)


def measure(count: int = 2000, domain_id: int | None = None, executor: str = "events") -> dict:
    """Round trips (ms) through an echo process, in an isolated domain (a free one unless given), both
    sides on ``executor``."""
    from vsc_ros.orchestration.domain import reserved_domain

    with reserved_domain(domain_id, environ={}) as domain:
        return _measure(count, domain, executor)


def _measure(count: int, domain_id: int, executor: str) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               VSC_ROS_EXECUTOR=executor)
    echo = subprocess.Popen([sys.executable, "-m", "vsc_ros.bench.pingpong", "echo"], env=env)
    saved = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "VSC_ROS_EXECUTOR")}
    os.environ.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                      VSC_ROS_EXECUTOR=executor)
    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from vsc_ros.ros import interface as topics
    from vsc_ros.ros.runtime import make_executor

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("pingpong", context=context)
    try:
        spinner = make_executor(context=context)
    except BaseException:   # the echo process must not outlive this call
        echo.terminate()
        echo.wait(timeout=10)
        raise
    spinner.add_node(node)
    answers = []
    node.create_subscription(Float64MultiArray, "pong", lambda msg: answers.append(time.perf_counter()),
                             topics.sample_qos())
    publisher = node.create_publisher(JointState, "ping", topics.sample_qos())
    try:
        deadline = time.monotonic() + 20
        while publisher.get_subscription_count() == 0 or node.count_publishers("pong") == 0:
            spinner.spin_once(timeout_sec=0.05)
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
                spinner.spin_once(timeout_sec=1.0)
            rtts.append((answers[0] - sent) * 1e3)
        # the first round trips still settle discovery
        return {"round_trips": count, "executor": executor, **summary(rtts[50:], (50, 99))}
    finally:
        spinner.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
        echo.terminate()
        echo.wait(timeout=10)
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def _echo_controller() -> None:
    """Answers each joint_states with a zero effort_command of the same stamp; offers a reference topic."""
    import rclpy
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from vsc_ros.ros import interface as topics

    rclpy.init()
    node = rclpy.create_node("echo_controller")
    commands = node.create_publisher(JointState, topics.EFFORT_COMMAND, topics.realtime_input_qos())
    node.create_publisher(JointTrajectory, topics.REFERENCE, topics.reference_qos())  # the plant waits for one

    def answer(state):
        command = JointState(name=list(state.name), effort=[0.0] * len(state.name),
                             position=[0.0] * len(state.name), velocity=[0.0] * len(state.name))
        command.header.stamp = state.header.stamp
        commands.publish(command)

    node.create_subscription(JointState, topics.JOINT_STATES, answer, topics.realtime_input_qos())
    _serve(node)


def plant_with_echo(duration: float = 10.0, domain_id: int | None = None, executor: str = "events") -> dict:
    """Timing report of plant_sim (realtime, tvsc_two_link) driven by :func:`_echo_controller`."""
    from vsc_ros.orchestration.domain import reserved_domain

    with reserved_domain(domain_id, environ={}) as domain:
        return _plant_with_echo(duration, domain, executor)


def _plant_with_echo(duration: float, domain_id: int, executor: str) -> dict:
    import signal

    from vsc_ros.scenarios.files import scenario_path

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               VSC_ROS_EXECUTOR=executor, **{protocol.VARIABLE: protocol.STDOUT})   # reports read from stdout
    echo = subprocess.Popen([sys.executable, "-m", "vsc_ros.bench.pingpong", "echo-controller"], env=env)
    try:
        plant = subprocess.run([sys.executable, "-m", "vsc_ros.ros.nodes.plant_sim", "--ros-args", "--params-file",
                                str(scenario_path("tvsc_two_link")), "-p", "mode:=realtime",
                                "-p", f"duration:={float(duration)}"],
                               env=env, capture_output=True, text=True, timeout=duration + 60)
    finally:
        echo.send_signal(signal.SIGINT)
        echo.wait(timeout=10)
    for record in protocol.reports(plant.stdout):
        return record["timing"]
    raise RuntimeError(f"plant_sim gave no report: {plant.stderr.strip()[-300:]}")


if __name__ == "__main__":
    if sys.argv[1:] == ["echo"]:
        _echo()
    elif sys.argv[1:] == ["echo-controller"]:
        _echo_controller()
