"""The URDF's limits as a real drive has them (issue 31, item 3), on example-robot-data's UR5 and Panda.

Expected values come from outside the code under test: the limits are read from the URDF's XML here
(``<limit effort= velocity= lower= upper=>``), the saturated share is counted by hand from the applied efforts
``simulate --csv`` wrote, and position crossings from its angles.
"""
from __future__ import annotations

import csv
import json
import sysconfig
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import vsc

from vsc_ros import scenarios
from vsc_ros.core.limits import JointLimits, limit_lines, limit_report

REPO = Path(__file__).resolve().parents[1]
SHARE = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix/share/example-robot-data/robots"
UR5 = SHARE / "ur_description/urdf/ur5_robot.urdf"
PANDA = SHARE / "panda_description/urdf/panda.urdf"


def urdf_limits(path: Path) -> dict[str, dict[str, float]]:
    """joint -> its <limit> attributes, from the XML alone."""
    root = ET.parse(path).getroot()
    return {joint.get("name"): {k: float(v) for k, v in joint.find("limit").attrib.items()}
            for joint in root.iter("joint") if joint.get("type") == "revolute"}


def ur5_file(tmp_path, **plant) -> Path:
    document = yaml.safe_load((REPO / "docs" / "examples" / "tvsc_ur5.yaml").read_text())
    document["/**"]["ros__parameters"].update(urdf_file=str(UR5), duration=1.0)
    document["/**"]["ros__parameters"]["plant"].update(plant)
    path = tmp_path / "ur5.yaml"
    path.write_text(yaml.safe_dump(document))
    return path


def csv_columns(path: Path, label: str, names) -> np.ndarray:
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    return np.array([[float(row[f"{label}.{name}"]) for name in names] for row in rows])


def test_the_plant_saturates_at_the_urdf_effort_and_reports_the_share_counted_by_hand(tmp_path):
    limits = urdf_limits(UR5)
    names = list(limits)
    samples = tmp_path / "samples.csv"
    result = vsc("simulate", ur5_file(tmp_path), "--json", "--csv", samples)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)["limits"]
    effort = csv_columns(samples, "effort", names)
    bound = np.array([limits[name]["effort"] for name in names])   # 150 150 150 28 28 28
    assert np.all(np.abs(effort) <= bound), np.abs(effort).max(axis=0)
    by_hand = [float(np.mean(np.abs(effort[:, j]) >= bound[j] * (1 - 1e-12))) for j in range(len(names))]
    assert by_hand[3] > 0.005   # wrist_1 asks for 33.5 N m of its 28 (docs/own-arm.md): it does saturate
    assert [row["saturated_share"] for row in report["joints"]] == by_hand
    assert [row["effort_limit"] for row in report["joints"]] == bound.tolist()
    text = vsc("simulate", ur5_file(tmp_path)).stdout
    assert f"effort saturated wrist_1_joint {100 * by_hand[3]:.2f}% of the periods" in text, text


def test_without_the_urdf_limits_the_command_goes_through(tmp_path):
    result = vsc("simulate", ur5_file(tmp_path, urdf_effort_limits=False), "--json")
    assert result.returncode == 0, result.stderr
    joints = json.loads(result.stdout)["joints"]
    assert joints[3]["peak_abs_effort"] > 28.0   # the unsaturated law's 33.5 N m on wrist_1


def test_a_scenario_without_limits_says_so_in_one_line():
    result = vsc("simulate", "tvsc_two_link", "--duration", "0.1")
    assert result.returncode == 0, result.stderr
    lines = [line for line in result.stdout.splitlines() if line.startswith("limits")]
    assert lines == ["limits: none (arm two_link: the paper's model has none)"], result.stdout


def test_a_controller_told_its_limits_saturates_its_own_command(tmp_path):
    bound = np.array([v["effort"] for v in urdf_limits(UR5).values()])
    params = scenarios.load(str(ur5_file(tmp_path)))
    free = scenarios.run_simulation(scenarios.build(params))
    own = scenarios.run_simulation(scenarios.build({**params, "saturate_command": True}))
    assert np.abs(free.commanded_effort).max(axis=0)[3] > bound[3]
    assert np.all(np.abs(own.commanded_effort) <= bound)
    np.testing.assert_array_equal(own.commanded_effort, own.effort)   # nothing left for the plant to clip


