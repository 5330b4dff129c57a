"""A payload on the UR5's tool flange (plant.payload_mass at plant.payload_position, plant only): its gravity by
hand and against Pinocchio's own appendBodyToJoint, the controller's model untouched, payload 0 = nominal."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from vsc_ros import scenarios

G0 = 9.81
#: example-robot-data's ur5_robot.urdf: tool0 sits 0.0823 m along wrist_3_link's y axis, its z axis (the flange
#: axis) along that y axis (origin xyz="0 0.0823 0" rpy="-pi/2 0 0"); a2 = 0.425, a3 = 0.39225 (UR5 DH)
FLANGE_Y, A2, A3 = 0.0823, 0.425, 0.39225


def arms(mass, offset, inertia=(0.0, 0.0, 0.0)):
    params = scenarios.apply_overrides(scenarios.load("ivsc_ur5"), [
        f"plant.payload_mass={mass}", f"plant.payload_position=[0,{FLANGE_Y + offset},0]"]
        + ([f"plant.payload_inertia=[{','.join(map(str, inertia))}]"] if any(inertia) else []))
    return scenarios.build_arm(params, nominal=False), scenarios.build_arm(params, nominal=True)


@pytest.mark.parametrize("q, levers", [
    # q = 0: the arm stretched along world x, the flange axis along world y (horizontal): the payload hangs
    # a2 + a3 from the shoulder-lift axis and a3 from the elbow's (both along y), on the wrist-1 axis; the
    # offset along the flange axis is parallel to those axes and adds no moment
    (np.zeros(6), lambda d: [0.0, A2 + A3, A3, 0.0, 0.0, 0.0]),
    # wrist 2 at +90 deg: its axis is world -z at q = 0 (the URDF pitches the chain by +90 deg at the
    # shoulder-lift and wrist-1 origins: Ry(pi) in all), so the flange axis turns from world +y to +x and
    # the payload reaches 0.0823 + d further out, now in front of the wrist-1 axis too
    (np.array([0.0, 0.0, 0.0, 0.0, np.pi / 2, 0.0]),
     lambda d: [0.0, A2 + A3 + FLANGE_Y + d, A3 + FLANGE_Y + d, FLANGE_Y + d, 0.0, 0.0]),
])
@pytest.mark.parametrize("mass, offset", [(5.0, 0.0), (2.5, 0.05), (1.0, 0.1)])
def test_payload_gravity_is_mass_times_lever_arm_by_hand(q, levers, mass, offset):
    """g'(q) - g(q) = -m g0 x (horizontal lever arm of the payload from each joint axis), by hand: a point mass
    at +x from a horizontal y axis is held by a torque of -m g0 x about it (gravity along -z)."""
    plant, nominal = arms(mass, offset)
    change = plant.gravity(q) - nominal.gravity(q)
    expected = -mass * G0 * np.array(levers(offset))
    assert np.allclose(change, expected, rtol=0, atol=1e-9)


def test_payload_equals_pinocchios_own_append_body_to_joint():
    """The plant's M(q), h(q, q_dot) and g(q) with a box payload equal those of the URDF model with the same body
    appended to wrist_3_joint by Pinocchio's appendBodyToJoint, at random states."""
    mass, offset, moments = 3.0, 0.07, (0.012, 0.02, 0.015)
    plant, nominal = arms(mass, offset, moments)
    reference = pin.Model(nominal.model)
    body = pin.Inertia(mass, np.array([0.0, FLANGE_Y + offset, 0.0]), np.diag(moments))
    # wrist_3_link's frame is wrist_3_joint's frame in this URDF (no origin between them)
    reference.appendBodyToJoint(reference.getJointId("wrist_3_joint"), body, pin.SE3.Identity())
    data = reference.createData()
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, v = rng.uniform(-np.pi, np.pi, 6), rng.uniform(-2, 2, 6)
        assert np.allclose(plant.mass_matrix(q), pin.crba(reference, data, q), rtol=0, atol=1e-12)
        assert np.allclose(plant.gravity(q), pin.computeGeneralizedGravity(reference, data, q), rtol=0, atol=1e-10)
        assert np.allclose(plant.bias(q, v), pin.rnea(reference, data, q, v, np.zeros(6)), rtol=0, atol=1e-10)


