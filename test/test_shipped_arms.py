"""The shipped UR5 and Panda scenarios (issue 31, item 1): every law on each arm of example-robot-data, URDFs no
one here wrote.

Bounds: the final errors docs/own-arm.md states (each under the issue's 0.01 rad); the references are checked
against the URDF's XML limits (read here, not through the code under test); MuJoCo, an independent engine, must
give the rk4 plant's metrics to 1e-6.
"""
from __future__ import annotations

import json
import math
import sysconfig
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from helpers import vsc

from vsc_ros import scenarios

SHARE = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix/share/example-robot-data/robots"
URDF = {"ur5": SHARE / "ur_description/urdf/ur5_robot.urdf", "panda": SHARE / "panda_description/urdf/panda.urdf"}
#: the largest final |e| over the joints (rad), as docs/own-arm.md states them (measured, with a margin of ~1.5)
FINAL_ERROR_BOUND = {"tvsc_ur5": 0.006, "ivsc_ur5": 1e-5, "model_smc_ur5": 5e-4, "computed_torque_ur5": 1e-4,
                     "tvsc_panda": 0.01, "ivsc_panda": 1e-5, "model_smc_panda": 5e-4, "computed_torque_panda": 1e-4}
SHIPPED = sorted(FINAL_ERROR_BOUND)


def revolute_limits(arm: str) -> dict[str, tuple[float, float]]:
    root = ET.parse(URDF[arm]).getroot()
    return {j.get("name"): (float(j.find("limit").get("lower")), float(j.find("limit").get("upper")))
            for j in root.iter("joint") if j.get("type") == "revolute"}


@pytest.fixture(autouse=True)
def own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("VSC_ROS_TABLE_CACHE", str(tmp_path / "tables"))


def test_eight_scenarios_are_shipped():
    assert [n for n in scenarios.scenario_names() if n.endswith(("_ur5", "_panda"))] == SHIPPED


@pytest.mark.parametrize("name", SHIPPED)
def test_the_reference_moves_every_joint_within_its_urdf_limits(name):
    arm = name.rsplit("_", 1)[1]
    scenario = scenarios.build(scenarios.load(name))
    limits = revolute_limits(arm)
    assert list(scenario.model.joint_names) == list(limits)   # the Panda's fingers: locked, not driven
    t = np.arange(0.0, scenario.duration, 0.001)
    start = np.radians(scenario.params["plant.initial_position_deg"])   # the arm starts there, at rest
    q_ref = np.array([start] + [scenario.reference(time)[0] for time in t])
    lower, upper = np.array(list(limits.values())).T
    assert np.all(q_ref >= lower) and np.all(q_ref <= upper)
    assert np.all(q_ref.max(axis=0) - q_ref.min(axis=0) >= math.radians(14.9)), np.degrees(np.ptp(q_ref, axis=0))


@pytest.mark.parametrize("name", SHIPPED)
def test_simulate_tracks_every_joint_to_the_stated_bound_and_mujoco_agrees(name):
    rk4 = vsc("simulate", name, "--json", timeout=300)
    assert rk4.returncode == 0, rk4.stderr
    report = json.loads(rk4.stdout)
    final = max(j["final_abs_error_rad"] for j in report["joints"])
    assert final <= FINAL_ERROR_BOUND[name], final
    for row in report["limits"]["joints"]:   # within the URDF's limits, none reached
        assert row["saturated_share"] == 0.0 and row["velocity_exceeded_periods"] == 0, row
        assert row["position_exceeded_periods"] == 0, row
    mujoco = json.loads(vsc("simulate", name, "--json", "--set", "plant.engine=mujoco", timeout=300).stdout)
    for ours, theirs in zip(report["joints"], mujoco["joints"]):
        for key, value in ours.items():
            if key != "name" and value is not None:
                assert theirs[key] == pytest.approx(value, rel=1e-6, abs=1e-12), (ours["name"], key)


@pytest.mark.parametrize("arm", ["ur5", "panda"])
def test_the_default_tvsc_table_builds_within_30_s_and_500_mb_and_is_cached(arm):
    result = vsc("table", "--arm", arm, "--stats", "--format", "json", timeout=300)
    assert result.returncode == 0, result.stderr
    stats = json.loads(result.stdout)
    assert stats["from_model"] and stats["origin"] == "built"
    assert stats["build_s"] <= 30.0 and stats["peak_rss_mib"] <= 500.0, stats
    assert stats["second_run"] == "cache" and stats["second_run_s"] < 1.0, stats


@pytest.mark.ros
@pytest.mark.parametrize("name", ["tvsc_panda"])   # the locked fingers through every node
def test_a_lockstep_ros_run_equals_simulate_and_analyze_reads_it_back(name, tmp_path):
    from helpers import without_domain_id
    from test_ros_run import assert_metrics_equal

    bag = tmp_path / "bag"
    ran = vsc("run", name, "--duration", "0.3", "--out", bag, "--json", "--no-figures", timeout=300,
              env=without_domain_id())
    assert ran.returncode == 0, ran.stderr[-3000:]
    simulated = json.loads(vsc("simulate", name, "--duration", "0.3", "--json", timeout=300).stdout)
    assert_metrics_equal(json.loads(ran.stdout), simulated, rel=1e-9)
    analysed = vsc("analyze", bag, "--json", "--no-figures", timeout=300)
    assert analysed.returncode == 0, analysed.stderr[-3000:]
    assert json.loads(analysed.stdout)["limits"] == simulated["limits"]
