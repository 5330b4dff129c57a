"""/diagnostics per REP-107 from real runs (``vsc-ros run``, real node processes), read back with two independent
readers (rosbags and mcap-ros2-support), ``vsc-ros analyze`` listing the non-OK statuses, and the real Jazzy
``ros2 topic echo`` showing the level as one byte.

REP-107 / diagnostic_msgs: ``level`` is a byte, OK 0, WARN 1, ERROR 2, STALE 3 (the numbers here are the message
definition's, not the package's); every node of the graph reports one status named after itself.
"""
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from rosbags.highlevel import AnyReader

from helpers import SIGINT_DEFAULT, VSC, children, graph_env, vsc
from test_manager import ROS2
from vsc_ros.bag.reader import open_bag

pytestmark = pytest.mark.ros
OK, WARN, ERROR, STALE = 0, 1, 2, 3   # diagnostic_msgs/msg/DiagnosticStatus.msg
SEPARATE_GRAPH = {"/plant_sim", "/tvsc_controller", "/trajectory_publisher", "/mcap_recorder"}
MANAGER_GRAPH = {"/vsc_manager", "/mcap_recorder"}
ECHO_DOMAIN = 176   # apart from the other tests' fixed domains (test_faults 102-115, test_isolation 175, 190-192)


def statuses_rosbags(bag: Path) -> list[tuple[int, str, int, str, str, dict]]:
    """(log time, name, level, message, hardware_id, values) of every status, read with rosbags."""
    rows = []
    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic == "/diagnostics"]
        for connection, log_time, raw in reader.messages(connections=connections):
            for s in reader.deserialize(raw, connection.msgtype).status:
                rows.append((log_time, s.name, int(s.level), s.message, s.hardware_id,
                             {kv.key: kv.value for kv in s.values}))
    return rows


