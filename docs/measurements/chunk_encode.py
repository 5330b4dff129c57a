"""How the chunk-encoding figure of docs/measurements/README.md was printed: one 20-point reference chunk of
tvsc_two_link, as the
trajectory node published it before (an rclpy JointTrajectory built point by point, then serialized, as
rclpy's publish does) and now (``messages.reference_chunk_bytes``: its CDR bytes, published raw).

    .venv/bin/python docs/measurements/chunk_encode.py
"""
import timeit

from builtin_interfaces.msg import Duration
from rclpy.serialization import serialize_message
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from vsc_ros import scenarios
from vsc_ros.core.reference import reference_points
from vsc_ros.ros.messages import ns_to_stamp, reference_chunk_bytes

reference = scenarios.build_reference(scenarios.load("tvsc_two_link"), 2)
names, start_ns, period_s = ["joint1", "joint2"], 1_797_706_680_912_918_849, 1e-3


def as_message():
    samples, positions, velocities, accelerations = reference_points(reference, 1000, 20, period_s)
    points = []
    for k, q, q_dot, q_ddot in zip(samples.tolist(), positions.tolist(), velocities.tolist(), accelerations.tolist()):
        sec, nanosec = divmod(k * 1_000_000, 1_000_000_000)
        points.append(JointTrajectoryPoint(positions=q, velocities=q_dot, accelerations=q_ddot,
                                           time_from_start=Duration(sec=sec, nanosec=nanosec)))
    trajectory = JointTrajectory(joint_names=names, points=points)
    ns_to_stamp(start_ns, trajectory.header.stamp)
    return serialize_message(trajectory)


count = 300
for _ in range(2):   # interleaved rounds: the second is the one to read
    message_us = timeit.timeit(as_message, number=count) / count * 1e6
    bytes_us = timeit.timeit(lambda: reference_chunk_bytes(reference, names, start_ns, 1000, 20, period_s),
                             number=count) / count * 1e6
    points_us = timeit.timeit(lambda: reference_points(reference, 1000, 20, period_s), number=count) / count * 1e6
print(f"20-point chunk: rclpy message + serialize {message_us:.0f} us; CDR bytes {bytes_us:.0f} us "
      f"(of which the reference points {points_us:.0f} us)")
