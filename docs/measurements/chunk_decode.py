"""How the reference-chunk figures of docs/measurements/README.md were printed: a 20-point JointTrajectory (as
trajectory_publisher
sends it) taken by rclpy's deserialize_message or by messages.decode_joint_trajectory, each then converted by
trajectory_from_message (what the controller does with every chunk).

    .venv/bin/python docs/measurements/chunk_decode.py
"""
import timeit

from builtin_interfaces.msg import Duration
from rclpy.serialization import deserialize_message, serialize_message
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from vsc_ros.ros.messages import decode_joint_trajectory, trajectory_from_message

msg = JointTrajectory(joint_names=["joint1", "joint2"])
for i in range(20):
    msg.points.append(JointTrajectoryPoint(positions=[0.1 * i, 2.0], velocities=[0.1, 0.2], accelerations=[0.3, 0.4],
                                           time_from_start=Duration(sec=0, nanosec=i * 1_000_000)))
data, names, n = serialize_message(msg), ["joint1", "joint2"], 2000
for label, take in (("rclpy deserialize_message + trajectory_from_message",
                     lambda: trajectory_from_message(deserialize_message(data, JointTrajectory), names)),
                    ("decode_joint_trajectory + trajectory_from_message",
                     lambda: trajectory_from_message(decode_joint_trajectory(data), names)),
                    ("decode_joint_trajectory alone", lambda: decode_joint_trajectory(data))):
    print(f"{label}: {timeit.timeit(take, number=n) / n * 1e6:.0f} us per chunk")
