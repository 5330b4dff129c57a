"""``vsc_manager`` (the one-thread loop) as a user runs it: ``vsc-ros run --manager``, real node processes
over DDS on loopback (each run on a free domain of its own, localhost only), bags read back with rosbags
and mcap-ros2-support; the lifecycle and the switch parameter through the real Jazzy ``ros2`` command line."""
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from helpers import graph_env
from test_isolation import one_line_error, simulate_joints, vsc


def _bag_messages(bag: Path, topic: str) -> list:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    messages = []
    for path in sorted(bag.glob("*.mcap")):
        with open(path, "rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            messages += [decoded for _, _, _, decoded in reader.iter_decoded_messages(topics=[topic])]
    return messages


def _rosbags_counts(bag: Path) -> dict:
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        return {c.topic: c.msgcount for c in reader.connections}


def _run(tmp_path, *args):
    result = vsc("run", "tvsc_two_link", "--manager", "--out", str(tmp_path / "bag"), "--json", "--no-figures", *args)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


@pytest.mark.ros
@pytest.mark.parametrize("layout", [[], ["--compose"]], ids=["recorder_apart", "recorder_composed"])
def test_lockstep_manager_run_equals_simulate_and_records_everything(tmp_path, layout):
    # composed, the recorder shares the manager's executor and falls behind the loop: lockstep is paced by
    # the recorder's ~/received counts (before, this layout lost about 1,000 of the 3,000 states)
    report = _run(tmp_path, *layout)
    assert report["layout"] == "manager"
    assert report["timing"]["loop"] == "process"
    # every metric equals the ROS-free simulation (a separate code path) to 1e-9 relative
    for ros_joint, sim_joint in zip(report["joints"], simulate_joints("tvsc_two_link", 3.0), strict=True):
        for key, expected in sim_joint.items():
            assert ros_joint[key] == (pytest.approx(expected, rel=1e-9, abs=1e-12) if isinstance(expected, float)
                                      else expected), key
    counts = report["counts"]
    assert counts["/joint_states"]["published"] == 3000
    assert all(c["published"] == c["recorded"] for c in counts.values()), counts
    by_rosbags = _rosbags_counts(tmp_path / "bag")
    assert by_rosbags["/joint_states"] == by_rosbags["/effort_command"] == by_rosbags["/vsc_manager/signals"] == 3000
    assert report["timing"]["dropped"] == 0 and report["timing"]["updated"] == 3000


@pytest.mark.ros
def test_switch_at_1_5_s_is_recorded_bumpless_and_settles(tmp_path):
    report = _run(tmp_path, "--switch", "1.5=model_smc")
    bag = tmp_path / "bag"
    (switch,) = [json.loads(m.data) for m in _bag_messages(bag, "/vsc_manager/switches")]
    assert (switch["from"], switch["to"]) == ("tvsc", "model_smc") and switch["t_s"] == pytest.approx(1.5)
    # active_controller follows the scheduled switch (written back: on /parameter_events like a ros2 param set)
    changes = [(e.node, p.name, p.value.string_value) for e in _bag_messages(bag, "/parameter_events")
               for p in e.changed_parameters]
    assert changes == [("/vsc_manager", "active_controller", "model_smc")], changes
    commands = _bag_messages(bag, "/effort_command")
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in commands]
    effort = np.array([m.effort for m in commands])
    k = int(np.argmin(np.abs(np.array(stamps) - 1.5)))
    assert np.allclose(effort[k], switch["effort_after"]) and np.allclose(effort[k - 1], switch["effort_before"])
    before = np.abs(np.diff(effort[k - 100:k], axis=0)).max(axis=0)
    assert np.all(np.abs(effort[k] - effort[k - 1]) <= before)
    assert all(j["final_abs_error_rad"] <= 0.01 for j in report["joints"]), report["joints"]
    # the run's own figures (from the applied effort in its bag) agree with the commands read here
    in_bag = report["switches"][0]["in_bag"]
    assert in_bag["effort_step_nm"] == pytest.approx(np.abs(effort[k] - effort[k - 1]), abs=1e-9)
    assert in_bag["largest_step_before_nm"] == pytest.approx(before, abs=1e-9) and in_bag["step_within_history"]


@pytest.mark.ros
def test_ivsc_keeps_the_ideal_response_and_switches_to_computed_torque_bumpless(tmp_path):
    """Paper 003: the IVSC response "can almost be maintained" at the ideal sliding-mode response (13)-(14);
    issue 17's bound 0.005 rad. Lockstep (the figures do not depend on this machine's timing)."""
    result = vsc("run", "ivsc_puma560", "--manager", "--switch", "1.0=computed_torque", "--out",
                 str(tmp_path / "bag"), "--json", "--no-figures")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert len(report["max_abs_deviation_from_ideal_rad"]) == 3
    assert max(report["max_abs_deviation_from_ideal_rad"]) <= 0.005, report["max_abs_deviation_from_ideal_rad"]
    (switch,) = report["switches"]
    assert (switch["from"], switch["to"]) == ("ivsc", "computed_torque") and switch["in_bag"]["step_within_history"]
    assert all(j["final_abs_error_rad"] <= 0.01 for j in report["joints"]), report["joints"]


