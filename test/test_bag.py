"""Tests of the recording layer vsc_ros.bag (msgdefs, writer, reader).

Bags are written with real CDR bytes from rclpy.serialization and read back with rosbags (which
parses metadata.yaml and the MCAP summary independently) and with mcap-ros2-support.
"""

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
import yaml

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from mcap.reader import make_reader
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from vsc_ros.bag import msgdefs
from helpers import reap
from vsc_ros.bag.reader import BagError, open_bag
from vsc_ros.bag.metadata import qos_to_dict
from vsc_ros.bag.writer import BagWriter

REPO = Path(__file__).resolve().parents[1]

TYPES = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/cmd": "std_msgs/msg/Float64MultiArray",
    "/trajectory": "trajectory_msgs/msg/JointTrajectory",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/clock": "rosgraph_msgs/msg/Clock",
}
T0 = 1_700_000_000_000_000_000


def stamp(ns):
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def make_msg(topic, i, ns):
    if topic == "/joint_states":
        m = JointState()
        m.header.stamp = stamp(ns)
        m.header.frame_id = "base"
        m.name = ["joint1", "joint2"]
        m.position = [0.001 * i, -0.002 * i]
        m.velocity = [0.1, float(i)]
        m.effort = [1.5, -2.5]
        return m
    if topic == "/cmd":
        m = Float64MultiArray()
        m.layout.dim = [MultiArrayDimension(label="tau", size=2, stride=2)]
        m.data = [float(i), 2.0 * i]
        return m
    if topic == "/trajectory":
        m = JointTrajectory()
        m.header.stamp = stamp(ns)
        m.joint_names = ["joint1", "joint2"]
        m.points = [
            JointTrajectoryPoint(
                # every array non-empty: with empty float64[] fields rclpy's serializer returns a
                # buffer with trailing junk bytes, which rosbags rejects (see
                # test_rclpy_trailing_bytes_are_tolerated_by_our_reader)
                positions=[0.1 * k, 0.2 * k + i],
                velocities=[0.0, 1.0],
                accelerations=[0.5, 0.5],
                effort=[1.0, 2.0],
                time_from_start=Duration(sec=k, nanosec=500),
            )
            for k in range(3)
        ]
        return m
    if topic == "/diagnostics":
        m = DiagnosticArray()
        m.header.stamp = stamp(ns)
        m.status = [
            DiagnosticStatus(
                level=DiagnosticStatus.WARN,
                name="controller",
                message=f"tick {i}",
                hardware_id="arm",
                values=[KeyValue(key="i", value=str(i))],
            )
        ]
        return m
    if topic == "/clock":
        return Clock(clock=stamp(ns))
    raise KeyError(topic)


