"""The arm on screen: ``/robot_description`` and ``/tf`` in the bag of a real ``vsc-ros run``, the send time as
``publish_time``, the shipped URDFs' ``<visual>`` geometry and the Foxglove layout's topics.

The link poses are checked twice over, from outside the code under test: against Pinocchio's forward kinematics
of the URDF text found in the bag (this file's own, not vsc_ros.core.models.link_frames), and against the
two-link arm's closed form (joint 2 at 0.6 m along the first link, both joints about -y).
"""
import json
import re
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import helpers
from test_node_boundary import ros  # noqa: F401 - the fixture: one ROS domain, node processes, a test node

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / "docs" / "foxglove" / "vsc_ros_layout.json"


@pytest.fixture(scope="module")
def run_bag(tmp_path_factory):
    """``vsc-ros run tvsc_two_link --duration 1`` (what ``make run`` runs, shorter): the bag and the wall-clock
    span (ns) of the run."""
    bag = tmp_path_factory.mktemp("screen") / "bag"
    start = time.time_ns()
    result = helpers.vsc("run", "tvsc_two_link", "--duration", "1", "--out", str(bag), "--no-figures", "--json",
                         timeout=300, env=helpers.without_domain_id())
    end = time.time_ns()
    assert result.returncode == 0, result.stderr
    return bag, start, end


def _messages(bag):
    """(topic, log_time, publish_time, decoded message) of every message, read with rosbags."""
    from rosbags.highlevel import AnyReader

    out = []
    with AnyReader([bag]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for connection, log_time, raw in reader.messages():
            out.append((connection.topic, log_time, reader.deserialize(raw, connection.msgtype)))
    return types, out


def _world_poses(transforms) -> dict[str, pin.SE3]:
    """Each frame's pose in the tree's root, composed from parent -> child transforms (the way tf2 does)."""
    edges = {t.child_frame_id: t for t in transforms}
    roots = {t.header.frame_id for t in transforms} - set(edges)
    assert len(roots) == 1, f"/tf is not one tree: roots {roots}"
    poses = {roots.pop(): pin.SE3.Identity()}

    def pose(frame):
        if frame not in poses:
            t = edges[frame].transform
            q = t.rotation
            local = pin.SE3(pin.Quaternion(q.w, q.x, q.y, q.z).matrix(),
                            np.array([t.translation.x, t.translation.y, t.translation.z]))
            poses[frame] = pose(edges[frame].header.frame_id) * local
        return poses[frame]

    for frame in edges:
        pose(frame)
    return poses


@pytest.mark.ros
def test_the_bag_holds_the_urdf_and_link_frames_that_match_pinocchio(run_bag):
    bag, _, _ = run_bag
    types, messages = _messages(bag)
    assert types["/robot_description"] == "std_msgs/msg/String"
    assert types["/tf"] == "tf2_msgs/msg/TFMessage"
    descriptions = [m.data for topic, _, m in messages if topic == "/robot_description"]
    assert descriptions == [(ROOT / "urdf" / "two_link.urdf").read_text()]   # the closed-form arm, drawn
    import yaml

    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
           for t in info["topics_with_message_count"]}
    assert qos["/robot_description"][0]["durability"] == "transient_local", qos["/robot_description"]
    assert qos["/robot_description"][0]["reliability"] == "reliable"

    model = pin.buildModelFromXML(descriptions[0])
    data = model.createData()
    links = [link.get("name") for link in ET.fromstring(descriptions[0]).iter("link")]
    states = {(m.header.stamp.sec, m.header.stamp.nanosec): m for topic, _, m in messages if topic == "/joint_states"}
    frames = [m for topic, _, m in messages if topic == "/tf"]
    assert len(frames) >= len(states) // 10 - 1 > 50, (len(frames), len(states))
    for message in frames:
        stamps = {(t.header.stamp.sec, t.header.stamp.nanosec) for t in message.transforms}
        assert len(stamps) == 1
        state = states[stamps.pop()]
        assert {t.child_frame_id for t in message.transforms} | {"base_link"} == set(links)
        q = np.zeros(model.nq)
        for name, value in zip(state.name, state.position):
            q[model.joints[model.getJointId(name)].idx_q] = value
        pin.framesForwardKinematics(model, data, q)
        poses = _world_poses(message.transforms)
        for link in links:
            expected = data.oMf[model.getFrameId(link)]
            np.testing.assert_allclose(poses[link].translation, expected.translation, atol=1e-9)
            np.testing.assert_allclose(poses[link].rotation, expected.rotation, atol=1e-9)
        q1, q2 = (state.position[list(state.name).index(j)] for j in ("joint1", "joint2"))
        # the closed form: joint 2 sits 0.6 m along link 1, which is lifted by q1 about -y
        np.testing.assert_allclose(poses["link2"].translation, [0.6 * np.cos(q1), 0.0, 0.6 * np.sin(q1)], atol=1e-9)
        rotation_y = pin.utils.rotate("y", -(q1 + q2))
        np.testing.assert_allclose(poses["link2"].rotation, rotation_y, atol=1e-9)