@pytest.mark.ros
@pytest.mark.parametrize("layout", [[], ["--compose"]], ids=["recorder_apart", "recorder_composed"])
def test_realtime_manager_counts_add_up(tmp_path, layout):
    report = _run(tmp_path, "--mode", "realtime", "--duration", "2", *layout)
    timing, counts = report["timing"], report["counts"]
    assert timing["periods"] == 2000 == timing["updated"] + timing["skipped"]
    assert timing["loop"] == "process"
    # every period updated is published unless the queue dropped it, and every published one is recorded
    assert counts["/joint_states"]["published"] == timing["updated"] - timing["dropped"]
    assert all(c["published"] == c["recorded"] for c in counts.values()), counts
    assert len(report["joints"]) == 2 and all(np.isfinite(j["rms_error_rad"]) for j in report["joints"])


@pytest.mark.parametrize("args,needle", [(["--switch", "soon=model_smc"], "TIME=CONTROLLER"),
                                         (["--switch", "1.5=pid"], "unknown controller 'pid'")])
def test_bad_switch_is_one_line(tmp_path, args, needle):
    result = vsc("run", "tvsc_two_link", "--manager", "--out", str(tmp_path / "bag"), *args)
    one_line_error(result, needle)
    assert not (tmp_path / "bag").exists()


def test_switch_needs_manager(tmp_path):
    one_line_error(vsc("run", "tvsc_two_link", "--out", str(tmp_path / "bag"), "--switch", "1=model_smc"),
                   "--switch needs --manager")


# --- the real Jazzy command line ----------------------------------------------------------------------
def _ros2() -> str | None:
    """``VSC_ROS_JAZZY_ROS2`` (a ros2 executable; CI sets it), else ``ros2`` on PATH."""
    given = os.environ.get("VSC_ROS_JAZZY_ROS2")
    if given:
        return given if os.access(given, os.X_OK) else None
    return shutil.which("ros2")


ROS2 = _ros2()


@pytest.mark.ros
@pytest.mark.skipif(ROS2 is None, reason="no ros2 command: set VSC_ROS_JAZZY_ROS2 to a ros2 executable "
                                         "(../shared/jazzy-tools/install.sh VENV installs one) or put ros2 on PATH")
def test_lifecycle_and_switch_through_ros2cli(tmp_path):
    from vsc_ros.orchestration.domain import reserved_domain

    with reserved_domain(None, environ={}) as domain:
        env = graph_env(domain)
        config = Path(__file__).resolve().parents[1] / "config" / "tvsc_two_link.yaml"
        node = subprocess.Popen([sys.executable, "-m", "vsc_ros.ros.nodes.manager", "--ros-args", "--params-file",
                                 str(config), "-p", "mode:=realtime", "-p", "duration:=60.0",
                                 "-p", 'controllers:=["tvsc", "model_smc"]'],
                                env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            def ros2(verb, *args):
                # no daemon: one left by an earlier graph on this domain can hold a stale node list; on a loaded
                # machine discovery can take longer than the 3 s spin: "Node not found" is asked again
                for _ in range(3):
                    result = subprocess.run([ROS2, verb, *args[:1], "--no-daemon", "--spin-time", "3", *args[1:]],
                                            env=env, capture_output=True, text=True, timeout=60)
                    if "Node not found" not in result.stderr:
                        break
                return result

            deadline = time.monotonic() + 30
            while "unconfigured" not in (state := ros2("lifecycle", "get", "/vsc_manager")).stdout:
                assert time.monotonic() < deadline, state.stdout + state.stderr
                time.sleep(0.5)
            for transition in ("configure", "activate"):
                result = ros2("lifecycle", "set", "/vsc_manager", transition)
                assert "Transitioning successful" in result.stdout, result.stdout + result.stderr
            assert "active" in ros2("lifecycle", "get", "/vsc_manager").stdout
            time.sleep(1.0)
            described = ros2("param", "describe", "/vsc_manager", "active_controller").stdout
            # the choices are the loaded controllers, not every kind the package knows
            assert "one of: tvsc, model_smc" in described and "ivsc" not in described, described
            result = ros2("param", "set", "/vsc_manager", "active_controller", "model_smc")
            assert "successful" in result.stdout, result.stdout + result.stderr
            refused = ros2("param", "set", "/vsc_manager", "active_controller", "ivsc")
            assert "not loaded" in refused.stdout + refused.stderr
            time.sleep(0.5)
            assert "Transitioning successful" in ros2("lifecycle", "set", "/vsc_manager", "deactivate").stdout
            assert "inactive" in ros2("lifecycle", "get", "/vsc_manager").stdout
        finally:
            node.send_signal(2)
            out, err = node.communicate(timeout=30)
    assert node.returncode == 0, err
    assert "Traceback" not in err, err
    (report,) = [json.loads(line.split(" ", 1)[1]) for line in out.splitlines() if line.startswith("VSC_ROS_REPORT")]
    (switch,) = report["switches"]
    assert (switch["from"], switch["to"]) == ("tvsc", "model_smc") and switch["t_s"] > 0.5
    assert report["status"] == "inactive (holding position)"
    assert report["published"]["joint_states"] > 0 and report["published"]["switches"] == 1
