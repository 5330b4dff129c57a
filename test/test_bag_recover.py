"""Recovery of bags whose recorder died, and bags split by size or duration.

Real MCAP files (a writer process killed with SIGKILL; files cut at chosen bytes), read back with
independent readers: rosbags' AnyReader (metadata.yaml + each file's summary), mcap-ros2-support's
``read_ros2_messages`` on every file, our reader, and ``vsc-ros analyze``.
"""
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import yaml

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState

from helpers import reap
from vsc_ros.cli import main as cli
from vsc_ros.bag import recover as recover_module
from vsc_ros.bag.reader import open_bag
from vsc_ros.bag.writer import BagWriter

REPO = Path(__file__).resolve().parents[1]

T0 = 1_700_000_000_000_000_000


def joint_state(i: int) -> bytes:
    # every float64[] filled: rclpy leaves junk after an empty one, which rosbags rejects (test_bag.py)
    js = JointState(name=["joint1", "joint2"], position=[float(i), -float(i)], velocity=[1.0, 2.0],
                    effort=[0.5 * i, 0.25])
    js.header.stamp.sec, js.header.stamp.nanosec = divmod(T0 + i * 1_000_000, 1_000_000_000)
    return serialize_message(js)


def rosbags_positions(bag: Path) -> tuple[int, list[float]]:
    with AnyReader([bag]) as reader:
        values = [reader.deserialize(raw, conn.msgtype).position[0] for conn, _, raw in reader.messages()
                  if conn.topic == "/joint_states"]
        return reader.message_count, values


def mcap_ros2_positions(bag: Path) -> list[float]:
    """Every file of the bag, in metadata.yaml's order, read by mcap-ros2-support alone."""
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    values = []
    for name in info["relative_file_paths"]:
        with open(bag / name, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            values += [m.position[0] for _, _, _, m in reader.iter_decoded_messages(topics=["/joint_states"])]
    return values


def metadata(bag: Path) -> dict:
    return yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


KILLED_WRITER = textwrap.dedent(
    """
    import sys, time
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from vsc_ros.bag.writer import BagWriter

    w = BagWriter(sys.argv[1], max_bag_duration_ns=int(sys.argv[2]))
    w.add_topic('/joint_states', 'sensor_msgs/msg/JointState', qos={'durability': 'volatile', 'depth': 7})
    w.add_topic('/never', 'sensor_msgs/msg/JointState')   # declared, no message ever
    js = JointState(name=['joint1', 'joint2'], velocity=[1.0, 2.0], effort=[0.5, 0.5])
    print('START', flush=True)
    t_next = time.monotonic()
    for i in range(100000):          # 1 kHz in wall time until killed
        js.position = [float(i), -float(i)]
        w.write('/joint_states', serialize_message(js), time.time_ns(), sequence=i)
        t_next += 1e-3
        time.sleep(max(0.0, t_next - time.monotonic()))
    """
)


def killed_bag(tmp_path: Path, seconds: float, split_ns: int = 0, while_running=None) -> Path:
    """A bag written by a real process at 1 kHz and SIGKILLed after ``seconds``
    (``while_running(bag, pid)`` is called just before the kill)."""
    script = tmp_path / "writer.py"
    script.write_text(KILLED_WRITER)
    bag = tmp_path / "killed"
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, str(script), str(bag), str(split_ns)], stdout=subprocess.PIPE,
                            env=env, text=True)
    try:
        assert proc.stdout.readline().startswith("START")
        time.sleep(seconds)
        if while_running is not None:
            while_running(bag, proc.pid)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        reap(proc)
    assert proc.returncode == -signal.SIGKILL
    return bag


