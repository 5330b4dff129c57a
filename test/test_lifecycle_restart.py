"""One run per bag: a lifecycle restart of ``vsc_manager`` (deactivate -> cleanup -> configure) is refused with
its reason, through the real Jazzy ``ros2 lifecycle set`` on a running ``vsc-ros run --manager``; and ``vsc-ros
analyze`` refuses a bag that holds two runs (two real runs' bags joined into one with the mcap library)."""
import json
import signal
import subprocess
import time
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

from helpers import SIGINT_DEFAULT, VSC, graph_env, vsc
from test_manager import ROS2

pytestmark = pytest.mark.ros
DOMAIN = 177   # apart from the other tests' fixed domains (test_faults 102-115, test_isolation 175, 190-192)


def _ros2(verb, *args):
    for _ in range(3):   # "Node not found": discovery slower than the spin on a loaded machine, asked again
        result = subprocess.run([ROS2, verb, *args[:1], "--no-daemon", "--spin-time", "3", *args[1:]],
                                env=graph_env(DOMAIN), capture_output=True, text=True, timeout=60)
        if "Node not found" not in result.stderr:
            return result
    return result


def _read(bag: Path, topic: str) -> list:
    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        return [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=connections)]


@pytest.mark.skipif(ROS2 is None, reason="no ros2 command: set VSC_ROS_JAZZY_ROS2 to a ros2 executable")
def test_a_lifecycle_restart_is_refused_and_the_bag_holds_one_run(tmp_path):
    bag = tmp_path / "bag"
    run = subprocess.Popen(VSC + ["run", "tvsc_two_link", "--manager", "--mode", "realtime", "--duration", "60",
                                  "--domain-id", str(DOMAIN), "--out", str(bag), "--no-figures"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **SIGINT_DEFAULT)
    try:
        deadline = time.monotonic() + 60
        while "active [3]" not in (state := _ros2("lifecycle", "get", "/vsc_manager")).stdout:
            assert run.poll() is None and time.monotonic() < deadline, state.stdout + state.stderr
            time.sleep(0.5)
        time.sleep(2.0)
        for transition in ("deactivate", "cleanup"):
            result = _ros2("lifecycle", "set", "/vsc_manager", transition)
            assert "Transitioning successful" in result.stdout, result.stdout + result.stderr
        refused = _ros2("lifecycle", "set", "/vsc_manager", "configure")
        assert "Transitioning failed" in refused.stderr, refused.stdout + refused.stderr   # ros2cli: on stderr
        assert "unconfigured" in _ros2("lifecycle", "get", "/vsc_manager").stdout
        time.sleep(1.0)
    finally:
        run.send_signal(signal.SIGINT)
        run.communicate(timeout=60)
    logs = "".join(p.read_text(errors="replace") for p in (bag / "log").glob("*"))
    assert "configure refused: this process already ran its run" in logs
    starts = {json.loads(m.data).get("start_time_ns") for m in _read(bag, "/run_info")} - {None}
    assert len(starts) == 1, starts
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in _read(bag, "/joint_states")]
    assert len(stamps) > 1000 and all(b > a for a, b in zip(stamps, stamps[1:]))
    analysed = vsc("analyze", str(bag), "--no-figures", "--json", "--allow-degraded")
    assert analysed.returncode == 0, analysed.stderr