def check_msg(topic, i, m):
    """Compare a decoded message (rosbags or mcap_ros2 object) with make_msg's values."""
    if topic == "/joint_states":
        assert list(m.name) == ["joint1", "joint2"]
        assert list(m.position) == pytest.approx([0.001 * i, -0.002 * i])
        assert list(m.velocity) == pytest.approx([0.1, float(i)])
        assert m.header.frame_id == "base"
    elif topic == "/cmd":
        assert list(m.data) == pytest.approx([float(i), 2.0 * i])
        assert m.layout.dim[0].label == "tau"
    elif topic == "/trajectory":
        assert len(m.points) == 3
        assert list(m.points[2].positions) == pytest.approx([0.2, 0.4 + i])
        assert m.points[2].time_from_start.sec == 2
    elif topic == "/diagnostics":
        assert m.status[0].message == f"tick {i}"
        assert m.status[0].values[0].value == str(i)
        assert m.status[0].level in (1, b"\x01")
    elif topic == "/clock":
        ns = T0 + i * 1_000_000
        assert (m.clock.sec, m.clock.nanosec) == (ns // 1_000_000_000, ns % 1_000_000_000)


def write_bag(bag_dir, n=200, **kw):
    """n messages on every topic, 1 ms apart, topics offset by 0.1 ms; returns the written list."""
    written = []
    with BagWriter(bag_dir, **kw) as w:
        for topic, typ in TYPES.items():
            w.add_topic(topic, typ)
        for i in range(n):
            for k, topic in enumerate(TYPES):
                ns = T0 + i * 1_000_000 + k * 100_000
                w.write(topic, serialize_message(make_msg(topic, i, T0 + i * 1_000_000)), ns)
                written.append((topic, i, ns))
    return written


# --------------------------------------------------------------------------- msgdefs
@pytest.mark.parametrize("typ", sorted(set(TYPES.values())))
def test_msgdef_parses_with_rosbags_and_mcap_ros2(typ):
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.typesys import get_types_from_msg

    text = msgdefs.full_definition(typ)
    assert text.startswith("#") or text[0].isalpha()
    # each dependency exactly once
    names = [ln[5:] for ln in text.splitlines() if ln.startswith("MSG: ")]
    assert len(names) == len(set(names))
    assert all(line == "=" * 80 for line in text.splitlines() if line.startswith("=="))
    types = get_types_from_msg(text, typ)
    assert typ in types
    for n in names:
        pkg, name = n.split("/")
        assert f"{pkg}/msg/{name}" in types
    dec = DecoderFactory().decoder_for(
        "cdr", Schema(id=1, name=typ, encoding="ros2msg", data=text.encode())
    )
    assert dec is not None


# dependencies as rosbag2 lists them (depth first, sorted per message), written out by hand
RECORDED_TYPE_DEPENDENCIES = {
    "sensor_msgs/msg/JointState": ["std_msgs/Header", "builtin_interfaces/Time"],
    "trajectory_msgs/msg/JointTrajectory": ["std_msgs/Header", "builtin_interfaces/Time",
                                            "trajectory_msgs/JointTrajectoryPoint", "builtin_interfaces/Duration"],
    "std_msgs/msg/Float64MultiArray": ["std_msgs/MultiArrayLayout", "std_msgs/MultiArrayDimension"],
    "std_msgs/msg/String": [],
    "diagnostic_msgs/msg/DiagnosticArray": ["diagnostic_msgs/DiagnosticStatus", "diagnostic_msgs/KeyValue",
                                            "std_msgs/Header", "builtin_interfaces/Time"],
    "rosgraph_msgs/msg/Clock": ["builtin_interfaces/Time"],
}


def _share_msg_text(name):
    """The installed .msg file, found here without msgdefs: <venv>/share/<pkg>/msg/<Name>.msg."""
    package, _, short = name.replace("/msg/", "/").partition("/")
    return (Path(sys.prefix) / "share" / package / "msg" / f"{short}.msg").read_text(encoding="utf-8")


@pytest.mark.parametrize("typ", sorted(RECORDED_TYPE_DEPENDENCIES))
def test_msgdef_text_is_the_share_files_in_rosbag2_layout(typ):
    sep = "\n" + "=" * 80 + "\n"
    expected = _share_msg_text(typ) + "".join(sep + f"MSG: {dep}\n" + _share_msg_text(dep)
                                             for dep in RECORDED_TYPE_DEPENDENCIES[typ])
    assert msgdefs.full_definition(typ) == expected


def test_msgdef_both_spellings_cached():
    text = msgdefs.full_definition("sensor_msgs/msg/JointState")
    assert msgdefs.full_definition("sensor_msgs/JointState") == text
    assert msgdefs.full_definition("sensor_msgs/msg/JointState") is text


def test_msgdef_unknown_type_is_clear():
    with pytest.raises(msgdefs.MessageDefinitionError, match="unknown message type nope_msgs/msg/X"):
        msgdefs.full_definition("nope_msgs/msg/X")
    with pytest.raises(msgdefs.MessageDefinitionError, match="not of the form"):
        msgdefs.full_definition("JointState")


RCLPY_TYPE_HASHES = """
import importlib, json, sys
import rclpy
from rclpy.node import Node
rclpy.init()
node = Node("type_hash_probe")
hashes = {}
for i, typ in enumerate(sys.argv[1:]):
    package, _, name = typ.split("/")
    cls = getattr(importlib.import_module(f"{package}.msg"), name)
    node.create_publisher(cls, f"probe_{i}", 1)
    (info,) = node.get_publishers_info_by_topic(f"probe_{i}")
    hashes[typ] = str(info.topic_type_hash)
print(json.dumps(hashes))
"""


@pytest.mark.ros
def test_type_hash_is_rclpys_and_rosidls():
    """The hash rclpy gives a publisher of each recorded type, and the one in rosidl's installed .json."""
    types = sorted(RECORDED_TYPE_DEPENDENCIES)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="OFF")
    done = subprocess.run([sys.executable, "-c", RCLPY_TYPE_HASHES, *types], capture_output=True, text=True,
                          timeout=120, env=env)
    assert done.returncode == 0, done.stderr
    from_rclpy = json.loads(done.stdout.strip().splitlines()[-1])
    for typ in types:
        package, _, name = typ.split("/")
        description = json.loads((Path(sys.prefix) / "share" / package / "msg" / f"{name}.json").read_text())
        from_json = next(e["hash_string"] for e in description["type_hashes"] if e["type_name"] == typ)
        assert msgdefs.type_hash(typ).startswith("RIHS01_")
        assert msgdefs.type_hash(typ) == from_rclpy[typ] == from_json, typ
    assert msgdefs.type_hash("nope_msgs/msg/X") == ""


