"""Messages in and out of the nodes: checks that turn a message's fields into numpy arrays (or say what
is wrong), stamps, joint order, a JointTrajectory as a :class:`SampledTrajectory`, the CDR codecs (the
rejected ones are counted by :class:`vsc_ros.ros.diagnostics.RejectCounter`).

Importable without rclpy (analysis reads the same messages decoded by mcap_ros2): messages are used
by attribute access only.
"""
from __future__ import annotations

import math
import struct
from typing import Sequence

import numpy as np

from vsc_ros.core.models.base import joint_index
from vsc_ros.core.reference import SampledTrajectory
from vsc_ros.ros.interface import stamp_to_ns


def ns_to_stamp(ns: int, stamp) -> None:
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)


def joint_order(joint_names: Sequence[str], names) -> np.ndarray | None:
    """Indices that put a message's joints (``names``) in the order ``joint_names``; ``None`` when they
    already are.

    ValueError (from :func:`vsc_ros.core.models.base.joint_index`) names unknown, missing or duplicate joints.
    """
    if names == joint_names:   # a decoded state's names against a model's (both tuples): no lists built
        return None
    names = list(names)
    return None if names == list(joint_names) else joint_index(joint_names, names)


def finite_vector(values, expected: int, what: str) -> np.ndarray:
    """``values`` as a float array of length ``expected``; ValueError naming what is wrong.

    On the per-sample path: for a handful of joints, ``math.isfinite`` over the message's own sequence
    costs a fraction of numpy's reductions.
    """
    if len(values) != expected:
        raise ValueError(f"{what} has {len(values)} values, expected {expected}")
    try:
        finite = all(map(math.isfinite, values))
    except TypeError:
        raise ValueError(f"{what} is not a list of numbers: {list(values)!r}") from None
    if not finite:
        raise ValueError(f"{what} contains NaN or Inf: {list(values)}")
    return np.array(values, dtype=float)


def state_vectors(msg, joint_names: Sequence[str]) -> tuple[np.ndarray, np.ndarray | None]:
    """A JointState's positions and velocities (None when it has none) in the order ``joint_names``; ValueError
    naming what is wrong (joints, sizes, NaN/Inf)."""
    n = len(joint_names)
    order = joint_order(joint_names, msg.name)
    q = finite_vector(msg.position, n, "position")
    q_dot = finite_vector(msg.velocity, n, "velocity") if len(msg.velocity) > 0 else None
    if order is not None:
        q = q[order]
        q_dot = None if q_dot is None else q_dot[order]
    return q, q_dot


def finite_matrix(rows, expected: int, what: str) -> np.ndarray:
    """A sequence of ``expected``-long rows (e.g. a trajectory's points) as a (len, expected) float array."""
    lengths = {len(row) for row in rows}
    if lengths != {expected}:
        bad = next(i for i, row in enumerate(rows) if len(row) != expected)
        raise ValueError(f"{what} of point {bad} has {len(rows[bad])} values, expected {expected}")
    array = np.array(rows, dtype=float).reshape(len(rows), expected)
    if not np.isfinite(array).all():
        bad = int(np.nonzero(~np.isfinite(array).all(axis=1))[0][0])
        raise ValueError(f"{what} of point {bad} contain NaN or Inf: {array[bad].tolist()}")
    return array


def point_derivatives(points, field: str, expected: int) -> np.ndarray | None:
    """Velocities or accelerations of trajectory points: on every point (``expected`` values each) or on none
    (``None``); ValueError otherwise."""
    given = [len(getattr(p, field)) > 0 for p in points]
    if not any(given):
        return None
    if not all(given):
        raise ValueError(f"{field} on {sum(given)} of {len(points)} points: give them on every point or none")
    return finite_matrix([getattr(p, field) for p in points], expected, field)


def trajectory_from_message(msg, joint_names: Sequence[str]) -> SampledTrajectory:
    """A JointTrajectory-shaped message as a :class:`SampledTrajectory` in the order ``joint_names``.

    Attribute access only (an rclpy message or one decoded by mcap_ros2). Point time =
    ``header.stamp + time_from_start`` (integer ns). ValueError naming what is wrong: no points, joint
    names, sizes, NaN/Inf, derivatives on only some points, times that do not increase.
    """
    if not msg.points:
        raise ValueError("trajectory has no points")
    n = len(joint_names)
    order = joint_order(joint_names, msg.joint_names)
    origin = stamp_to_ns(msg.header.stamp)
    times = [origin + p.time_from_start.sec * 1_000_000_000 + p.time_from_start.nanosec for p in msg.points]
    positions = finite_matrix([p.positions for p in msg.points], n, "positions")
    velocities = point_derivatives(msg.points, "velocities", n)
    accelerations = point_derivatives(msg.points, "accelerations", n)
    if order is not None:
        positions = positions[:, order]
        velocities = None if velocities is None else velocities[:, order]
        accelerations = None if accelerations is None else accelerations[:, order]
    return SampledTrajectory(times, positions, velocities, accelerations)


