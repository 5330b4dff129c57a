"""The loop's JointState CDR codec (vsc_ros.ros.messages.JointStateCodec) against rclpy's own serialization."""
import math

import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from vsc_ros.ros.messages import JointStateCodec

CASES = [(["joint1", "joint2"], [0.1, 0.2], [1.5, -2.0], [3.0, 4.0]),
         (["a", "bcd", "efghij"], [1.0, 2.0, 3.0], [], [5.0, 6.0, 7.0]),
         (["puma_joint1"], [], [], []), ([], [], [], []),
         (["joint1", "joint2"], [math.nan, -math.inf], [1e300, -0.0], [5e-324, 2.0])]


def message(names, position, velocity, effort, frame_id=""):
    msg = JointState(name=names, position=position, velocity=velocity, effort=effort)
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = 1797706680, 912918849, frame_id
    return msg


@pytest.mark.parametrize("names,position,velocity,effort", CASES)
def test_encoded_bytes_are_the_message_rclpy_reads(names, position, velocity, effort):
    encoded = JointStateCodec(names).encode(1797706680 * 10**9 + 912918849, position, velocity, effort)
    decoded = deserialize_message(encoded, JointState)
    expected = message(names, position, velocity, effort)
    assert list(decoded.name) == names and decoded.header == expected.header
    for field in ("position", "velocity", "effort"):   # NaN != NaN: compared by bits
        assert [v.hex() for v in getattr(decoded, field)] == [v.hex() for v in getattr(expected, field)], field


@pytest.mark.parametrize("names,position,velocity,effort", CASES)
@pytest.mark.parametrize("frame_id", ["tvsc_controller#1", "tvsc_controller_standby#12", "ab#3", "x"])
def test_a_frame_id_is_encoded_as_rclpy_would(names, position, velocity, effort, frame_id):
    """A hot-standby pair's command tag: every length modulo 4 shifts the doubles' alignment differently."""
    encoded = JointStateCodec(names).encode(1797706680 * 10**9 + 912918849, position, velocity, effort, frame_id)
    decoded = deserialize_message(encoded, JointState)
    assert decoded.header.frame_id == frame_id and list(decoded.name) == names
    for field, values in (("position", position), ("velocity", velocity), ("effort", effort)):
        assert [v.hex() for v in getattr(decoded, field)] == [v.hex() for v in values], field


@pytest.mark.parametrize("names,position,velocity,effort", CASES)
@pytest.mark.parametrize("codec_names", [["joint1", "joint2"], ["other"]])
def test_decoding_rclpy_bytes_gives_every_field(names, position, velocity, effort, codec_names):
    codec = JointStateCodec(codec_names)
    for frame_id in ("", "base_link"):
        view = codec.decode(serialize_message(message(names, position, velocity, effort, frame_id)))
        assert list(view.name) == names and view.header.frame_id == frame_id
        assert (view.header.stamp.sec, view.header.stamp.nanosec) == (1797706680, 912918849)
        for field, values in (("position", position), ("velocity", velocity), ("effort", effort)):
            assert [v.hex() for v in getattr(view, field)] == [v.hex() for v in values], field


def test_one_codec_reads_a_stream_of_states_as_rclpy_does():
    """decode keeps the layout of the last state of its names (its one-unpack path): a stream that keeps the
    layout, then changes size, frame_id, names or stamp, read by one codec, field for field as rclpy reads it."""
    codec = JointStateCodec(["joint1", "joint2"])
    stream = [(["joint1", "joint2"], [0.1, 0.2], [1.5, -2.0], [3.0, 4.0], ""),
              (["joint1", "joint2"], [0.3, math.nan], [1.0, 2.0], [-1.0, 5e-324], ""),   # the same layout
              (["joint1", "joint2"], [0.3, 0.4], [1.0, 2.0], [], ""),                     # no effort
              (["joint1", "joint2"], [0.3, 0.4], [1.0, 2.0], [7.0, 8.0], "base_link"),
              (["joint2", "joint1"], [0.5, 0.6], [1.0, 2.0], [7.0, 8.0], ""),             # same length, order
              (["joint1", "joint2"], [0.3, 0.4], [1.0, 2.0], [], ""),                     # back to a known one
              (["joint1", "joint2"], [0.3, 0.4], [], [1.0, 2.0], "")]                     # sizes moved, same length
    for k, (names, position, velocity, effort, frame_id) in enumerate(stream * 2):
        msg = message(names, position, velocity, effort, frame_id)
        msg.header.stamp.sec = 1797706680 + k
        view = codec.decode(serialize_message(msg))
        expected = deserialize_message(serialize_message(msg), JointState)
        assert list(view.name) == list(expected.name) and view.header.frame_id == expected.header.frame_id, k
        assert (view.header.stamp.sec, view.header.stamp.nanosec) == (expected.header.stamp.sec,
                                                                      expected.header.stamp.nanosec), k
        for field in ("position", "velocity", "effort"):
            assert [v.hex() for v in getattr(view, field)] == [v.hex() for v in getattr(expected, field)], (k, field)


