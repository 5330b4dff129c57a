"""The arm on screen: ``robot_description`` (the plant) and ``/tf`` in the bag (the recorder).

``robot_description`` is the URDF that draws the scenario's arm (:func:`vsc_ros.core.models.link_frames.
description_file`), a ``std_msgs/String``, reliable + transient local, depth 1, as robot_state_publisher
offers it: RViz's RobotModel and Foxglove's 3D panel read it, and a late joiner gets it.

``/tf`` (``tf2_msgs/msg/TFMessage``) has no Python type support here: ``tf2_msgs`` has no wheel, and building
it needs the ament/rosidl CMake tool chain and a C compiler at install time. rclpy cannot publish a type
without its type support, so no node here sends ``/tf`` live. The recorder writes it into the bag instead, as
robot_state_publisher would have sent it: every ``TF_EVERY``-th ``joint_states`` it records becomes one
``TFMessage`` (the link frames at those joint angles, stamped with the state's stamp, the same log and
publish time), serialized as CDR by the rosbags Jazzy type store and stored under the real type name, schema
and type hash, so ``ros2 bag play``, RViz and Foxglove read it as ``/tf``. The forward kinematics run in the
recorder's take, not on the plant's 1 kHz loop.
"""
from __future__ import annotations

import functools

from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from vsc_ros.core.models.link_frames import LinkFrames, description_file
from vsc_ros.ros import interface as topics

__all__ = ["TF_EVERY", "TF_TYPE", "BagTfWriter", "publish_robot_description"]

#: one ``/tf`` message per this many recorded states (1 kHz states: 100 Hz of frames)
TF_EVERY = 10
TF_TYPE = "tf2_msgs/msg/TFMessage"


def publish_robot_description(node, params: dict):
    """Publish the URDF of ``params``' arm on ``robot_description`` (latched); the publisher, or None with a
    warning when no URDF draws the arm (the run goes on without one)."""
    try:
        text = description_file(params.get("arm", ""), params.get("urdf_file", "") or "").read_text()
    except (ValueError, OSError) as error:
        node.get_logger().warning(f"no robot_description: {error}")
        return None
    publisher = node.create_publisher(String, topics.ROBOT_DESCRIPTION, topics.latched_qos())
    publisher.publish(String(data=text))
    return publisher


@functools.lru_cache(maxsize=1)
def _store():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


class BagTfWriter:
    """``/tf`` into a bag from the recorded ``robot_description`` and ``joint_states`` (CDR in, CDR out)."""

    def __init__(self, writer, tf_topic: str = topics.TF, every: int = TF_EVERY):
        self.writer, self.topic, self.every = writer, tf_topic, int(every)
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