@pytest.mark.ros
def test_the_bag_reads_with_mcap_and_publish_time_is_the_send_time(run_bag):
    """rosbag2 writes the send time as ``publish_time``: on the wall clock within the run's span, not the
    message's header stamp (t_k, from 0 in lockstep); and no message is received before it was sent."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag, start, end = run_bag
    seen = {}
    for path in sorted(bag.glob("*.mcap")):
        with open(path, "rb") as stream:
            # decoded with the schemas stored in the bag
            for _, channel, message, decoded in make_reader(stream, decoder_factories=[DecoderFactory()]) \
                    .iter_decoded_messages():
                topic = channel.topic
                seen[topic] = seen.get(topic, 0) + 1
                assert start <= message.publish_time <= end, (topic, message.publish_time, start, end)
                assert message.publish_time <= message.log_time + 1_000_000, (topic, message.publish_time)
                if topic == "/tf":
                    assert decoded.transforms[-1].child_frame_id == "link2"
    assert seen["/robot_description"] == 1 and seen["/tf"] > 50, seen


@pytest.mark.ros
def test_the_foxglove_layout_loads_topics_of_that_bag_by_name(run_bag):
    bag, _, _ = run_bag
    types, _ = _messages(bag)
    layout = json.loads(LAYOUT.read_text())
    text = json.dumps(layout["configById"])
    scripts = layout.get("userNodes", {}).values()
    outputs = {re.search(r'export const output = "([^"]+)"', s["sourceCode"]).group(1) for s in scripts}
    inputs = {t for s in scripts for t in re.findall(r'"(/[\w/]+)"',
                                                         re.search(r"export const inputs = \[([^\]]*)\]",
                                                                   s["sourceCode"]).group(1))}
    named = set(re.findall(r'"(?:value|topicPath|topic)": "(/[\w/]+)', text)) | set(layout["configById"]["3D!arm"]
                                                                                    ["topics"])
    assert {"/robot_description", "/tf", "/joint_states", "/effort_command", "/tvsc_controller/signals"} <= named
    assert all(o.startswith("/studio_script/") for o in outputs)   # the layout's own script, not a bag topic
    missing = sorted((named - outputs | inputs) - set(types))
    assert missing == [], f"the layout names topics the bag of `make run` does not hold: {missing}"
    assert layout["configById"]["3D!arm"]["followTf"] in {"base_link"}


def test_every_shipped_urdf_draws_every_moving_link_and_collides_with_nothing():
    """``<visual>`` only: a ``<collision>`` would let a physics engine (MuJoCo) compute contacts the papers' arms
    do not have."""
    for path in sorted((ROOT / "urdf").glob("*.urdf")):
        root = ET.parse(path).getroot()
        assert root.find(".//collision") is None, path.name
        children = {joint.find("child").get("link") for joint in root.iter("joint")}
        for link in root.iter("link"):
            if link.get("name") in children:
                assert link.find("visual/geometry") is not None, f"{path.name}: link {link.get('name')} is not drawn"


def test_the_interface_page_documents_each_laws_signals_and_the_arm_topics():
    """docs/ros-interface.md: every registered law's signals with their meaning and unit as the law states them
    (``SIGNALS``), and rows for ``robot_description`` and ``/tf`` there and in the README's table."""
    from vsc_ros.core.control import registry
    from vsc_ros.ros import interface

    page = (ROOT / "docs" / "ros-interface.md").read_text()
    readme = (ROOT / "README.md").read_text()
    rows = {line.split("|")[1].strip(): line for line in page.splitlines() if line.startswith("| `")}
    for name in registry.names():
        for signal, meaning in registry.law(name).SIGNALS.items():
            assert f"`{signal}` {meaning}" in rows[f"`{name}`"], (name, signal)
    for topic in (interface.ROBOT_DESCRIPTION, interface.TF):
        assert f"| `{topic}` |" in page and f"| `{topic}` |" in readme, topic