def test_bytes_that_are_no_joint_state_are_refused():
    good = serialize_message(message(["joint1"], [1.0], [2.0], [3.0]))
    for bad in (b"", b"\x00\x01\x00\x00\x01", good[:30], b"\x00\x00\x00\x00" + good[4:]):
        with pytest.raises(ValueError):
            JointStateCodec(["joint1"]).decode(bad)


# --- trajectory_msgs/JointTrajectory: the controller's reference chunks ----------------------------------
def trajectory(names, points, frame_id=""):
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory(joint_names=names)
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = 1797706680, 912918849, frame_id
    for index, (positions, velocities, accelerations, effort) in enumerate(points):
        msg.points.append(JointTrajectoryPoint(positions=positions, velocities=velocities,
                                               accelerations=accelerations, effort=effort,
                                               time_from_start=Duration(sec=index // 3, nanosec=7 * index + 1)))
    return msg


TRAJECTORIES = [
    (["joint1", "joint2"], [([1.0, 2.0], [0.1, 0.2], [0.3, 0.4], [])] * 20),
    (["a", "bcd", "efghij"], [([1.0, 2.0, 3.0], [], [], [])] * 3),                  # positions only
    (["j"], [([0.5], [1.5], [], [9.0]), ([], [], [], []), ([-0.0], [], [2.0], [])]),  # mixed: refused later, read now
    (["joint1", "joint2"], [([math.nan, -math.inf], [1e300, 5e-324], [], [])]),
    (["joint1"], []), ([], []),
]


@pytest.mark.parametrize("names,points", TRAJECTORIES)
@pytest.mark.parametrize("frame_id", ["", "x", "ab#", "base_link"])
def test_decoding_a_joint_trajectory_gives_what_rclpy_reads(names, points, frame_id):
    """Every length of frame_id and name modulo 4, empty and non-empty sequences: each shifts the alignment."""
    from trajectory_msgs.msg import JointTrajectory

    from vsc_ros.ros.messages import decode_joint_trajectory

    data = serialize_message(trajectory(names, points, frame_id))
    view, expected = decode_joint_trajectory(data), deserialize_message(data, JointTrajectory)
    assert view.joint_names == list(expected.joint_names) and view.header.frame_id == frame_id
    assert (view.header.stamp.sec, view.header.stamp.nanosec) == (1797706680, 912918849)
    assert len(view.points) == len(expected.points)
    for got, want in zip(view.points, expected.points):
        assert (got.time_from_start.sec, got.time_from_start.nanosec) == (want.time_from_start.sec,
                                                                          want.time_from_start.nanosec)
        for field in ("positions", "velocities", "accelerations", "effort"):
            assert [v.hex() for v in getattr(got, field)] == [v.hex() for v in getattr(want, field)], field


def test_a_decoded_chunk_becomes_the_same_trajectory_as_the_rclpy_message():
    from trajectory_msgs.msg import JointTrajectory

    from vsc_ros.ros.messages import decode_joint_trajectory, trajectory_from_message

    points = [([0.1 * k, -0.2 * k], [1.0, k / 3], [0.5, -k / 7], []) for k in range(20)]
    data = serialize_message(trajectory(["joint2", "joint1"], points))
    ours = trajectory_from_message(decode_joint_trajectory(data), ["joint1", "joint2"])
    theirs = trajectory_from_message(deserialize_message(data, JointTrajectory), ["joint1", "joint2"])
    for field in ("times_ns", "positions", "velocities", "accelerations"):
        assert getattr(ours, field).tobytes() == getattr(theirs, field).tobytes(), field
    assert ours.positions[3].tolist() == [-0.2 * 3, 0.1 * 3]   # reordered to the controller's joints


def test_bytes_that_are_no_joint_trajectory_are_refused():
    from vsc_ros.ros.messages import decode_joint_trajectory

    good = serialize_message(trajectory(["joint1"], [([1.0], [2.0], [], [])] * 4))
    for bad in (b"", b"\x00\x01\x00\x00\x01", good[:40], b"\x00\x00\x00\x00" + good[4:]):
        with pytest.raises(ValueError, match="not"):
            decode_joint_trajectory(bad)


ENCODED_TRAJECTORIES = [
    (["joint1", "joint2"], [[0.1 * k, -0.2 * k] for k in range(20)]),
    (["a", "bcd", "efghij"], [[1.0, 2.0, 3.0]] * 3),       # odd joint counts shift the doubles' alignment
    (["j"], [[0.5], [math.nan], [-0.0], [5e-324], [1e300]]),
    (["joint1"], []), ([], []),
]


@pytest.mark.parametrize("names,positions", ENCODED_TRAJECTORIES)
def test_encoded_chunk_bytes_are_the_message_rclpy_serializes(names, positions):
    """The trajectory node's raw chunks (issue 16) are what rclpy reads back as the message it would have
    built, and byte for byte what it serializes except padding (zero in ours; rclpy's buffer can also be
    longer than what it wrote)."""
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from vsc_ros.ros.messages import encode_joint_trajectory

    velocities = [[v + 1.0 for v in row] for row in positions]
    accelerations = [[-v for v in row] for row in positions]
    times = [k * 1_000_000 + 3_000_000_007 * (k % 2) for k in range(len(positions))]
    data = encode_joint_trajectory(names, 1797706680 * 10**9 + 912918849, times, positions, velocities, accelerations)
    expected = JointTrajectory(joint_names=names, points=[
        JointTrajectoryPoint(positions=q, velocities=v, accelerations=a,
                             time_from_start=Duration(sec=t // 10**9, nanosec=t % 10**9))
        for q, v, a, t in zip(positions, velocities, accelerations, times)])
    expected.header.stamp.sec, expected.header.stamp.nanosec = 1797706680, 912918849
    decoded = deserialize_message(data, JointTrajectory)
    assert list(decoded.joint_names) == names and decoded.header == expected.header
    assert len(decoded.points) == len(expected.points)
    for got, want in zip(decoded.points, expected.points):
        assert got.time_from_start == want.time_from_start and not len(got.effort)
        for field in ("positions", "velocities", "accelerations"):
            assert [v.hex() for v in getattr(got, field)] == [v.hex() for v in getattr(want, field)], field
    reference = serialize_message(expected)
    assert len(reference) >= len(data)
    differing = [i for i in range(len(data)) if data[i] != reference[i]]
    assert all(data[i] == 0 for i in differing), differing[:10]   # only padding may differ


def test_a_chunk_with_a_wrong_number_of_values_is_refused():
    from vsc_ros.ros.messages import encode_joint_trajectory

    with pytest.raises(ValueError, match="2 joints"):
        encode_joint_trajectory(["joint1", "joint2"], 0, [0], [[1.0]], [[1.0, 2.0]], [[1.0, 2.0]])


@pytest.mark.parametrize("frame_id", ["", "x", "tvsc_controller#1", "tvsc_controller_standby#12"])
def test_a_command_tag_is_read_from_the_bytes_as_rclpy_reads_it(frame_id):
    """A hot-standby pair reads the other's command tags from the raw command (header only)."""
    from vsc_ros.ros.messages import stamp_and_frame_id

    data = serialize_message(message(["joint1", "joint2"], [0.0, 0.0], [], [1.0, 2.0], frame_id))
    assert stamp_and_frame_id(data) == (1797706680 * 10**9 + 912918849, frame_id)
    for bad in (b"", b"\x00\x01\x00\x00\x01", b"\x00\x00\x00\x00" + data[4:]):
        with pytest.raises(ValueError):
            stamp_and_frame_id(bad)