def reference_chunk_bytes(reference, joint_names, start_ns: int, first: int, count: int, period_s: float) -> bytes:
    """The analytic ``reference`` at control samples first ... first + count - 1 as the CDR bytes of a
    trajectory_msgs/JointTrajectory (:func:`encode_joint_trajectory`): point time = ``header.stamp`` (the run's
    t_0, ``start_ns``) + ``time_from_start`` (k Ts). Shared by ``trajectory_publisher`` and ``vsc_manager``,
    published raw: an rclpy message and its serialization cost about 0.4 ms a chunk, these bytes 0.15 ms
    (``docs/measurements/chunk_encode.py``)."""
    from vsc_ros.core.reference import reference_points

    period_ns = int(round(period_s * 1e9))
    samples, positions, velocities, accelerations = reference_points(reference, first, count, period_s)
    return encode_joint_trajectory(joint_names, start_ns, [k * period_ns for k in samples.tolist()],
                                   positions.tolist(), velocities.tolist(), accelerations.tolist())


# --- sensor_msgs/JointState as CDR bytes, for the loop's raw publishers and subscriptions -------------------
#: the little-endian plain-CDR encapsulation header every ROS 2 message starts with
_CDR_LE = b"\x00\x01\x00\x00"
#: an empty std_msgs/Header frame_id in CDR: its length (1, the NUL) and the NUL
_EMPTY_FRAME_ID = b"\x01\x00\x00\x00\x00"


def _cdr_header(data: bytes):
    """A message's body (after the encapsulation header) and its std_msgs/Header: (body, header view, offset
    after the header). Offsets count from the body's start, as CDR alignment does."""
    if bytes(data[:4]) != _CDR_LE:
        raise ValueError("not little-endian CDR")
    body = memoryview(data)[4:]
    sec, nanosec, length = struct.unpack_from("<iII", body, 0)
    offset = 12 + length
    header = _Header()
    header.stamp = _Stamp()
    header.stamp.sec, header.stamp.nanosec = sec, nanosec
    header.frame_id = bytes(body[12:offset - 1]).decode()
    return body, header, offset


def _cdr_strings(body, offset: int) -> tuple[list, int]:
    """A sequence of strings at ``offset`` (a 4-aligned uint32 count; each string a 4-aligned uint32 length with
    its NUL, then its bytes): (the strings, the offset after them)."""
    offset += -offset % 4
    (count,) = struct.unpack_from("<I", body, offset)
    offset += 4
    strings = []
    for _ in range(count):
        offset += -offset % 4
        (size,) = struct.unpack_from("<I", body, offset)
        strings.append(bytes(body[offset + 4:offset + 3 + size]).decode())
        offset += 4 + size
    return strings, offset


def _cdr_doubles(body, offset: int) -> tuple[tuple, int]:
    """A sequence of float64 at ``offset`` (a 4-aligned uint32 count, then, when not empty, 8-aligned doubles):
    (the values, the offset after them)."""
    offset += -offset % 4
    (count,) = struct.unpack_from("<I", body, offset)
    offset += 4
    if not count:
        return (), offset
    offset += -offset % 8
    return struct.unpack_from(f"<{count}d", body, offset), offset + 8 * count


def stamp_and_frame_id(data: bytes) -> tuple[int, str]:
    """``header.stamp`` (ns) and ``header.frame_id`` of the CDR bytes of any message that starts with a
    std_msgs/Header (a hot-standby pair reads the other's command tags so, without building the message);
    ValueError on bytes that hold none."""
    try:
        _, header, _ = _cdr_header(data)
    except (struct.error, UnicodeDecodeError) as error:
        raise ValueError(f"no std_msgs/Header: {error}") from None
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec, header.frame_id