# --------------------------------------------------------------------------- round trip
def test_roundtrip_rosbags_and_mcap_ros2(tmp_path):
    from rosbags.highlevel import AnyReader

    bag = tmp_path / "run1"
    n = 300
    written = write_bag(bag, n=n, chunk_size=16 * 1024)
    assert (bag / "run1_0.mcap").is_file()

    # metadata.yaml as rosbag2 Jazzy writes it
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    assert info["ros_distro"] == "jazzy"
    assert info["message_count"] == n * len(TYPES)
    assert info["relative_file_paths"] == ["run1_0.mcap"]
    assert info["files"][0]["message_count"] == n * len(TYPES)
    assert info["starting_time"]["nanoseconds_since_epoch"] == T0
    assert info["duration"]["nanoseconds"] == written[-1][2] - T0
    assert info["compression_format"] == "" and info["compression_mode"] == ""
    assert info["custom_data"]["closed"] == "true"
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert set(topics) == set(TYPES)
    for name, t in topics.items():
        tm = t["topic_metadata"]
        assert tm["type"] == TYPES[name]
        assert tm["serialization_format"] == "cdr"
        assert t["message_count"] == n
        assert tm["type_description_hash"] == msgdefs.type_hash(TYPES[name])
        qos = tm["offered_qos_profiles"]
        assert isinstance(qos, list) and qos[0]["reliability"] == "reliable"
        assert set(qos[0]) == {
            "history", "depth", "reliability", "durability", "deadline", "lifespan",
            "liveliness", "liveliness_lease_duration", "avoid_ros_namespace_conventions",
        }

    # rosbags: reads metadata.yaml + MCAP, builds types from our schemas
    with AnyReader([bag]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TYPES
        assert {c.topic: c.msgcount for c in reader.connections} == {t: n for t in TYPES}
        assert reader.message_count == n * len(TYPES)
        got = []
        for conn, ts, raw in reader.messages():
            got.append((conn.topic, ts))
            i = (ts - T0) // 1_000_000
            check_msg(conn.topic, i, reader.deserialize(raw, conn.msgtype))
        assert got == [(t, ns) for t, _, ns in written]
        assert all(c.ext.offered_qos_profiles for c in reader.connections)

    # our reader (mcap_ros2 decoding)
    b = open_bag(bag)
    assert b.closed
    assert {k: (v.type, v.count) for k, v in b.topics.items()} == {
        t: (typ, n) for t, typ in TYPES.items()
    }
    got = []
    for topic, ts, m in b.messages():
        got.append((topic, ts))
        check_msg(topic, (ts - T0) // 1_000_000, m)
    assert got == [(t, ns) for t, _, ns in written]
    only = list(b.messages(topics=["/clock"]))
    assert len(only) == n and {t for t, _, _ in only} == {"/clock"}
    # opening the .mcap file itself works too
    assert open_bag(bag / "run1_0.mcap").closed


def test_mcap_records_follow_ros2_profile(tmp_path):
    bag = tmp_path / "prof"
    with BagWriter(bag) as w:
        w.add_topic("/js", "sensor_msgs/msg/JointState", qos={"reliability": "best_effort", "depth": 5})
        w.write("/js", serialize_message(make_msg("/joint_states", 1, T0)), T0, publish_time_ns=T0 - 7, sequence=3)
    with open(bag / "prof_0.mcap", "rb") as f:
        r = make_reader(f)
        assert r.get_header().profile == "ros2"
        s = r.get_summary()
        (schema,) = s.schemas.values()
        assert (schema.name, schema.encoding) == ("sensor_msgs/msg/JointState", "ros2msg")
        (ch,) = s.channels.values()
        assert ch.message_encoding == "cdr"
        qos = yaml.safe_load(ch.metadata["offered_qos_profiles"])
        assert qos[0]["reliability"] == "best_effort" and qos[0]["depth"] == 5
        assert ch.metadata["topic_type_hash"] == msgdefs.type_hash("sensor_msgs/msg/JointState")
        (_, _, msg), = list(r.iter_messages())
        assert (msg.log_time, msg.publish_time, msg.sequence) == (T0, T0 - 7, 3)
        metas = list(r.iter_metadata())
        assert [m.name for m in metas] == ["rosbag2"]
        inner = yaml.safe_load(metas[0].metadata["serialized_metadata"])
        assert inner["message_count"] == 1 and inner["version"] == 9


def test_qos_from_rclpy_profile():
    from rclpy.duration import Duration as RDuration
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    q = QoSProfile(
        depth=3,
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
        deadline=RDuration(seconds=1, nanoseconds=5),
    )
    d = qos_to_dict(q)
    assert d["depth"] == 3 and d["history"] == "keep_last"
    assert d["reliability"] == "best_effort" and d["durability"] == "transient_local"
    assert d["deadline"] == {"sec": 1, "nsec": 5}
    with pytest.raises(ValueError, match="unknown QoS keys"):
        qos_to_dict({"reliabilty": "reliable"})


def test_writer_refuses_nonempty_dir_and_unknown_topic(tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "f").write_text("1")
    with pytest.raises(FileExistsError, match="not empty"):
        BagWriter(tmp_path / "x")
    with BagWriter(tmp_path / "y") as w:
        with pytest.raises(KeyError, match="add_topic"):
            w.write("/nope", b"\x00\x01\x00\x00", T0)
        with pytest.raises(msgdefs.MessageDefinitionError):
            w.add_topic("/bad", "nope_msgs/msg/Nothing")
    # empty existing dir is fine
    (tmp_path / "z").mkdir()
    BagWriter(tmp_path / "z").close()
    assert open_bag(tmp_path / "z").closed


def test_threads_write_concurrently(tmp_path):
    bag = tmp_path / "thr"
    per = 2000
    with BagWriter(bag, chunk_size=8 * 1024) as w:
        w.add_topic("/a", "sensor_msgs/msg/JointState")
        w.add_topic("/b", "std_msgs/msg/Float64MultiArray")
        data_a = serialize_message(make_msg("/joint_states", 1, T0))
        data_b = serialize_message(make_msg("/cmd", 1, T0))

        def run(topic, data, offset):
            for i in range(per):
                w.write(topic, data, T0 + i * 1_000_000 + offset)

        ts = [threading.Thread(target=run, args=a) for a in (("/a", data_a, 0), ("/b", data_b, 1))]
        for t in ts:
            t.start()
        for t in ts:
            t.join()
        assert w.topic_counts == {"/a": per, "/b": per}
    b = open_bag(bag)
    assert b.closed and b.message_count == 2 * per
    assert sum(1 for _ in b.messages()) == 2 * per


def test_rclpy_trailing_bytes_are_tolerated_by_our_reader(tmp_path):
    """rclpy.serialize_message over-allocates for empty float64[] after other fields: the CDR
    buffer ends with junk bytes (measured: 84 bytes for a 72-byte message). The bag stores the
    bytes as given; mcap_ros2 (our reader) decodes them, rosbags' strict size check does not."""
    m = JointTrajectory(
        joint_names=["a"],
        points=[JointTrajectoryPoint(positions=[1.0], time_from_start=Duration(sec=7, nanosec=9))],
    )
    data = serialize_message(m)
    bag = tmp_path / "junk"
    with BagWriter(bag) as w:
        w.add_topic("/t", "trajectory_msgs/msg/JointTrajectory")
        w.write("/t", data, T0)
    ((_, _, got),) = list(open_bag(bag).messages())
    assert list(got.points[0].positions) == [1.0] and got.points[0].velocities == []
    assert (got.points[0].time_from_start.sec, got.points[0].time_from_start.nanosec) == (7, 9)


# --------------------------------------------------------------------------- crash safety
def test_provisional_metadata_and_unclosed_file(tmp_path):
    bag = tmp_path / "open"
    w = BagWriter(bag, autoflush_period_s=None)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["custom_data"]["closed"] == "false" and info["message_count"] == 0
    w.add_topic("/js", "sensor_msgs/msg/JointState")
    for i in range(100):
        w.write("/js", serialize_message(make_msg("/joint_states", i, T0)), T0 + i * 1_000_000)
    w.flush()
    for i in range(100, 150):  # still in the open chunk: not on disk
        w.write("/js", serialize_message(make_msg("/joint_states", i, T0)), T0 + i * 1_000_000)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["custom_data"]["closed"] == "false" and info["message_count"] == 100
    b = open_bag(bag)
    assert not b.closed and not b.indexed and not b.metadata_closed
    assert b.message_count == 100 and b.topics["/js"].count == 100
    got = [(ts, m.position[0]) for _, ts, m in b.messages()]
    assert got[-1] == (T0 + 99_000_000, pytest.approx(0.099))
    w.close()
    assert open_bag(bag).closed and open_bag(bag).message_count == 150


def test_time_based_chunk_flush(tmp_path):
    bag = tmp_path / "timed"
    w = BagWriter(bag, chunk_size=1 << 30, max_chunk_duration_ns=200_000_000, autoflush_period_s=None)
    w.add_topic("/js", "sensor_msgs/msg/JointState")
    data = serialize_message(make_msg("/joint_states", 0, T0))
    for i in range(1001):  # 1 s of log time at 1 kHz
        w.write("/js", data, T0 + i * 1_000_000)
    # chunks close when their span would exceed 0.2 s: at most 0.2 s (201 messages) is open
    assert w.chunks_flushed == 4
    assert open_bag(bag).message_count >= 1001 - 201
    w.close()


def test_autoflush_thread_flushes_quiet_topics(tmp_path):
    bag = tmp_path / "auto"
    w = BagWriter(bag, autoflush_period_s=0.2)
    w.add_topic("/js", "sensor_msgs/msg/JointState")
    w.write("/js", serialize_message(make_msg("/joint_states", 0, T0)), T0)
    deadline = time.monotonic() + 3
    while open_bag(bag).message_count == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert open_bag(bag).message_count == 1
    w.close()


def test_truncated_file_reads_up_to_last_complete_chunk(tmp_path):
    bag = tmp_path / "full"
    n = 400
    written = write_bag(bag, n=n, chunk_size=8 * 1024, max_chunk_duration_ns=10**12)
    mcap_bytes = (bag / "full_0.mcap").read_bytes()
    meta = (bag / "metadata.yaml").read_text()
    with open(bag / "full_0.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) > 10
    size = len(mcap_bytes)
    summary_start = int.from_bytes(mcap_bytes[-8 - 20 : -8 - 12], "little")
    mid_chunk = chunks[len(chunks) // 2]
    cuts = [
        5,
        40,
        size // 4,
        size // 2,
        mid_chunk.chunk_start_offset + mid_chunk.chunk_length,  # exactly after a chunk
        mid_chunk.chunk_start_offset + mid_chunk.chunk_length - 1,  # one byte short
        (3 * size) // 4,
        summary_start + 10,
        size - 1,
    ]
    for cut in cuts:
        d = tmp_path / f"cut{cut}"
        d.mkdir()
        (d / "full_0.mcap").write_bytes(mcap_bytes[:cut])
        (d / "metadata.yaml").write_text(meta)  # metadata claims closed; the file is not
        complete = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut]
        last_t = max((c.message_end_time for c in complete), default=-1)
        expected = [(t, ns) for t, _, ns in written if ns <= last_t]
        b = open_bag(d)
        assert b.metadata_closed and not b.indexed and not b.closed, cut
        assert b.message_count == len(expected), cut
        got = []
        for topic, ts, m in b.messages():
            got.append((topic, ts))
            check_msg(topic, (ts - T0) // 1_000_000, m)
        assert got == expected, cut
        if complete:
            assert sum(v.count for v in b.topics.values()) == len(expected)
        assert b.files[0].readable_bytes <= cut


SIGKILL_SCRIPT = textwrap.dedent(
    """
    import sys, time
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from vsc_ros.bag.writer import BagWriter

    w = BagWriter(sys.argv[1])
    w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
    w.add_topic('/cmd', 'std_msgs/msg/Float64MultiArray')
    js = JointState(); js.name = ['joint1', 'joint2']
    cmd = Float64MultiArray()
    print('START', time.time_ns(), flush=True)
    t_next = time.monotonic()
    for i in range(3000):          # 3 s at 1 kHz, paced by wall time
        now = time.time_ns()
        js.header.stamp.sec, js.header.stamp.nanosec = divmod(now, 1_000_000_000)
        js.position = [float(i), -float(i)]; js.velocity = [1.0, 2.0]; js.effort = [0.5, 0.5]
        cmd.data = [float(i), 0.25 * i]
        w.write('/joint_states', serialize_message(js), now, sequence=i)
        w.write('/cmd', serialize_message(cmd), now + 1000, sequence=i)
        t_next += 1e-3
        delay = t_next - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    w.close()
    print('DONE', flush=True)
    """
)


#: what a SIGKILL may lose (BagWriter defaults): the open chunk, which spans at most max_chunk_duration_ns
#: (0.5 s) of log time and is closed by the autoflush thread once open 0.5 s of wall time, a thread that
#: looks every 0.5 / 4 = 0.125 s; plus 75 ms for that thread's wake-up and the writing loop's last
#: iteration on a loaded machine (here: 358 writes in 1.6 s once, under load 6 on 2 cores)
MAX_LOST_S = 0.5 + 0.125 + 0.075


def test_sigkill_loses_at_most_the_open_chunk(tmp_path):
    script = tmp_path / "rec.py"
    script.write_text(SIGKILL_SCRIPT)
    bag = tmp_path / "killed"
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.Popen(
        [sys.executable, str(script), str(bag)], stdout=subprocess.PIPE, env=env, text=True
    )
    try:
        line = proc.stdout.readline()
        assert line.startswith("START"), line
        t_start = int(line.split()[1])
        time.sleep(2.0)
        t_kill = time.time_ns()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        reap(proc)
    assert proc.returncode == -signal.SIGKILL

    b = open_bag(bag)
    assert not b.closed and not b.metadata_closed
    per_topic = {"/joint_states": [], "/cmd": []}
    for topic, ts, m in b.messages():
        per_topic[topic].append((ts, m))
    js = per_topic["/joint_states"]
    # nothing missing in the middle: positions 0..k-1 in order
    assert [m.position[0] for _, m in js] == [float(i) for i in range(len(js))]
    assert [m.data[0] for _, m in per_topic["/cmd"]] == [float(i) for i in range(len(per_topic["/cmd"]))]
    assert abs(len(js) - len(per_topic["/cmd"])) <= 1
    last = max(ts for ts, _ in js)
    lost_s = (t_kill - last) / 1e9
    written_s = (last - t_start) / 1e9
    print(f"\nSIGKILL: recovered {len(js)} + {len(per_topic['/cmd'])} msgs, "
          f"{written_s:.3f} s of data, lost the last {lost_s:.3f} s before the kill")
    # every message older than the open chunk is in the bag (the prefix above has no gap), and the open
    # chunk is at most MAX_LOST_S old; 2 s of writing before the kill, so that is most of what was written
    assert len(js) > 0 and lost_s <= MAX_LOST_S, (lost_s, len(js))
    # provisional metadata.yaml is there and never claims more than is on disk
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["custom_data"]["closed"] == "false"
    assert 0 < info["message_count"] <= b.message_count


# --------------------------------------------------------------------------- errors
def test_errors_are_bagerrors_with_clear_messages(tmp_path):
    with pytest.raises(BagError, match="does not exist"):
        open_bag(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match=r"no \.mcap file"):
        open_bag(tmp_path / "empty")
    txt = tmp_path / "notmcap.mcap"
    txt.write_text("hello, this is not an mcap file\n")
    with pytest.raises(BagError, match="bad magic"):
        open_bag(txt)
    (tmp_path / "zero.mcap").write_bytes(b"")
    with pytest.raises(BagError, match="empty"):
        open_bag(tmp_path / "zero.mcap")
    d = tmp_path / "badmeta"
    d.mkdir()
    (d / "metadata.yaml").write_text("just: [unclosed")
    with pytest.raises(BagError, match="not valid YAML"):
        open_bag(d)
    assert issubclass(BagError, ValueError)
    if os.geteuid() != 0:  # root reads anything
        locked = tmp_path / "locked.mcap"
        locked.write_bytes(b"\x89MCAP0\r\n")
        locked.chmod(0)
        with pytest.raises(BagError, match="cannot read"):
            open_bag(locked)
    with pytest.raises(BagError) as missing:   # raised, and one line
        open_bag(tmp_path / "missing")
    assert "\n" not in str(missing.value) and "does not exist" in str(missing.value)