@pytest.mark.ros
def test_the_recorder_shows_the_arm_live_as_markers_at_the_states_it_records(ros, tmp_path):  # noqa: F811
    """Live (no tf2_msgs here): ``mcap_recorder/arm_markers`` places the URDF's visuals at the recorded state;
    the link-2 cylinder's centre is 0.3 m along link 2 from joint 2 (the closed form), and the bag gets /tf."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from visualization_msgs.msg import MarkerArray

    from vsc_ros.ros import interface as topics
    from vsc_ros.ros.messages import ns_to_stamp

    bag = tmp_path / "bag"
    recorder = ros.start("mcap_recorder", "-p", f"bag_dir:={bag}", "-p", "topics:=[joint_states, robot_description]")
    markers = ros.collect(MarkerArray, "/mcap_recorder/arm_markers", 10)
    ready = ros.collect(String, "/mcap_recorder/ready", topics.latched_qos())
    description = ros.node.create_publisher(String, "/robot_description", topics.latched_qos())
    description.publish(String(data=(ROOT / "urdf" / "two_link.urdf").read_text()))
    states = ros.node.create_publisher(JointState, topics.JOINT_STATES, topics.sample_qos())
    received = ros.collect(String, "/mcap_recorder/received", 10)
    ros.spin_until(lambda: ready, 20, "mcap_recorder/ready")
    ros.spin_until(lambda: any(json.loads(m.data).get("/robot_description") for _, m in received), 10,
                   "the recorder to hold the URDF")
    q1, q2 = 0.3, 0.5
    for k in range(300):
        msg = JointState(name=["joint1", "joint2"], position=[q1, q2], velocity=[0.0, 0.0])
        ns_to_stamp(k * 1_000_000, msg.header.stamp)
        states.publish(msg)
        ros.spin_for(0.003)
    ros.spin_until(lambda: markers, 10, "arm markers")
    assert recorder.stop() is None
    shown = markers[-1][1].markers
    assert {m.header.frame_id for m in shown} == {"base_link"}
    link2 = [m for m in shown if m.ns == "link2" and m.scale.z > 0.5]
    assert len(link2) == 1 and link2[0].type == link2[0].CYLINDER
    centre = np.array([0.6 * np.cos(q1), 0.0, 0.6 * np.sin(q1)]) + 0.3 * np.array([np.cos(q1 + q2), 0.0,
                                                                                   np.sin(q1 + q2)])
    p = link2[0].pose.position
    np.testing.assert_allclose([p.x, p.y, p.z], centre, atol=1e-9)
    np.testing.assert_allclose([link2[0].scale.x, link2[0].scale.z], [0.06, 0.6], atol=1e-12)
    types, messages = _messages(bag)
    assert types["/tf"] == "tf2_msgs/msg/TFMessage"
    assert sum(topic == "/tf" for topic, _, _ in messages) == 30


def test_the_bag_types_tf_as_rosidl_would_from_tfmessage_msg(tmp_path):
    """The bundled ``TFMessage.msg`` (tf2_msgs has no wheel here) and its type hash: rosidl's own generators
    (rosidl_adapter .msg -> .idl, rosidl_generator_type_description) give the hash the bag stores."""
    import sys

    from rosidl_adapter.msg import convert_msg_to_idl
    from rosidl_generator_type_description import generate_type_hash

    from vsc_ros.bag import msgdefs

    package = tmp_path / "tf2_msgs"
    (package / "msg").mkdir(parents=True)
    (package / "msg" / "TFMessage.msg").write_text(msgdefs.BUNDLED["tf2_msgs/TFMessage"])
    convert_msg_to_idl(package, "tf2_msgs", Path("msg/TFMessage.msg"), package / "idl" / "msg")
    share = Path(sys.prefix) / "share"
    arguments = tmp_path / "arguments.json"
    arguments.write_text(json.dumps({
        "package_name": "tf2_msgs", "output_dir": str(tmp_path / "out"),
        "idl_tuples": [f"{package / 'idl'}:msg/TFMessage.idl"],
        "include_paths": [f"{p}:{share / p}" for p in ("geometry_msgs", "std_msgs", "builtin_interfaces")]}))
    generate_type_hash(str(arguments))
    rosidl = json.loads((tmp_path / "out" / "msg" / "TFMessage.json").read_text())["type_hashes"][0]
    assert rosidl["type_name"] == "tf2_msgs/msg/TFMessage"
    assert msgdefs.type_hash("tf2_msgs/msg/TFMessage") == rosidl["hash_string"]
    assert msgdefs.full_definition("tf2_msgs/msg/TFMessage").startswith(
        f"geometry_msgs/TransformStamped[] transforms\n\n{msgdefs.SEPARATOR}\nMSG: geometry_msgs/TransformStamped\n")