def _cdr_string_sequence(strings) -> bytes:
    """A sequence of strings as CDR bytes (:func:`_cdr_strings` reads it), for a block that starts at a 4-aligned
    offset (both messages written here put it at 16: stamp, empty frame_id); no padding after the last string."""
    out = bytearray(struct.pack("<I", len(strings)))
    for string in strings:
        out += b"\x00" * (-len(out) % 4)
        raw = string.encode() + b"\x00"
        out += struct.pack("<I", len(raw)) + raw
    return bytes(out)


class _Stamp:
    __slots__ = ("sec", "nanosec")


class _Header:
    __slots__ = ("stamp", "frame_id")


class JointStateView:
    """A JointState decoded from CDR bytes (:class:`JointStateCodec`): the attributes the nodes read
    (``header.stamp.sec/nanosec``, ``header.frame_id``, ``name``, ``position``, ``velocity``, ``effort``; the
    sequences as tuples), so a node checks it exactly as an rclpy message."""

    __slots__ = ("header", "name", "position", "velocity", "effort")


class JointStateCodec:
    """sensor_msgs/JointState to and from its CDR bytes (what ``rclpy.serialization`` makes of it; tested bit
    for value against it: its padding bytes are zero where Fast CDR leaves whatever was in memory) without rclpy's
    conversion to and from a Python message object.

    On the 1 kHz loop a publish of an rclpy message converts every field to C and serializes it there, and a
    take builds a Python message: measured here, publishing the bytes instead saves about a third of a
    publish's CPU. The joint names are encoded once (``names``); :meth:`decode` reads any JointState, and
    reuses the names it last saw when the bytes of the name block are the same.
    """

    def __init__(self, names: Sequence[str]):
        self.names = list(names)
        self._names_block = _cdr_string_sequence(self.names)
        self._last_names = (self._names_block, tuple(self.names))
        # stamp (8) + empty frame_id (length 1, NUL, 3 padding bytes) = 16 bytes, then the names at offset 16
        self._prefix_end = 16 + len(self._names_block)
        self._formats: dict[tuple, object] = {}
        self._names_tuple = tuple(self.names)
        self._whole: dict[tuple, struct.Struct] = {}   # sizes -> the struct of a whole message without frame_id
        # the layout of the last message decoded that had these names and no frame_id (the plant's states):
        # (its length, its struct from the start, its three sizes), read in one unpack by decode's fast path
        self._known: tuple[int, struct.Struct, tuple] | None = None

    def _format(self, sizes: tuple, prefix_end: int | None = None) -> object:
        """The struct after the names for sequences of ``sizes``, with CDR alignment (4 for a length, 8 for
        a double) counted from the end of the encapsulation header (the names end at ``prefix_end``)."""
        prefix_end = self._prefix_end if prefix_end is None else prefix_end
        fmt = self._formats.get((sizes, prefix_end))
        if fmt is None:
            offset, parts = prefix_end, ["<"]
            for size in sizes:
                pad = -offset % 4
                parts.append(f"{pad}xI")
                offset += pad + 4
                if size:
                    pad = -offset % 8
                    parts.append(f"{pad}x{size}d")
                    offset += pad + 8 * size
            fmt = self._formats[(sizes, prefix_end)] = struct.Struct("".join(parts))
        return fmt

    def encode(self, stamp_ns: int, position, velocity, effort, frame_id: str = "") -> bytes:
        """The CDR bytes of a JointState of these names, ``frame_id`` (a hot-standby pair's command tag;
        empty by default), the three sequences (floats)."""
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        sizes = (len(position), len(velocity), len(effort))
        if frame_id:
            raw = frame_id.encode() + b"\x00"
            header = struct.pack("<iII", sec, nanosec, len(raw)) + raw
            header += b"\x00" * (-len(header) % 4)
            fmt = self._format(sizes, len(header) + len(self._names_block))
        else:   # the loop's case: the whole message in one pack (encapsulation, stamp, empty frame_id, names, data)
            whole = self._whole.get(sizes)
            if whole is None:
                whole = self._whole[sizes] = struct.Struct(
                    f"<4siII4x{len(self._names_block)}s" + self._format(sizes).format.removeprefix("<"))
            return whole.pack(_CDR_LE, sec, nanosec, 1, self._names_block, sizes[0], *position, sizes[1], *velocity,
                              sizes[2], *effort)
        return b"".join((_CDR_LE, header, self._names_block, fmt.pack(len(position), *position, len(velocity),
                                                                       *velocity, len(effort), *effort)))

    def decode(self, data: bytes) -> JointStateView:
        """Any JointState's CDR bytes as a :class:`JointStateView`; ValueError on bytes that are not one.

        Bytes laid out as the last state of these names with an empty frame_id (every state of a run) are read in
        one unpack (1.6 against 5.0 us field by field, timeit here); any other goes field by field."""
        known = self._known
        if known is not None and len(data) == known[0] and data[:4] == _CDR_LE and data[12:17] == _EMPTY_FRAME_ID \
                and data[20:self._prefix_end + 4] == self._names_block:
            values = known[1].unpack_from(data)
            sizes = known[2]
            first, second = 3 + sizes[0], 4 + sizes[0] + sizes[1]
            if (values[2], values[first], values[second]) == sizes:
                header = _Header()
                header.stamp = _Stamp()
                header.stamp.sec, header.stamp.nanosec = values[0], values[1]
                header.frame_id = ""
                view = JointStateView()
                view.header = header
                view.name = self._names_tuple
                view.position, view.velocity, view.effort = (values[3:first], values[first + 1:second],
                                                             values[second + 1:])
                return view
        view = self._decode_fields(data)
        if view.name == self._names_tuple and view.header.frame_id == "":
            sizes = (len(view.position), len(view.velocity), len(view.effort))
            after_names = self._format(sizes)
            layout = struct.Struct(f"<4xiI8x{len(self._names_block)}x" + after_names.format.removeprefix("<"))
            self._known = (4 + self._prefix_end + after_names.size, layout, sizes)
        return view

    def _decode_fields(self, data: bytes) -> JointStateView:
        try:
            body, header, offset = _cdr_header(data)
            offset += -offset % 4
            block, names = self._last_names
            if bytes(body[offset:offset + len(block)]) == block:
                offset += len(block)
            else:
                start = offset
                decoded, offset = _cdr_strings(body, offset)
                names = tuple(decoded)
                self._last_names = (bytes(body[start:offset]), names)
            sequences = []
            for _ in range(3):
                values, offset = _cdr_doubles(body, offset)
                sequences.append(values)
        except (struct.error, UnicodeDecodeError) as error:
            raise ValueError(f"not a JointState: {error}") from None
        view = JointStateView()
        view.header = header
        view.name = names
        view.position, view.velocity, view.effort = sequences
        return view


