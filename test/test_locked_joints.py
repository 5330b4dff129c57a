"""Joints locked by name (``urdf.locked_joints``) on example-robot-data's Franka Panda, a URDF no one here wrote.

Expected values come from Pinocchio's full model, not from the reduction under test: with the fingers held at
p (their velocity and acceleration zero), the arm joints' mass matrix is the 7 x 7 block of the full M(q, p)
and their h + g the first 7 entries of the full nonLinearEffects (the fingers' rows are the constraint forces).
"""
from __future__ import annotations

import json
import sysconfig
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml
from helpers import vsc

from vsc_ros.core.models.pinocchio_arm import PinocchioArm
from vsc_ros.scenarios.factories import build_arm
from vsc_ros.scenarios.files import ScenarioError

PANDA = (Path(sysconfig.get_paths()["purelib"])
         / "cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf")
FINGERS = ["panda_finger_joint1", "panda_finger_joint2"]


def full_panda() -> pin.Model:
    assert PANDA.is_file(), f"{PANDA}: pip install -r requirements.txt (example-robot-data)"
    return pin.buildModelFromUrdf(str(PANDA))


@pytest.mark.parametrize("opening", [0.0, 0.03])
def test_the_locked_panda_has_the_full_models_dynamics_with_the_fingers_held(opening):
    full = full_panda()
    arm = PinocchioArm.from_urdf(PANDA, locked_joints=FINGERS, locked_positions=[opening])
    assert arm.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    np.testing.assert_array_equal(arm.effort_limits, [87, 87, 87, 87, 12, 12, 12])  # the URDF's <limit effort>
    data = full.createData()
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = rng.uniform(full.lowerPositionLimit[:7], full.upperPositionLimit[:7])
        q_dot = rng.uniform(-1.0, 1.0, 7)
        q_full = np.concatenate([q, [opening, opening]])
        v_full = np.concatenate([q_dot, [0.0, 0.0]])
        M_full = pin.crba(full, data, q_full)
        M_full = np.triu(M_full) + np.triu(M_full, 1).T
        np.testing.assert_allclose(arm.mass_matrix(q), M_full[:7, :7], rtol=0, atol=1e-12)
        np.testing.assert_allclose(arm.gravity(q), pin.computeGeneralizedGravity(full, data, q_full)[:7],
                                   rtol=0, atol=1e-10)
        np.testing.assert_allclose(arm.bias(q, q_dot), pin.nonLinearEffects(full, data, q_full, v_full)[:7],
                                   rtol=0, atol=1e-10)
        tau = rng.uniform(-10, 10, 7)
        expected = np.linalg.solve(M_full[:7, :7], tau - pin.nonLinearEffects(full, data, q_full, v_full)[:7])
        np.testing.assert_allclose(arm.forward_dynamics(q, q_dot, tau), expected, rtol=1e-9, atol=1e-9)


def test_the_fingers_open_change_the_arm_a_little_not_nothing():
    """The locked position matters (the fingers' masses move): 0 and 0.04 m give different M at the same q."""
    shut = PinocchioArm.from_urdf(PANDA, locked_joints=FINGERS)
    open_ = PinocchioArm.from_urdf(PANDA, locked_joints=FINGERS, locked_positions=[0.04, 0.04])
    q = np.array([0.1, -0.3, 0.2, -1.5, 0.4, 1.2, -0.5])
    assert not np.allclose(shut.mass_matrix(q), open_.mass_matrix(q), rtol=0, atol=1e-9)


def params(**extra) -> dict:
    return {"scenario": "panda", "arm": "urdf", "urdf_file": str(PANDA), "controller": "model_smc",
            "duration": 1.0, "control_period": 0.001, **extra}


@pytest.mark.parametrize("extra, line", [
    ({}, "joint 'panda_finger_joint1' is prismatic (it moves in metres; hold it with urdf.locked_joints)"),
    ({"urdf.locked_joints": ["panda_finger_joint1"]}, "joint 'panda_finger_joint2' is prismatic"),
    ({"urdf.locked_joints": FINGERS + ["thumb"]}, "urdf.locked_joints: 'thumb' not a joint of model 'panda'"),
    ({"urdf.locked_joints": FINGERS, "urdf.locked_positions": [0.05]},
     "urdf.locked_positions: panda_finger_joint1 at 0.05 is outside its limits [0, 0.04]"),
    ({"urdf.locked_joints": FINGERS, "urdf.locked_positions": [0.0, 0.0, 0.0]},
     "urdf.locked_positions needs 2 values (one per locked joint) or one, has 3"),
])
def test_a_prismatic_joint_is_refused_only_when_not_locked(extra, line):
    with pytest.raises(ScenarioError) as error:
        build_arm(params(**extra), nominal=True)
    assert line in str(error.value)


def test_simulate_runs_the_panda_with_the_fingers_locked_from_a_scenario_file(tmp_path):
    """The user's way: a scenario file naming the fingers, no URDF edit; exit 0 and seven joints in the table."""
    pose = [0.0, 0.0, 0.0, -90.0, 0.0, 90.0, 0.0]
    tree = {"scenario": "my_panda", "arm": "urdf", "urdf_file": str(PANDA), "controller": "model_smc",
            "duration": 0.05, "control_period": 0.001, "urdf": {"locked_joints": FINGERS},
            "plant": {"initial_position_deg": pose}, "reference": {"type": "hold", "final_deg": pose},
            "sliding_mode": {"c": [4.0] * 7, "beta": [45.0] * 7, "boundary_layer": [0.05] * 7}}
    path = tmp_path / "my_panda.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": tree}}))
    result = vsc("simulate", path, "--json")
    assert result.returncode == 0, result.stderr
    assert [j["name"] for j in json.loads(result.stdout)["joints"]] == [f"panda_joint{i}" for i in range(1, 8)]