def statuses_mcap(bag: Path) -> list[tuple[str, int]]:
    """(name, level) of every status, read with mcap-ros2-support (a byte field comes back as int or bytes)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    rows = []
    for path in sorted(bag.glob("*.mcap")):
        with open(path, "rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for _, _, _, message in reader.iter_decoded_messages(topics=["/diagnostics"]):
                for s in message.status:
                    level = s.level[0] if isinstance(s.level, (bytes, bytearray)) else int(s.level)
                    rows.append((s.name, level))
    return rows


def check_fault_free(bag: Path, nodes: set[str]) -> list:
    rows = statuses_rosbags(bag)
    assert {r[1] for r in rows} == nodes, {r[1] for r in rows}
    assert {level for _, level in statuses_mcap(bag)} <= {OK, WARN, STALE}
    assert sorted((r[1], r[2]) for r in rows) == sorted(statuses_mcap(bag))   # the two readers agree
    assert {r[2] for r in rows} <= {OK, WARN, STALE}, [r for r in rows if r[2] not in (OK, WARN, STALE)]
    assert all(r[4] for r in rows)   # a hardware_id on every status
    # a fault-free run warns only of a loaded machine: a realtime plant whose last second had fresh commands in
    # fewer than half its periods (health.FRESH_SHARE_FLOOR; measured here: 11-48 % in single seconds while other
    # test runs shared the 2 cores)
    assert all(r[1] == "/plant_sim" and "fresh commands" in r[3] for r in rows if r[2] == WARN), \
        [r[1:4] for r in rows if r[2] == WARN]
    return rows


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_a_fault_free_run_reports_from_every_node_with_rep107_levels(tmp_path, mode):
    bag = tmp_path / "bag"
    result = vsc("run", "tvsc_two_link", "--mode", mode, "--duration", "4", "--out", str(bag), "--no-figures")
    assert result.returncode == 0, result.stderr
    rows = check_fault_free(bag, SEPARATE_GRAPH)
    plant = [r for r in rows if r[1] == "/plant_sim"]
    assert {r[4] for r in plant} == {"two_link"} and {"steps", "fresh_share", "rejected_total"} <= set(plant[-1][5])
    stale = [r for r in rows if r[2] == STALE]
    assert all(r[1] == "/tvsc_controller" for r in stale), stale
    analysed = vsc("analyze", str(bag), "--no-figures", "--json")
    assert analysed.returncode == 0, analysed.stderr
    diagnostics = json.loads(analysed.stdout)["diagnostics"]
    assert set(diagnostics["levels"]) == SEPARATE_GRAPH
    assert [row for row in diagnostics["not_ok"] if row["level"] == "ERROR"] == []
    if mode == "lockstep":   # no deadlines: nothing to warn of
        assert {r[2] for r in rows} <= {OK, STALE}


def test_a_fault_free_manager_run_reports_from_every_node(tmp_path):
    bag = tmp_path / "bag"
    result = vsc("run", "tvsc_two_link", "--manager", "--mode", "realtime", "--duration", "3", "--out", str(bag),
                 "--no-figures")
    assert result.returncode == 0, result.stderr
    rows = check_fault_free(bag, MANAGER_GRAPH)
    assert {r[2] for r in rows} <= {OK, WARN}


def test_a_killed_controller_shows_as_error_where_it_happened_and_analyze_lists_it(tmp_path):
    bag = tmp_path / "bag"
    run = subprocess.Popen(VSC + ["run", "tvsc_two_link", "--mode", "realtime", "--duration", "8", "--out", str(bag),
                                  "--no-figures"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 90
    while True:
        assert run.poll() is None and time.monotonic() < deadline, run.communicate()
        try:
            if (b := open_bag(bag)).topics.get("/joint_states") and b.topics["/joint_states"].count >= 2000:
                break
        except ValueError:
            pass
        time.sleep(0.2)
    (pid,) = [p for p, command in children(run.pid).items() if "vsc_ros.ros.nodes.tvsc_controller " in command]
    os.kill(pid, signal.SIGKILL)
    killed_ns = time.time_ns()
    run.communicate(timeout=120)   # a degraded run (exit 3 or 1): what counts is what the bag holds
    rows = statuses_rosbags(bag)
    errors = [r for r in rows if r[1] == "/plant_sim" and r[2] == ERROR]
    assert errors, [r[:4] for r in rows if r[1] == "/plant_sim"]
    # the plant's command timeout is 2 s: its first ERROR status comes when it enters the fail-safe, 2 s after
    # the kill (and the plant's loop may stall a little after a SIGKILL)
    first = (errors[0][0] - killed_ns) / 1e9
    assert 1.8 < first < 4.0, first
    assert "no commands" in errors[0][3]
    before = [((r[0] - killed_ns) / 1e9, *r[1:4]) for r in rows if r[1] == "/plant_sim" and r[0] < killed_ns]
    assert all(r[2] != ERROR for r in before), before
    analysed = vsc("analyze", str(bag), "--no-figures", "--json", "--allow-degraded")
    listed = [row for row in json.loads(analysed.stdout)["diagnostics"]["not_ok"]
              if row["node"] == "/plant_sim" and row["level"] == "ERROR"]
    assert len(listed) == len(errors) and "no commands" in listed[0]["message"]
    text = vsc("analyze", str(bag), "--no-figures", "--allow-degraded").stdout
    assert "ERROR  /plant_sim: " in text, text


@pytest.mark.skipif(ROS2 is None, reason="no ros2 command: set VSC_ROS_JAZZY_ROS2 to a ros2 executable")
@pytest.mark.parametrize("node", ["/mcap_recorder", "/plant_sim"])
def test_ros2_topic_echo_shows_the_level_as_a_byte(tmp_path, node):
    domain = ECHO_DOMAIN
    run = subprocess.Popen(VSC + ["run", "tvsc_two_link", "--mode", "realtime", "--duration", "60", "--out",
                                  str(tmp_path / "bag"), "--no-figures", "--domain-id", str(domain)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **SIGINT_DEFAULT)
    try:
        # the type given: echo does not wait for discovery to tell it
        echoed = subprocess.run([ROS2, "topic", "echo", "/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "--once",
                                 "--filter", f"m.status[0].name == '{node}'", "--no-daemon", "--spin-time", "5"],
                                env=graph_env(domain), capture_output=True, text=True, timeout=50)
    except subprocess.TimeoutExpired:
        run.send_signal(signal.SIGINT)
        raise AssertionError(f"no /diagnostics message within 50 s; the run: {run.communicate(timeout=60)}") from None
    finally:
        if run.poll() is None:
            run.send_signal(signal.SIGINT)
            run.communicate(timeout=60)
    # ros2cli writes the byte as a YAML string: level: "\0" (OK); an int in the field came out as '@' or '<'
    assert 'level: "\\0"' in echoed.stdout or 'level: "\\x0' in echoed.stdout, echoed.stdout + echoed.stderr
    message = next(doc for doc in yaml.safe_load_all(echoed.stdout) if doc)
    assert {s["level"] for s in message["status"]} <= {"\x00", "\x01", "\x03"}, message
    assert [s["name"] for s in message["status"]] == [node] and message["status"][0]["hardware_id"]