class EffortArrayCodec:
    """std_msgs/Float64MultiArray of one dimension (``label``, size = stride = ``n``, data_offset 0): the
    ros2_control command on ``effort_controller/commands``, as CDR bytes (what ``rclpy.serialization`` makes of
    it; a test holds them equal but for padding, which Fast CDR leaves uninitialised) without rclpy's conversion
    of a message object every period (measured here 3.0 us of the controller's 4.5 us publish of one;
    docs/measurements/2026-12-25-misses.md)."""

    def __init__(self, n: int, label: str = "joints"):
        raw = label.encode() + b"\x00"
        # layout.dim: a sequence of one MultiArrayDimension (label, size, stride), then layout.data_offset, then
        # data's length; offsets count from the end of the encapsulation header, as CDR alignment does
        head = struct.pack("<II", 1, len(raw)) + raw
        head += b"\x00" * (-len(head) % 4)
        head += struct.pack("<IIII", n, n, 0, n)
        head += b"\x00" * (-len(head) % 8 if n else 0)
        self._head = _CDR_LE + head
        self._data = struct.Struct(f"<{n}d")

    def encode(self, values) -> bytes:
        """The CDR bytes of the array holding ``values`` (``n`` floats)."""
        return self._head + self._data.pack(*values)


# --- trajectory_msgs/JointTrajectory as CDR bytes: the trajectory node's chunks, the controller's take ----------
_POINT_FORMATS: dict[tuple[int, int], struct.Struct] = {}


def _point_format(joints: int, offset_mod_8: int) -> struct.Struct:
    """The struct of one JointTrajectoryPoint with ``joints`` positions, velocities and accelerations and no
    effort, starting at a 4-aligned offset that is ``offset_mod_8`` modulo 8."""
    key = (joints, offset_mod_8)
    cached = _POINT_FORMATS.get(key)
    if cached is None:
        offset, parts = offset_mod_8, ["<"]
        for size in (joints, joints, joints, 0):   # positions, velocities, accelerations, effort
            parts.append(f"{-offset % 4}xI")
            offset += -offset % 4 + 4
            if size:
                parts.append(f"{-offset % 8}x{size}d")
                offset += -offset % 8 + 8 * size
        parts.append(f"{-offset % 4}xiI")          # time_from_start
        cached = _POINT_FORMATS[key] = struct.Struct("".join(parts))
    return cached


