"""The controller's reference buffer (:mod:`vsc_ros.ros.reference_buffer`) without a node: chunks as the CDR
bytes rclpy's own serializer makes of a ``trajectory_msgs/JointTrajectory``, the expected samples worked by hand
(positions only: a point's own values at its time, linear in between)."""
from __future__ import annotations

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from rclpy.serialization import serialize_message
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from vsc_ros.ros.reference_buffer import ReferenceBuffer

JOINTS = ("joint1", "joint2")
MS = 1_000_000


def chunk(origin_ns: int, offsets_ms, positions, names=JOINTS) -> bytes:
    msg = JointTrajectory(joint_names=list(names))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(origin_ns, 1_000_000_000)
    for offset, position in zip(offsets_ms, positions):
        sec, nanosec = divmod(offset * MS, 1_000_000_000)
        msg.points.append(JointTrajectoryPoint(positions=[float(p) for p in position],
                                               time_from_start=Duration(sec=sec, nanosec=nanosec)))
    return serialize_message(msg)


@pytest.fixture
def buffer():
    said = {"rejected": [], "origins": []}
    held = ReferenceBuffer(JOINTS, said["rejected"].append, said["origins"].append)
    held.said = said
    return held


def test_chunks_wait_in_the_queue_until_taken_then_a_newer_one_replaces_from_its_first_point(buffer):
    buffer.queue(chunk(0, [0, 1, 2, 3], [[0, 0], [1, 10], [2, 20], [3, 30]]))
    buffer.queue(chunk(0, [2, 3, 4], [[5, 50], [6, 60], [7, 70]]))
    assert buffer.pending and buffer.trajectory is None and buffer.sample(1 * MS) is None   # nothing taken yet
    buffer.take()
    assert not buffer.pending
    q, q_dot, q_ddot = buffer.sample(1 * MS)      # the first chunk's point
    assert q.tolist() == [1.0, 10.0] and q_dot.tolist() == [0.0, 0.0] and q_ddot.tolist() == [0.0, 0.0]
    assert buffer.sample(2 * MS)[0].tolist() == [5.0, 50.0]   # the second chunk's from its first point on
    assert buffer.sample(4 * MS)[0].tolist() == [7.0, 70.0]
    assert buffer.sample(1_500_000)[0].tolist() == [3.0, 30.0]   # halfway from (1, 10) to (5, 50)
    assert buffer.sample(5 * MS) is None and buffer.span() == "0.000-0.004"
    assert buffer.said == {"rejected": [], "origins": [0]}   # one origin, announced once


def test_uncovered_states_are_counted_by_why(buffer):
    assert buffer.reference_for(0) == (None, "no reference received yet")
    buffer.queue(chunk(10 * MS, [0, 1], [[0, 0], [1, 1]]))
    reference, why = buffer.reference_for(10 * MS)   # taken in because it may cover the state
    assert why is None and reference[0].tolist() == [0.0, 0.0]
    assert buffer.reference_for(9 * MS) == (None, "the reference covers 0.010-0.011 s")
    assert buffer.reference_for(12 * MS)[0] is None
    assert buffer.uncovered == {"before_start": 1, "after_end": 1, "none_yet": 1}
    # the hold policy: the position of the end nearest the state, at rest
    assert [v.tolist() for v in buffer.held_at_end(12 * MS)] == [[1.0, 1.0], [0.0, 0.0], [0.0, 0.0]]
    assert buffer.held_at_end(9 * MS)[0].tolist() == [0.0, 0.0]


def test_a_bad_chunk_is_rejected_in_one_line_and_the_held_trajectory_stays(buffer):
    buffer.queue(chunk(0, [0, 1], [[0, 0], [1, 1]]))
    buffer.queue(b"\x00\x01\x00\x00 not a trajectory")
    buffer.queue(chunk(0, [1, 2], [[9, 9], [9, 9]], names=("joint1", "elbow")))
    buffer.queue(chunk(0, [1, 2], [[float("nan"), 0], [0, 0]]))
    buffer.take()
    assert len(buffer.said["rejected"]) == 3 and all("\n" not in text for text in buffer.said["rejected"])
    assert buffer.said["rejected"][1].count("elbow") and buffer.said["rejected"][2].count("NaN")
    assert buffer.sample(1 * MS)[0].tolist() == [1.0, 1.0] and buffer.span() == "0.000-0.001"


def test_points_before_the_last_answered_state_are_dropped_and_a_new_origin_is_announced(buffer):
    buffer.queue(chunk(0, [0, 1, 2, 3], [[0, 0], [1, 1], [2, 2], [3, 3]]))
    buffer.take(answered_ns=2 * MS)
    assert buffer.sample(1 * MS) is None and buffer.span() == "0.002-0.003"   # from the point at or just before
    buffer.queue(chunk(5 * MS, [0, 1], [[4, 4], [5, 5]]))
    buffer.take_for(2 * MS, answered_ns=2 * MS)   # the held trajectory covers it: the chunk stays queued
    assert buffer.pending and buffer.said["origins"] == [0]
    buffer.take_for(5 * MS, answered_ns=2 * MS)
    assert not buffer.pending and buffer.said["origins"] == [0, 5 * MS]
    np.testing.assert_array_equal(buffer.sample(5 * MS)[0], [4.0, 4.0])