def test_sigkilled_split_bag_recovered_for_every_reader(tmp_path, capsys):
    bag = killed_bag(tmp_path, 2.2, split_ns=800_000_000)
    before = open_bag(bag)
    assert not before.closed and len(before.files) == 3, before
    readable = [m.position[0] for _, _, m in before.messages()]
    crashed_bytes = before.files[-1].path.read_bytes()
    with pytest.raises(Exception, match="magic"):   # as ros2 bag / rosbags see a killed recording
        rosbags_positions(bag)

    assert cli.main(["bag", "recover", str(bag), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert not report["was_closed"] and report["message_count"] == len(readable)
    assert [f["rewritten"] for f in report["files"]] == [False, False, True]
    assert report["topics"] == {"/joint_states": len(readable), "/never": 0}
    assert sorted(p.name for p in bag.iterdir()) == ["killed_0.mcap", "killed_1.mcap", "killed_2.mcap",
                                                     "metadata.yaml"]   # no backup, no temporary left

    # what reached the disk before the kill is all there, in order, for every reader
    assert readable == [float(i) for i in range(len(readable))] and len(readable) > 1000
    count, values = rosbags_positions(bag)
    assert (count, values) == (len(readable), readable)
    assert mcap_ros2_positions(bag) == readable
    after = open_bag(bag)
    assert after.closed and [m.position[0] for _, _, m in after.messages()] == readable
    with open(bag / "killed_2.mcap", "rb") as f:   # the rewritten file: sequence and times kept
        messages = [m for _, _, m in make_reader(f).iter_messages()]
    first_seq = len(readable) - len(messages)
    assert [m.sequence for m in messages] == list(range(first_seq, len(readable)))
    assert all(m.publish_time == m.log_time for m in messages)

    info = metadata(bag)
    assert info["custom_data"]["closed"] == "true" and "recovered" in info["custom_data"]
    assert info["message_count"] == len(readable)
    assert info["relative_file_paths"] == ["killed_0.mcap", "killed_1.mcap", "killed_2.mcap"]
    assert sum(f["message_count"] for f in info["files"]) == len(readable)
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert topics["/joint_states"]["topic_metadata"]["offered_qos_profiles"][0]["depth"] == 7
    assert topics["/never"]["message_count"] == 0
    # the file's own bytes were not kept after success; with --keep-original they are, byte for byte
    assert crashed_bytes != (bag / "killed_2.mcap").read_bytes()

    assert cli.main(["bag", "recover", str(bag)]) == 0   # again: nothing to do, nothing touched
    assert "already closed" in capsys.readouterr().out


def test_a_bag_still_being_written_is_not_touched(tmp_path, capsys):
    def try_recover(bag, pid):
        before = (bag / "killed_0.mcap").read_bytes()
        assert cli.main(["bag", "recover", str(bag)]) == 2
        err = capsys.readouterr().err
        assert f"still being written by process {pid}" in err and "stop the recorder first" in err
        assert (bag / "killed_0.mcap").read_bytes()[:len(before)] == before

    killed_bag(tmp_path, 0.3, while_running=try_recover)


def test_keep_original_and_an_interrupted_recovery_loses_nothing(tmp_path, monkeypatch, capsys):
    bag = killed_bag(tmp_path, 0.8)
    original = (bag / "killed_0.mcap").read_bytes()
    n = open_bag(bag).message_count

    # a failure while the new file is written: the bag is left exactly as it was
    def disk_full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(recover_module, "new_mcap_writer", disk_full)
    assert cli.main(["bag", "recover", str(bag)]) == 2
    assert "No space left on device" in capsys.readouterr().err
    assert (bag / "killed_0.mcap").read_bytes() == original
    assert sorted(p.name for p in bag.iterdir()) == ["killed_0.mcap", "metadata.yaml"]
    monkeypatch.undo()

    # killed after the new file took the name but before metadata.yaml: the original is beside it
    def killed(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(recover_module, "write_metadata_yaml", killed)
    with pytest.raises(KeyboardInterrupt):
        recover_module.recover_bag(bag)
    assert (bag / "killed_0.mcap.unrecovered").read_bytes() == original
    assert open_bag(bag).message_count == n and not open_bag(bag).closed   # metadata still provisional
    monkeypatch.undo()

    outcome = recover_module.recover_bag(bag, keep_original=True)   # run again: completes
    assert outcome.message_count == n and not outcome.files[0].rewritten   # the file was finished already
    assert (bag / "killed_0.mcap.unrecovered").read_bytes() == original
    assert rosbags_positions(bag) == (n, [float(i) for i in range(n)])


@pytest.mark.parametrize("where", ["inside a chunk", "after the data end", "inside the header"])
def test_truncated_copies_recover_to_the_last_complete_chunk(tmp_path, where):
    src = tmp_path / "full"
    with BagWriter(src, chunk_size=4096) as w:
        w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        for i in range(2000):
            w.write("/joint_states", joint_state(i), T0 + i * 1_000_000)
    data = (src / "full_0.mcap").read_bytes()
    with open(src / "full_0.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    middle = chunks[len(chunks) // 2]
    cut = {"inside a chunk": middle.chunk_start_offset + middle.chunk_length // 2,
           "after the data end": chunks[-1].chunk_start_offset + chunks[-1].chunk_length + 40,
           "inside the header": 20}[where]
    bag = tmp_path / "cut"
    bag.mkdir()
    (bag / "full_0.mcap").write_bytes(data[:cut])
    (bag / "metadata.yaml").write_text((src / "metadata.yaml").read_text())   # claims closed; the file is not
    complete = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut]
    expected = [float(i) for i in range(2000) if T0 + i * 1_000_000 <= max((c.message_end_time for c in complete),
                                                                          default=-1)]
    outcome = recover_module.recover_bag(bag)
    assert outcome.message_count == len(expected)
    assert rosbags_positions(bag) == (len(expected), expected)
    assert mcap_ros2_positions(bag) == expected
    assert metadata(bag)["topics_with_message_count"][0]["message_count"] == len(expected)


def test_split_by_size_and_duration_reads_as_one(tmp_path):
    n = 3000
    by_size = tmp_path / "by_size"
    with BagWriter(by_size, chunk_size=8 * 1024, compression="none", max_bag_size=40_000) as w:
        w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        w.add_topic("/late", "sensor_msgs/msg/JointState")
        for i in range(n):
            w.write("/joint_states", joint_state(i), T0 + i * 1_000_000)
            if i == 2500:
                w.add_topic("/late", "sensor_msgs/msg/JointState")   # re-adding is a no-op
    files = [by_size / name for name in metadata(by_size)["relative_file_paths"]]
    assert len(files) >= 3 and [f.name for f in files][:2] == ["by_size_0.mcap", "by_size_1.mcap"]
    sizes = [f.stat().st_size for f in files]
    assert all(size >= 40_000 for size in sizes[:-1]), sizes   # a file ends at the first chunk past the limit
    assert all(size < 40_000 + 16 * 1024 for size in sizes), sizes

    by_duration = tmp_path / "by_duration"
    with BagWriter(by_duration, max_bag_duration_ns=1_000_000_000) as w:
        w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        for i in range(n):
            w.write("/joint_states", joint_state(i), T0 + i * 1_000_000)
    info = metadata(by_duration)
    assert [f["message_count"] for f in info["files"]] == [1001, 1001, 998]   # (t - t_first) > 1 s starts a file
    assert [f["duration"]["nanoseconds"] for f in info["files"]] == [1_000_000_000, 1_000_000_000, 997_000_000]

    for bag in (by_size, by_duration):
        expected = [float(i) for i in range(n)]
        info = metadata(bag)
        assert info["message_count"] == n and info["custom_data"]["closed"] == "true"
        assert info["duration"]["nanoseconds"] == (n - 1) * 1_000_000
        for name in info["relative_file_paths"]:   # each file is a finished MCAP with every channel
            with open(bag / name, "rb") as f:
                summary = make_reader(f).get_summary()
            assert {c.topic for c in summary.channels.values()} >= {"/joint_states"}
        assert rosbags_positions(bag) == (n, expected)
        assert mcap_ros2_positions(bag) == expected
        ours = open_bag(bag)
        assert ours.closed and ours.message_count == n
        assert [m.position[0] for _, _, m in ours.messages()] == expected


def test_split_order_is_numeric_and_missing_files_are_errors(tmp_path):
    bag = tmp_path / "many"
    with BagWriter(bag, max_bag_duration_ns=100_000_000) as w:
        w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        for i in range(1200):
            w.write("/joint_states", joint_state(i), T0 + i * 1_000_000)
    assert len(metadata(bag)["relative_file_paths"]) == 12   # 101 messages a file; many_10 sorts after many_9
    info = metadata(bag)
    info["custom_data"]["closed"] = "false"   # as a crash leaves it: the reader then globs the files
    (bag / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}))
    assert [m.position[0] for _, _, m in open_bag(bag).messages()] == [float(i) for i in range(1200)]
    (bag / "many_4.mcap").unlink()
    with pytest.raises(ValueError, match=r"lists many_4\.mcap, which is missing"):
        open_bag(bag)
    with pytest.raises(ValueError, match="max_bag_size must be 0"):
        BagWriter(tmp_path / "bad", max_bag_size=-1)


def _simulation(duration=1.0):
    from vsc_ros import scenarios

    params = scenarios.apply_overrides(scenarios.load("tvsc_two_link"), [f"duration={duration}"])
    return params, scenarios.run_simulation(scenarios.build(params))


def test_analyze_reads_a_split_bag_as_one_and_offers_recovery(tmp_path, capsys):
    from vsc_ros.analysis.synthetic import write_simulation_bag

    params, result = _simulation()
    whole, split, cut = tmp_path / "whole", tmp_path / "split", tmp_path / "cut"
    write_simulation_bag(result, params, whole)
    write_simulation_bag(result, params, split, max_bag_duration_ns=200_000_000)
    assert len(metadata(split)["relative_file_paths"]) == 5
    reports = {}
    for bag in (whole, split):
        assert cli.main(["analyze", str(bag), "--json", "--no-figures"]) == 0
        reports[bag.name] = json.loads(capsys.readouterr().out)
    assert reports["split"]["joints"] == reports["whole"]["joints"]
    assert reports["split"]["samples"] == reports["whole"]["samples"] == len(result.t)

    # a recording cut short: analyze says how to recover it, and --recover does it first
    writer = write_simulation_bag(result, params, cut, stop_after=600, close=False, autoflush_period_s=None,
                                  max_bag_duration_ns=200_000_000)
    writer.flush()   # then abandoned, as a killed recorder's writer is
    assert cli.main(["analyze", str(cut), "--json", "--no-figures"]) == 3   # 600 periods of the run's: short
    captured = capsys.readouterr()
    assert not json.loads(captured.out)["closed"] and "the bag ends early" in captured.err
    assert f"vsc-ros bag recover {cut}" in captured.err
    assert cli.main(["analyze", str(cut), "--json", "--no-figures", "--recover", "--allow-degraded"]) == 0
    captured = capsys.readouterr()
    report = json.loads(captured.out)
    assert report["closed"] and report["samples"] == 600 and "recovered" in captured.err
    with AnyReader([cut]) as reader:
        assert reader.message_count == open_bag(cut).message_count


def test_recover_bad_input_is_one_line_exit_2(tmp_path, capsys):
    assert cli.main(["bag", "recover", str(tmp_path / "missing")]) == 2
    (tmp_path / "text.mcap").write_text("not an mcap\n")
    assert cli.main(["bag", "recover", str(tmp_path / "text.mcap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "does not exist" in err[0] and "bad magic" in err[1]