def encode_joint_trajectory(joint_names, start_ns: int, times_ns, positions, velocities, accelerations) -> bytes:
    """The CDR bytes of a trajectory_msgs/JointTrajectory (as ``rclpy.serialization`` makes them, padding zero):
    ``header.stamp`` = ``start_ns``, empty frame_id, the joint names, one point per entry of ``times_ns``
    (time_from_start, ns) with the positions, velocities and accelerations of that row (lists of floats, one per
    joint) and no effort. The layout is :func:`decode_joint_trajectory`'s."""
    sec, nanosec = divmod(int(start_ns), 1_000_000_000)
    out = bytearray(struct.pack("<iII", sec, nanosec, 1) + b"\x00\x00\x00\x00")   # stamp, frame_id ""
    out += _cdr_string_sequence(joint_names)
    out += b"\x00" * (-len(out) % 4)
    out += struct.pack("<I", len(times_ns))
    joints = len(joint_names)
    for time_ns, q, q_dot, q_ddot in zip(times_ns, positions, velocities, accelerations):
        if not len(q) == len(q_dot) == len(q_ddot) == joints:
            raise ValueError(f"a point has {len(q)}/{len(q_dot)}/{len(q_ddot)} values for {joints} joints")
        fmt = _point_format(joints, len(out) % 8)
        point_sec, point_nanosec = divmod(int(time_ns), 1_000_000_000)
        out += fmt.pack(joints, *q, joints, *q_dot, joints, *q_ddot, 0, point_sec, point_nanosec)
    return _CDR_LE + bytes(out)


# --- trajectory_msgs/JointTrajectory from CDR bytes, for the controller's reference subscription ----------
class _Duration:
    __slots__ = ("sec", "nanosec")


class TrajectoryPointView:
    """One JointTrajectoryPoint of a :class:`JointTrajectoryView` (sequences as tuples)."""

    __slots__ = ("positions", "velocities", "accelerations", "effort", "time_from_start")


class JointTrajectoryView:
    """A JointTrajectory decoded from CDR bytes (:func:`decode_joint_trajectory`): the attributes
    :func:`trajectory_from_message` reads, so a chunk is checked exactly as an rclpy message is."""

    __slots__ = ("header", "joint_names", "points")


def decode_joint_trajectory(data: bytes) -> JointTrajectoryView:
    """The CDR bytes of any trajectory_msgs/JointTrajectory (as ``rclpy.serialization`` makes them) as a
    :class:`JointTrajectoryView`; ValueError on bytes that are not one.

    Why not rclpy's ``deserialize_message``: it builds a Python object per point and field, and with
    :func:`trajectory_from_message` on it a 20-point chunk cost the controller about 1 ms of CPU at once,
    a whole control period (measured: docs/measurements/README.md). Layout (plain CDR, alignment counted from the end
    of the 4-byte encapsulation header): stamp (int32 sec, uint32 nanosec), frame_id (uint32 length with the
    NUL, bytes), joint_names (uint32 count; each a 4-aligned string), points (uint32 count; each: positions,
    velocities, accelerations, effort as a 4-aligned uint32 count and, when not empty, 8-aligned doubles;
    then a 4-aligned time_from_start: int32 sec, uint32 nanosec). Bytes after the last point are not read:
    rclpy's buffers are as long as the serializer's size bound, which can exceed what it wrote.
    """
    try:
        body, header, offset = _cdr_header(data)
        joint_names, offset = _cdr_strings(body, offset)
        offset += -offset % 4
        (count,) = struct.unpack_from("<I", body, offset)
        offset += 4
        points = []
        for _ in range(count):
            point = TrajectoryPointView()
            point.positions, offset = _cdr_doubles(body, offset)
            point.velocities, offset = _cdr_doubles(body, offset)
            point.accelerations, offset = _cdr_doubles(body, offset)
            point.effort, offset = _cdr_doubles(body, offset)
            offset += -offset % 4
            point.time_from_start = _Duration()
            point.time_from_start.sec, point.time_from_start.nanosec = struct.unpack_from("<iI", body, offset)
            offset += 8
            points.append(point)
    except (struct.error, UnicodeDecodeError) as error:
        raise ValueError(f"not a JointTrajectory: {error}") from None
    view = JointTrajectoryView()
    view.header = header
    view.joint_names, view.points = joint_names, points
    return view
