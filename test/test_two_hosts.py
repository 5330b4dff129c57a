"""Two hosts: the arm (plant_sim) on one, the trajectory node, controller and recorder on the other.

Two Linux network namespaces joined by a veth link stand for the two computers (their addresses exist
only inside them: 10.211.0.1 and 10.211.0.2); DDS discovers across it with
``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` over UDP (``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``: two computers
share no memory, so no shared-memory shortcut). The link's byte counters show the traffic went over it.
Skipped, with the reason, only where namespaces cannot be made (not root, no iproute2).
"""
import json
import os
import shutil
import subprocess
import sys

import pytest

from vsc_ros.orchestration import bringup

from vsc_ros.ros import interface as topics
from vsc_ros.analysis.run_data import load_run
from vsc_ros.bag.reader import open_bag

pytestmark = pytest.mark.ros   # a lockstep run across two network namespaces

SUFFIX = str(os.getpid())[-5:]
ARM_HOST, CONTROL_HOST = f"vsc-arm{SUFFIX}", f"vsc-ctl{SUFFIX}"
ARM_LINK, CONTROL_LINK = f"varm{SUFFIX}", f"vctl{SUFFIX}"
ADDRESSES = {ARM_HOST: ("10.211.0.1/24", ARM_LINK), CONTROL_HOST: ("10.211.0.2/24", CONTROL_LINK)}


def ip(*args, check=True):
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=30)


@pytest.fixture
def two_hosts():
    if shutil.which("ip") is None:
        pytest.skip("no `ip` command (Debian: apt-get install iproute2); network namespaces cannot be made")
    made = ip("netns", "add", ARM_HOST, check=False)
    if made.returncode != 0:
        pytest.skip(f"network namespaces cannot be made here (root needed): {made.stderr.strip()}")
    try:
        ip("netns", "add", CONTROL_HOST)
        ip("link", "add", ARM_LINK, "type", "veth", "peer", "name", CONTROL_LINK)
        for host, (address, link) in ADDRESSES.items():
            ip("link", "set", link, "netns", host)
            ip("-n", host, "addr", "add", address, "dev", link)
            ip("-n", host, "link", "set", link, "up", "multicast", "on")
            ip("-n", host, "link", "set", "lo", "up")
            ip("-n", host, "route", "add", "224.0.0.0/4", "dev", link)   # DDS discovery multicast
        yield
    finally:
        for host in ADDRESSES:
            ip("netns", "del", host, check=False)   # takes its end of the link with it


def link_bytes(host: str, link: str) -> int:
    stats = json.loads(ip("-n", host, "-s", "-j", "link", "show", link).stdout)[0]["stats64"]
    return stats["rx"]["bytes"] + stats["tx"]["bytes"]


def simulate_json(scenario: str, duration: float) -> dict:
    result = subprocess.run([sys.executable, "-m", "vsc_ros", "simulate", scenario, "--duration", str(duration),
                             "--json"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def test_lockstep_across_a_link_equals_simulate(two_hosts, tmp_path, monkeypatch):
    monkeypatch.setenv("FASTDDS_BUILTIN_TRANSPORTS", "UDPv4")
    duration = 1.0
    on = {host: ["ip", "netns", "exec", host] for host in ADDRESSES}
    prefix = {topics.PLANT_NODE: on[ARM_HOST], topics.TRAJECTORY_NODE: on[CONTROL_HOST],
              topics.CONTROLLER_NODES["tvsc"]: on[CONTROL_HOST], topics.RECORDER_NODE: on[CONTROL_HOST]}
    before = link_bytes(ARM_HOST, ARM_LINK)
    outcome = bringup.run(bringup.RunOptions("tvsc_two_link", duration=duration, mode="lockstep",
                                             out=str(tmp_path / "bag"), domain_id=213, node_prefix=prefix,
                                             discovery_range="SUBNET", start_timeout=60.0))
    over_link = link_bytes(ARM_HOST, ARM_LINK) - before
    steps = int(round(duration * 1000))
    assert outcome.timing["steps"] == steps
    # every state went to the other host and every command came back: at least a JointState each way a step
    print(f"\ntwo hosts: {steps} lockstep steps, {over_link} bytes over the veth link "
          f"({over_link / steps:.0f} B per step)")
    assert over_link > steps * 2 * 100

    ros = load_run(outcome.bag).metrics()
    sim = simulate_json("tvsc_two_link", duration)["joints"]
    assert [j["name"] for j in ros] == [j["name"] for j in sim]
    for ros_joint, sim_joint in zip(ros, sim):
        for key, expected in sim_joint.items():
            if key != "name":
                assert ros_joint[key] == (None if expected is None else pytest.approx(expected, rel=1e-6,
                                                                                     abs=1e-12)), key
    counts = bringup.count_check(outcome.reports)
    assert all(c["recorded"] == c["published"] for c in counts.values()), counts
    assert open_bag(outcome.bag).closed

    # the control: with discovery kept to each host's loopback the two sides never meet
    with pytest.raises(bringup.RunError, match="plant_sim"):
        bringup.run(bringup.RunOptions("tvsc_two_link", duration=duration, mode="lockstep",
                                       out=str(tmp_path / "alone"), domain_id=213, node_prefix=prefix,
                                       discovery_range="LOCALHOST", start_timeout=4.0))