def _rewrite(sources: list[Path], out_file: Path, edit) -> None:
    """One MCAP file of the ``sources`` bags' messages (each in log-time order, one bag after the other), with the
    mcap library: ``edit(index, channel, message)`` gives the (data, log_time, publish_time) to write for each."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    out_file.parent.mkdir()
    with open(out_file, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile="ros2")
        schemas, channels = {}, {}
        for index, path in enumerate(sources):
            with open(next(path.glob("*.mcap")), "rb") as source:
                for schema, channel, message in make_reader(source).iter_messages(log_time_order=True):
                    if schema.name not in schemas:
                        schemas[schema.name] = writer.register_schema(schema.name, schema.encoding, schema.data)
                    if channel.topic not in channels:
                        channels[channel.topic] = writer.register_channel(
                            channel.topic, channel.message_encoding, schemas[schema.name], channel.metadata)
                    for data, log_time, publish_time in edit(index, channel, message):
                        writer.add_message(channels[channel.topic], log_time, data, publish_time)
        writer.finish()


def _join(bags: list[Path], out: Path) -> None:
    """The bags' messages one after the other in one MCAP file (the second run's log times after the first's), as a
    recorder that went on recording through a restart would write them."""
    times = {"bag": 0, "offset": 0, "last": 0}

    def after_the_last(index, _channel, message):
        if index != times["bag"]:   # the next run's messages after this one's
            times.update(bag=index, offset=times["last"] + 1)
        times["last"] = max(times["last"], message.log_time + times["offset"])
        return [(message.data, message.log_time + times["offset"], message.publish_time + times["offset"])]

    _rewrite(bags, out / "joined_0.mcap", after_the_last)


@pytest.mark.parametrize("mode, needle", [("lockstep", "stamps go back"), ("realtime", "holds 2 runs")])
def test_analyze_refuses_a_bag_of_two_runs(tmp_path, mode, needle):
    bags = []
    for i in range(2):
        bags.append(tmp_path / f"run{i}")
        # --allow-degraded: what a loaded machine does to a realtime run's periods is not this test's matter
        result = vsc("run", "tvsc_two_link", "--mode", mode, "--duration", "1.5", "--out", str(bags[-1]),
                     "--no-figures", "--allow-degraded")
        assert result.returncode == 0, result.stderr
    for one in bags:   # each alone is one run
        assert vsc("analyze", str(one), "--no-figures", "--allow-degraded").returncode == 0
    _join(bags, tmp_path / "joined")
    analysed = vsc("analyze", str(tmp_path / "joined"), "--no-figures", "--allow-degraded")
    assert analysed.returncode == 2, analysed.stdout + analysed.stderr
    lines = [line for line in analysed.stderr.splitlines() if "warning" not in line]
    assert len(lines) == 1 and needle in lines[0] and "analyse a bag of one run" in lines[0], analysed.stderr


def _announce_earlier(bag: Path, out: Path, leads_s=(0.9, 0.3)) -> None:
    """``bag`` with run_info messages announcing earlier t_0 (t_0 - each lead) put before its own, as the plant
    writes them when a controller does not hold the reference by an announced t_0
    (:meth:`vsc_ros.ros.plant_start.PlantStart.announce_t0`): the messages re-encoded with rosbags' CDR."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    String = store.types["std_msgs/msg/String"]
    announced = []

    def with_earlier(_index, channel, message):
        written = []
        if channel.topic == "/run_info" and not announced:
            doc = json.loads(store.deserialize_cdr(message.data, "std_msgs/msg/String").data)
            if doc.get("start_time_ns") is not None:
                announced.append(doc["start_time_ns"])
                for i, lead in enumerate(leads_s):
                    earlier = String(data=json.dumps({**doc, "start_time_ns": doc["start_time_ns"] - int(lead * 1e9)}))
                    before = len(leads_s) - i   # ns before the message itself
                    written.append((bytes(store.serialize_cdr(earlier, "std_msgs/msg/String")),
                                    message.log_time - before, message.publish_time - before))
        return written + [(message.data, message.log_time, message.publish_time)]

    _rewrite([bag], out / "announced_0.mcap", with_earlier)
    assert announced, "no run_info with a t_0 in the bag"


def test_analyze_takes_a_re_announced_t0_as_one_run(tmp_path):
    """CI's failure of 2026-12-24 (a loaded machine: the plant announced 4 t_0 before the controller held the
    reference, and analyze called the bag 4 runs): earlier announcements that no state is stamped from are not
    runs; the analysis equals the original bag's."""
    bag = tmp_path / "run"
    result = vsc("run", "tvsc_two_link", "--mode", "realtime", "--duration", "1.5", "--out", str(bag),
                 "--no-figures", "--allow-degraded")
    assert result.returncode == 0, result.stderr
    _announce_earlier(bag, tmp_path / "announced")
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(tmp_path / "announced" / "announced_0.mcap", "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        starts = {json.loads(decoded.data).get("start_time_ns")
                  for _, _, _, decoded in reader.iter_decoded_messages(topics=["/run_info"])}
    assert len(starts - {None}) == 3, starts
    analysed = [vsc("analyze", str(b), "--no-figures", "--json", "--allow-degraded")
                for b in (bag, tmp_path / "announced")]
    assert [a.returncode for a in analysed] == [0, 0], analysed[1].stderr
    original, announced = (json.loads(a.stdout) for a in analysed)
    assert announced["joints"] == original["joints"] and announced["samples"] == original["samples"]