def test_the_controllers_model_keeps_the_nominal_arm():
    """With a 5 kg payload every law's model (Scenario.model) is the nominal arm, the plant is not."""
    q = np.zeros(6)
    bare = scenarios.build_arm(scenarios.load("ivsc_ur5"), nominal=True)
    for law in ("tvsc", "ivsc", "model_smc", "computed_torque"):
        scenario = scenarios.build(scenarios.apply_overrides(scenarios.load(f"{law}_ur5"), [
            "plant.payload_mass=5", f"plant.payload_position=[0,{FLANGE_Y + 0.1},0]"]))
        assert np.array_equal(scenario.model.gravity(q), bare.gravity(q))
        assert np.array_equal(scenario.model.mass_matrix(q), bare.mass_matrix(q))
        assert not np.allclose(scenario.plant.gravity(q), bare.gravity(q))


@pytest.mark.parametrize("law", ["ivsc", "computed_torque"])
def test_payload_zero_is_the_nominal_run_bit_for_bit(law):
    nominal = scenarios.run_simulation(scenarios.build(scenarios.load(f"{law}_ur5")), duration=0.3)
    zero = scenarios.run_simulation(scenarios.build(scenarios.apply_overrides(scenarios.load(f"{law}_ur5"), [
        "plant.payload_mass=0"])), duration=0.3)
    assert np.array_equal(zero.q, nominal.q) and np.array_equal(zero.effort, nominal.effort)
    loaded = scenarios.run_simulation(scenarios.build(scenarios.apply_overrides(scenarios.load(f"{law}_ur5"), [
        "plant.payload_mass=2", f"plant.payload_position=[0,{FLANGE_Y},0]"])), duration=0.3)
    assert not np.array_equal(loaded.q, nominal.q)   # the comparison can fail


def test_the_payload_study_compares_the_laws_against_the_payload(tmp_path):
    """``vsc-ros montecarlo ivsc_ur5 --controllers ...`` finds the UR5's scenarios (named by their suffix, not by
    ``arm: urdf``) and writes the laws against the payload: its table's bins hold the samples the JSON has, and
    each bin's max is the largest worst-joint value of those samples, read back from the JSON."""
    import json

    import helpers
    out = tmp_path / "study"
    result = helpers.vsc("montecarlo", "ivsc_ur5", "--samples", "6", "--workers", "1", "--duration", "0.05",
                         "--vary", "plant.payload_mass=uniform(0,5)",
                         "--vary", "plant.payload_position[2]=uniform(0.0823,0.1823)",
                         "--controllers", "ivsc,computed_torque", "--out", out, timeout=300)
    assert result.returncode == 0, result.stderr
    assert (out / "figures" / "comparison_vs_payload_mass.png").stat().st_size > 10_000
    rows = [line.split("|") for line in (out / "comparison_vs_payload_mass.md").read_text().splitlines()[2:]]
    for law, metric, block in (("ivsc", "max_ideal_deviation_rad", rows[:5]),
                               ("computed_torque", "rms_error_rad", rows[5:])):
        runs = json.loads((out / f"{law}_ur5.json").read_text())["runs"]
        assert law in block[0][1] and metric in block[0][1]
        for cells in block:
            low, high = map(float, cells[2].split("-"))
            inside = [r for r in runs if low <= r["parameters"]["plant.payload_mass"] <= high]
            assert int(cells[3]) == len(inside)
            if inside:
                worst = max(max(j[metric] for j in r["joints"]) for r in inside)
                assert float(cells[5]) == pytest.approx(worst, rel=1e-2)
        assert sum(int(cells[3]) for cells in block) == 6
