"""The arm on screen: ``robot_description`` (the plant) and ``/tf`` in the bag (the recorder).

``robot_description`` is the URDF that draws the scenario's arm (:func:`vsc_ros.core.models.link_frames.
description_file`), a ``std_msgs/String``, reliable + transient local, depth 1, as robot_state_publisher
offers it: RViz's RobotModel and Foxglove's 3D panel read it, and a late joiner gets it.

``/tf`` (``tf2_msgs/msg/TFMessage``) has no Python type support here: ``tf2_msgs`` has no wheel, and building
it from its ``.msg`` is a CMake build (ament_cmake, rosidl, a C compiler) at install time. rclpy cannot publish a type
without its type support, so no node here sends ``/tf`` live. The recorder writes it into the bag instead, as
robot_state_publisher would have sent it: every ``TF_EVERY``-th ``joint_states`` it records becomes one
``TFMessage`` (the link frames at those joint angles, stamped with the state's stamp, the same log and
publish time), serialized as CDR by the rosbags Jazzy type store and stored under the real type name, schema
and type hash, so ``ros2 bag play``, RViz and Foxglove read it as ``/tf``. The forward kinematics run in the
recorder's take, not on the plant's 1 kHz loop.

Live, the recorder also publishes ``~/arm_markers`` (``visualization_msgs/MarkerArray``, at most every
``LIVE_PERIOD_S`` of wall time): the URDF's primitive visuals posed in ``base_link`` at the newest of those
states, which RViz (fixed frame ``base_link``) and Foxglove draw without any ``/tf``.
"""
from __future__ import annotations

import functools
import time

from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from visualization_msgs.msg import Marker, MarkerArray

from vsc_ros.core.models.link_frames import LinkFrames, description_file
from vsc_ros.ros import interface as topics

__all__ = ["ARM_MARKERS", "LIVE_PERIOD_S", "TF_EVERY", "TF_TYPE", "BagTfWriter", "arm_markers",
           "publish_robot_description"]

#: one ``/tf`` message per this many recorded states (1 kHz states: 100 Hz of frames)
TF_EVERY = 10
TF_TYPE = "tf2_msgs/msg/TFMessage"
#: the live marker view: its topic (the recorder's) and at most one message per this many s of wall time
ARM_MARKERS = "~/arm_markers"
LIVE_PERIOD_S = 0.1
_SHAPES = {"box": Marker.CUBE, "cylinder": Marker.CYLINDER, "sphere": Marker.SPHERE}


def publish_robot_description(node, params: dict):
    """Publish the URDF of ``params``' arm on ``robot_description`` (latched) and return the publisher. It is
    there even when no URDF draws the arm (a warning, nothing published): the recorder waits for a publisher of
    every topic of the run, and it matching this one means the latched URDF reaches it before the first state."""
    publisher = node.create_publisher(String, topics.ROBOT_DESCRIPTION, topics.latched_qos())
    try:
        text = description_file(params.get("arm", ""), params.get("urdf_file", "") or "").read_text()
    except (ValueError, OSError) as error:
        node.get_logger().warning(f"no robot_description: {error}")
        return publisher
    publisher.publish(String(data=text))
    return publisher


@functools.lru_cache(maxsize=1)
def _store():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


class BagTfWriter:
    """``/tf`` into a bag from the recorded ``robot_description`` and ``joint_states`` (CDR in, CDR out)."""

    def __init__(self, writer, tf_topic: str = topics.TF, every: int = TF_EVERY, live=None):
        self.writer, self.topic, self.every = writer, tf_topic, int(every)
        self.live, self._live_sent = live, 0.0   # a MarkerArray publisher, or None
        self.frames: LinkFrames | None = None
        self.error = ""
        self.states = 0
        self.written = 0
        writer.add_topic(tf_topic, TF_TYPE, None)

    def on_description(self, data: bytes) -> None:
        try:
            self.frames = LinkFrames(deserialize_message(data, String).data)
        except Exception as error:  # noqa: BLE001 - a URDF Pinocchio cannot read: no /tf, the run goes on
            self.frames, self.error = None, f"robot_description unreadable: {error}"

    def on_joint_state(self, data: bytes, log_time: int, publish_time: int) -> None:
        self.states += 1
        if self.frames is None or (self.states - 1) % self.every:
            return
        state = deserialize_message(data, JointState)
        self.writer.write(self.topic, self.encode(state), log_time, publish_time)
        self.written += 1
        now = time.monotonic()
        if self.live is not None and now - self._live_sent >= LIVE_PERIOD_S:
            self._live_sent = now
            self.live.publish(arm_markers(self.frames, state))

    def encode(self, state: JointState) -> bytes:
        store = _store()
        T = store.types
        stamp = T["builtin_interfaces/msg/Time"](sec=state.header.stamp.sec, nanosec=state.header.stamp.nanosec)
        transforms = [
            T["geometry_msgs/msg/TransformStamped"](
                header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=parent), child_frame_id=child,
                transform=T["geometry_msgs/msg/Transform"](
                    translation=T["geometry_msgs/msg/Vector3"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
                    rotation=T["geometry_msgs/msg/Quaternion"](x=float(r[0]), y=float(r[1]), z=float(r[2]),
                                                               w=float(r[3]))))
            for parent, child, p, r in self.frames.transforms(self.frames.q_of(state.name, state.position))]
        return bytes(store.serialize_cdr(T[TF_TYPE](transforms=transforms), TF_TYPE))


def arm_markers(frames: LinkFrames, state: JointState) -> MarkerArray:
    """The URDF's primitive visuals at ``state``'s joint angles, in the root link's frame (``base_link``)."""
    markers = []
    root = frames.edges[0][0] if frames.edges else "base_link"
    for i, (visual, pose) in enumerate(frames.visual_poses(frames.q_of(state.name, state.position))):
        marker = Marker(type=_SHAPES[visual.shape], action=Marker.ADD, id=i, ns=visual.link, frame_locked=False)
        marker.header.frame_id = root
        marker.header.stamp = state.header.stamp
        x, y, z = (float(v) for v in pose.translation)
        qx, qy, qz, qw = (float(v) for v in pin_quaternion(pose))
        marker.pose.position.x, marker.pose.position.y, marker.pose.position.z = x, y, z
        marker.pose.orientation.x, marker.pose.orientation.y = qx, qy
        marker.pose.orientation.z, marker.pose.orientation.w = qz, qw
        marker.scale.x, marker.scale.y, marker.scale.z = visual.scale
        marker.color.r, marker.color.g, marker.color.b, marker.color.a = visual.rgba
        markers.append(marker)
    return MarkerArray(markers=markers)


def pin_quaternion(pose) -> tuple[float, float, float, float]:
    """x, y, z, w of a Pinocchio SE3's rotation."""
    import pinocchio as pin

    return tuple(pin.Quaternion(pose.rotation).coeffs())