def test_a_position_limit_crossed_is_reported_with_its_first_time(tmp_path):
    """The Panda's joint 4 lives in [-3.0718, -0.0698] rad; a reference to +10 deg drives it past its upper bound."""
    limits = urdf_limits(PANDA)
    names = [f"panda_joint{i}" for i in range(1, 8)]
    pose = [0.0, 0.0, 0.0, -90.0, 0.0, 90.0, 0.0]
    target = [0.0, 0.0, 0.0, 10.0, 0.0, 90.0, 0.0]
    tree = {"scenario": "panda_past_limit", "arm": "urdf", "urdf_file": str(PANDA), "controller": "computed_torque",
            "duration": 1.0, "control_period": 0.001, "urdf": {"locked_joints": ["panda_finger_joint1",
                                                                                "panda_finger_joint2"]},
            "plant": {"initial_position_deg": pose},
            "reference": {"type": "step", "initial_deg": pose, "final_deg": target, "step_time": 0.1},
            "computed_torque": {"kp": [100.0] * 7, "kd": [20.0] * 7}}
    path = tmp_path / "panda.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": tree}}))
    samples = tmp_path / "samples.csv"
    result = vsc("simulate", path, "--json", "--csv", samples)
    assert result.returncode == 0, result.stderr
    q = csv_columns(samples, "q", names)
    t = np.arange(len(q)) * 0.001
    beyond = q[:, 3] > limits["panda_joint4"]["upper"]
    assert beyond.any()
    row = json.loads(result.stdout)["limits"]["joints"][3]
    assert row["position_exceeded_periods"] == int(beyond.sum())
    assert row["position_first_exceeded_s"] == pytest.approx(t[np.argmax(beyond)], abs=1e-12)
    assert all(r["position_exceeded_periods"] == 0 for i, r in enumerate(json.loads(result.stdout)["limits"]["joints"])
               if i != 3)
    text = vsc("simulate", path).stdout
    assert "limits: position limit crossed: panda_joint4 in" in text, text


def test_limit_report_by_hand():
    """Three periods, two joints: the share and the crossings a reader counts on the arrays."""
    limits = JointLimits(np.array([10.0, np.inf]), np.array([1.0, 2.0]), np.array([-1.0, -np.inf]),
                         np.array([1.0, np.inf]), "hand")
    report = limit_report(["a", "b"], [0.0, 0.1, 0.2], q=[[0.0, 0.0], [1.5, 9.0], [0.5, 0.0]],
                          q_dot=[[0.5, np.nan], [2.0, 3.0], [0.0, 0.0]], effort=[[10.0, 1e6], [-3.0, 0.0],
                                                                                   [-10.0, 0.0]], limits=limits)
    a, b = report["joints"]
    assert a["saturated_share"] == pytest.approx(2 / 3) and b["saturated_share"] is None
    assert (a["velocity_exceeded_periods"], a["velocity_first_exceeded_s"]) == (1, 0.1)
    assert (b["velocity_exceeded_periods"], b["velocity_first_exceeded_s"]) == (1, 0.1)   # NaN is not counted
    assert (a["position_exceeded_periods"], b["position_exceeded_periods"]) == (1, 0)
    assert limit_lines(report)[0] == "limits (hand): effort saturated a 66.67% of the periods"


@pytest.mark.ros
def test_a_lockstep_ros_run_saturates_as_simulate_and_analyze_reads_the_share_from_the_bag(tmp_path):
    """The ROS plant applies the same URDF limits (lockstep metrics equal to simulate's), and ``analyze`` of
    its bag, from the applied efforts recorded, gives the share simulate gives."""
    from helpers import without_domain_id
    from test_ros_run import assert_metrics_equal

    path, bag = ur5_file(tmp_path), tmp_path / "bag"
    ran = vsc("run", path, "--duration", "0.5", "--out", bag, "--json", "--no-figures", timeout=300,
              env=without_domain_id())
    assert ran.returncode == 0, ran.stderr[-3000:]
    analysed = vsc("analyze", bag, "--json", "--no-figures", timeout=300)
    assert analysed.returncode == 0, analysed.stderr[-3000:]
    simulated = vsc("simulate", path, "--duration", "0.5", "--json")
    ros, sim = json.loads(analysed.stdout), json.loads(simulated.stdout)
    assert_metrics_equal(ros, sim, rel=1e-9)
    assert ros["limits"] == sim["limits"] == json.loads(ran.stdout)["limits"]
    assert ros["limits"]["joints"][3]["saturated_share"] > 0
