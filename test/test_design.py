"""Gain design (vsc-ros design): the papers' condition terms against hand computations and Pinocchio."""
import functools

import numpy as np
import pinocchio as pin
import pytest
import yaml

import helpers
from vsc_ros import scenarios
from vsc_ros.core.control import conditions
from vsc_ros.core.models import make_arm
from vsc_ros.core.models.uncertainty import PlantUncertainty, uncertain_plant
from vsc_ros.studies import design


#: a one-joint pendulum: 2 kg, centre of mass 0.3 m out, 0.5 kg m^2 about it, so M0 = 0.5 + 2 * 0.3^2
#: = 0.68 kg m^2 and g0(q) = 2 * 9.81 * 0.3 cos q = 5.886 cos q N m (q = 0 horizontal)
PENDULUM = """<?xml version="1.0"?>
<robot name="pendulum">
  <link name="base_link"/>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-6.3" upper="6.3" effort="200" velocity="20"/>
  </joint>
  <link name="link1">
    <inertial><origin xyz="0.3 0 0" rpy="0 0 0"/><mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.5" iyz="0" izz="0.5"/></inertial>
  </link>
</robot>
"""


def _pendulum_scenario(tmp_path, controller):
    urdf = tmp_path / "pendulum.urdf"
    urdf.write_text(PENDULUM)
    common = {"arm": "urdf", "urdf_file": str(urdf), "controller": controller, "duration": 0.5,
              "control_period": 0.001,
              "plant": {"initial_position_deg": [0.0], "initial_velocity": [0.0], "effort_limit": [0.0],
                        "disturbance_constant": [0.0], "disturbance_amplitude": [0.0],
                        "disturbance_frequency": [0.0]}}
    if controller == "tvsc":
        common.update(reference={"type": "hold", "final_deg": [0.0]},
                      sliding_mode={"c": [4.0], "beta": [45.0], "boundary_layer": [0.05],
                                    "velocity_source": "difference"},
                      table={"step_deg": 10.0, "min_deg": -180.0, "max_deg": 180.0,
                             "mean_velocity": [np.pi / 2], "interpolation": "nearest", "averaging": True,
                             "joints": ["joint1"]})
    else:
        common.update(reference={"type": "step", "initial_deg": [0.0], "final_deg": [57.29577951308232],
                                 "step_time": 0.0},
                      ivsc={"gains_from": "poles", "pole_real": [-20.0], "pole_imag": [15.0],
                            "position_gain": [-500.0], "velocity_gain": [-10.0], "constant_gain": [-1.0],
                            "delta_constant": [0.1], "delta_error_gain": [10.0],
                            "switching_function": "continuous", "velocity_source": "measured"})
    path = tmp_path / f"pendulum_{controller}.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": common}}))
    return path


def test_ivsc_position_condition_sup_is_the_hand_computation(tmp_path):
    """(23a) on one joint with m scaled by s in [1, 3]: M = s M0, Delta i = 1/s - 1, so
    sup |Delta i| c (1 + k) = (2/3) 40 (1 + 15.625) = 443.33 (c = 40, k = 15.625 from poles -20 +/- 15j)."""
    base = scenarios.load(str(_pendulum_scenario(tmp_path, "ivsc")))
    report = design.design(base, ["mass_scale[1]=uniform(1, 3)"], samples=4, tube_rad=0.05)
    row = report["conditions"]["gains"]["ivsc.position_gain"]
    assert row["bound"][0] == pytest.approx(2 / 3 * 40 * 16.625, rel=1e-9)
    assert row["satisfied"] == [True]                        # |Psi| = 500 > 443.33
    assert row["proposed"][0] == pytest.approx(-1.2 * 443.333333, rel=1e-6)
    # one joint: no Coriolis matrix, so (23b)'s Delta b = 0 at every point
    assert report["conditions"]["gains"]["ivsc.velocity_gain"]["bound"] == [0.0]


def test_tvsc_conditions_are_the_hand_computation(tmp_path):
    """Paper 000 on the pendulum held at q = 0 (a grid point), tube 0, mass scale s in [1, 3]:
    mu* = 0.68 s, mu^ = 0.68, so (11)'s row sum is |1/s - 1| -> sup 2/3, epsilon = 1/3;
    tau* = 5.886 s (at rest), tau^ = 5.886 - 0.68 c v (c = 4, v = pi/2), so the table term
    |5.886 (s - 1) + 0.68 c v| / (0.68 s) is largest at s = 3: 7.8649; beta of (13) = 7.8649 / (1/3)."""
    base = scenarios.load(str(_pendulum_scenario(tmp_path, "tvsc")))
    report = design.design(base, ["mass_scale[1]=uniform(1, 3)"], samples=4, tube_rad=0.0, tube_velocity=0.0)
    table_term = (5.886 * 2 + 0.68 * 4 * np.pi / 2) / (0.68 * 3)
    assert report["sup"]["row_sum"][0] == pytest.approx(2 / 3, rel=1e-9)
    assert report["conditions"]["epsilon"] == pytest.approx(1 / 3, rel=1e-9)
    assert report["sup"]["table_term"][0] == pytest.approx(table_term, rel=1e-9)
    assert report["sup"]["inertia_term"] == [0.0]            # a held reference: alpha x_d_dot = 0
    assert report["conditions"]["bound_13"][0] == pytest.approx(3 * table_term, rel=1e-9)
    assert report["conditions"]["bound_15"][0] == pytest.approx(3 * table_term, rel=1e-9)  # one joint: the same
    assert report["conditions"]["gains"]["sliding_mode.beta"]["satisfied"] == [True]  # 45 > 23.6
    # the sampled loop: K = mu* ^-1 mu^ = 1/s, largest at s = 1, so lambda Ts = 45 * 0.001 / 0.05 = 0.9, and the
    # layer for the proposed beta = 1.2 * 3 * table_term: K beta Ts = 1.2 * 3 * 7.8649 * 0.001
    assert report["sampled_loop"]["current"] == pytest.approx([0.9], rel=1e-9)
    assert report["sampled_loop"]["layer_needed"] == pytest.approx([1.2 * 3 * table_term * 0.001], rel=1e-9)


def test_coriolis_matrix_is_pinocchios():
    """C of h = C q_dot (Christoffel) against pinocchio.computeCoriolisMatrix on the PUMA 560 and a loaded one."""
    for arm in (make_arm("puma560"), uncertain_plant(make_arm("puma560"), PlantUncertainty(mass_scale=(1, 1, 3)))):
        q, q_dot = np.array([0.3, -0.7, 1.1]), np.array([1.2, -0.4, 2.0])
        data = arm.model.createData()
        expected = pin.computeCoriolisMatrix(arm.model, data, q, q_dot)
        assert np.allclose(conditions.coriolis_matrix(arm, q, q_dot), expected, rtol=1e-9, atol=1e-9)


def test_per_joint_gain_bound_solves_the_worst_case_system():
    """K_ii beta_i - sum |K_ij| beta_j = T_i with inf K = (0.5, 0.8), coupling 0.2 / 0.1, T = (1, 2):
    0.5 b1 - 0.2 b2 = 1, -0.1 b1 + 0.8 b2 = 2 -> b2 = 2.1 / 0.76 * ..., solved by hand: det = 0.38,
    b1 = (0.8 * 1 + 0.2 * 2) / 0.38 = 3.1579, b2 = (0.1 * 1 + 0.5 * 2) / 0.38 = 2.8947."""
    beta = conditions.tvsc_per_joint_gain_bound([0.5, 0.2], [[0.0, 0.2], [0.1, 0.0]], [1.0, 2.0])
    assert beta == pytest.approx([1.2 / 0.38, 1.1 / 0.38], rel=1e-12)
    # a joint whose own switching gain acts against it (inf K_22 <= 0): no beta
    assert np.all(np.isinf(conditions.tvsc_per_joint_gain_bound([0.5, 1.05], [[0, 0.2], [1.0, 0]], [1.0, 2.0])))


def test_paper_000_box_fails_condition_11_with_the_exact_model_too():
    """The docs/robustness.md box (m2 x U(1,3), k2^2 x U(1,6)) at its corner m2 x 1, k2^2 x 6, q2 = 0: by hand from
    M0 = [[2.08 + 0.72, 1.04], [1.04, 0.68]] and the plant's I2 = 3, M = [[4.58 + 0.72, 3.54], [3.54, 3.18]]:
    K_22 = [M^-1 M0]_22 = (M11 * 0.68 - M12 * 1.04) / det M = (3.604 - 3.6816) / 4.3224 = -0.01795 < 0."""
    base = scenarios.load("model_smc_two_link")
    plant = scenarios.build_arm(scenarios.apply_overrides(base, ["mass_scale=[1,1]", "gyration_scale=[1,6]"]),
                                nominal=False)
    model = scenarios.build_arm(base, nominal=True)
    q = np.array([0.5, 0.0])
    terms = conditions.tvsc_terms(plant, model.bias(q, np.zeros(2)), model.mass_matrix(q), q, np.zeros(2),
                                  np.array([4.0, 3.0]), np.zeros(2))
    det = 5.30 * 3.18 - 3.54 ** 2
    assert 1 - terms["diagonal_loss"][1] == pytest.approx((5.30 * 0.68 - 3.54 * 1.04) / det, abs=2e-3)
    assert terms["row_sum"][1] > 1                           # (11) fails: no grid step can pass it


#: the installed console script, as a user runs it
_vsc = functools.partial(helpers.vsc, command=helpers.VSC_SCRIPT, timeout=300)


def test_design_writes_a_scenario_with_the_proposed_gains(tmp_path):
    scenario = _pendulum_scenario(tmp_path, "ivsc")
    out = tmp_path / "designed.yaml"
    result = _vsc("design", str(scenario), "--vary", "mass_scale[1]=uniform(1, 3)", "--samples", "2", "--out", str(out))
    assert result.returncode == 0, result.stderr
    designed = scenarios.load(str(out))
    assert designed["ivsc.position_gain"][0] == pytest.approx(-1.2 * 443.333333, rel=1e-6)
    assert designed["ivsc.constant_gain"][0] < 0 and designed["scenario"].endswith("_designed")
    assert "ivsc.position_gain" in result.stdout and "written" in result.stdout


@pytest.mark.parametrize("args, needle", [
    (["tvsc_two_link", "--margin", "0.5"], "--margin must be"),
    (["computed_torque_two_link", "--vary", "mass_scale[2]=uniform(1,3)"], "has no switching gain"),
    (["tvsc_two_link", "--vary", "beta=uniform(1,3)"], "not a plant parameter"),
    (["tvsc_two_link", "--samples", "2"], "no gain satisfies"),   # with --out: the box admits no beta
])
def test_bad_design_input_is_one_line_and_writes_nothing(tmp_path, args, needle):
    out = tmp_path / "designed.yaml"
    result = _vsc("design", *args, "--out", str(out))
    assert result.returncode == 2
    assert needle in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_verify_runs_current_and_proposed_gains_on_the_same_plants(tmp_path):
    """--verify K: the Monte Carlo engine on the box's K samples, once with the scenario's gains, once with the
    proposed ones (the same drawn plants: the same seed and --vary terms)."""
    import json

    scenario = _pendulum_scenario(tmp_path, "ivsc")
    result = _vsc("design", str(scenario), "--vary", "mass_scale[1]=uniform(1, 3)", "--samples", "2",
                  "--verify", "3", "--workers", "1", "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    current, proposed = report["verification"]
    assert [r["parameters"] for r in current["runs"]] == [r["parameters"] for r in proposed["runs"]]
    assert len(current["runs"]) == 3
    psi = report["conditions"]["gains"]["ivsc.position_gain"]["proposed"][0]
    assert any(s.startswith("ivsc.position_gain=") and repr(psi) in s for s in proposed["set"])
    assert "ivsc.position_gain=[-500.0]" in current["set"]      # the scenario's own gain


def test_ivsc_sliding_deficit_is_the_hand_computation(tmp_path):
    """(8) with sign(sigma) on the pendulum, mass x 3, at rest at theta = 0, z = 0 (sigma = 0), theta_d = 1 rad:
    Delta i = 1/3 - 1, f = Delta i c k (theta_d - theta) + M^-1 Delta W = -(2/3) 625 - (2 * 5.886) / (3 * 0.68),
    a = |phi| (theta - k z = 0, theta_dot = 0), deficit = |f| - (1 + Delta i) |phi|."""
    base = scenarios.load(str(_pendulum_scenario(tmp_path, "ivsc")))
    model = scenarios.build_arm(base, nominal=True)
    plant = uncertain_plant(model, PlantUncertainty(mass_scale=(3.0,)))
    zero = np.zeros((1, 1))
    for phi in (-1.0, -3000.0):
        terms = conditions.ivsc_terms(plant, model, zero, zero, zero, np.ones((1, 1)), np.array([40.0]),
                                      np.array([15.625]), (np.array([-500.0]), np.array([-10.0]), np.array([phi])))
        drift = 2 / 3 * 625 + 2 * 9.81 * 0.3 * 2 / (3 * 0.68)
        assert terms["sliding_deficit"][0, 0] == pytest.approx(drift - abs(phi) / 3, rel=1e-9)


def _two_link_inertia_at_q2_zero(gyration_scale_2: float) -> np.ndarray:
    """The physical two-link arm (2 kg links, centre of mass 0.3 m, I_c 0.5 kg m^2, l1 0.6 m), link 2's I_c x s."""
    from vsc_ros.core.models.two_link import TwoLinkArm

    arm = TwoLinkArm(mass=(2.0, 2.0), com_x=(0.3, 0.3), com_y=(0.0, 0.0), inertia=(0.5, 0.5 * gyration_scale_2))
    return arm.mass_matrix(np.array([[0.7, 0.0]]))            # (1, 2, 2): one state, q2 = 0


def test_no_table_satisfies_condition_11_on_the_paper_000_box():
    """The nominal plant A (M_A = [[2.80, 1.04], [1.04, 0.68]] at q2 = 0) and plant B with k2^2 x s
    (I2 = 0.5 s: M_B = M_A + D e e^T, e = (1, 1), D = 0.5 (s - 1)): M_A^-1 M_B = I + D M_A^-1 e e^T,
    M_A^-1 e = (0.68 - 1.04, 2.80 - 1.04) / 0.8224 = (-0.36, 1.76) / 0.8224, so row 1 is
    (1 - 0.36 D / 0.8224, -0.36 D / 0.8224): no positive entry once D >= 0.8224 / 0.36, s >= 5.569.
    At s = 6 (D = 2.5): (-0.09436, -1.09436): with sgn sigma = (+, +), a switching torque that drives both
    sigma of B toward 0 drives sigma_1 of A away, whatever mu^ and beta > 0; at s = 5.5 no pair shows it."""
    nominal = _two_link_inertia_at_q2_zero(1.0)
    assert nominal[0] == pytest.approx(np.array([[2.80, 1.04], [1.04, 0.68]]), abs=1e-9)
    found = conditions.switching_sign_obstruction(np.stack([nominal, _two_link_inertia_at_q2_zero(6.0)]))
    assert found is not None
    assert found["plants"] == (1, 0) and found["joint"] == 0 and found["signs"] == [1.0, 1.0]
    assert found["row"] == pytest.approx([1 - 0.36 * 2.5 / 0.8224, -0.36 * 2.5 / 0.8224], rel=1e-9)
    assert conditions.switching_sign_obstruction(np.stack([nominal, _two_link_inertia_at_q2_zero(5.5)])) is None
    assert conditions.switching_sign_obstruction(np.stack([nominal, _two_link_inertia_at_q2_zero(5.6)])) is not None


def test_design_reports_that_no_table_passes_on_the_monte_carlo_box():
    """vsc-ros design on the two-link box of the Monte Carlo: (11) fails, the certificate is found, nothing proposed."""
    base = scenarios.load("tvsc_two_link")
    report = design.design(base, ["mass_scale[2]=uniform(1,3)", "gyration_scale[2]=uniform(1,6)"], samples=0)
    found = report["conditions"]
    assert not found["condition_11"] and found["obstruction"] is not None
    assert found["obstruction"]["largest"] <= 0
    assert found["gains"]["sliding_mode.beta"]["proposed"] is None
    assert "no table at all satisfies (11)" in design.format_report(report)


def test_ivsc_sliding_requirement_and_sampled_gain_are_the_hand_computation(tmp_path):
    """The pendulum, mass x 3 (Delta i = 1/3 - 1 = -2/3, M = 2.04), at theta = 0.2, theta_dot = 1, z = 0,
    theta_d = 1, Psi = -500, Phi = -10, phi = -1000, c = 40, k = 15.625, delta = 0.1 + 10 |theta - theta_d|:
    f = M^-1 Delta W - Delta i c theta_dot + Delta i c k (theta_d - theta)
      = -2 (5.886 cos 0.2) / 2.04 + (2/3) 40 - (2/3) 625 (0.8); A = 500 (0.2) + 10 (1) = 110, a = 1110;
    (8) needs (1/3) |phi| >= |f| - (1/3) A (margin 1) or 1.2 |f| - (1/3) A; lambda Ts = (1/3) 1110 0.001 / 8.1."""
    base = scenarios.load(str(_pendulum_scenario(tmp_path, "ivsc")))
    model = scenarios.build_arm(base, nominal=True)
    plant = uncertain_plant(model, PlantUncertainty(mass_scale=(3.0,)))

    def one(v):
        return np.array([[v]])

    terms = conditions.ivsc_terms(plant, model, one(0.2), one(1.0), one(0.0), one(1.0), np.array([40.0]),
                                  np.array([15.625]), (np.array([-500.0]), np.array([-10.0]), np.array([-1000.0])),
                                  margin=1.2, layer=(np.array([0.1]), np.array([10.0]), 0.001))
    drift = abs(-2 * 5.886 * np.cos(0.2) / 2.04 + 2 / 3 * 40 - 2 / 3 * 625 * 0.8)
    assert terms["sliding_requirement"][0, 0] == pytest.approx(drift - 110 / 3, rel=1e-9)
    assert terms["sliding_requirement_with_margin"][0, 0] == pytest.approx(1.2 * drift - 110 / 3, rel=1e-9)
    assert terms["diagonal_loss"][0, 0] == pytest.approx(2 / 3, rel=1e-12)
    assert terms["sampled_gain"][0, 0] == pytest.approx(1110 / 3 * 0.001 / 8.1, rel=1e-9)
    assert terms["layer_needed"][0, 0] == pytest.approx(1110 / 3 * 0.001 - 8.0, rel=1e-9)


def test_constant_gain_from_sliding_solves_the_worst_case_system():
    """inf (1 + Delta i_ii) = (0.5, 0.8), sup |Delta i_12| = 0.1, |Delta i_21| = 0.05, margin 1.2, r = (10, 20):
    0.5 p1 - 0.12 p2 = 10, -0.06 p1 + 0.8 p2 = 20, det 0.3928: p1 = 10.4 / 0.3928, p2 = 10.6 / 0.3928;
    a requirement <= 0 needs no phi; a joint with 1 + Delta i_ii <= 0 admits none."""
    deviation = [[0.5, 0.1], [0.05, 0.2]]                     # the diagonal is not used
    phi = conditions.ivsc_constant_gain_from_sliding([10.0, 20.0], [0.5, 0.2], deviation, 1.2)
    assert phi == pytest.approx([10.4 / 0.3928, 10.6 / 0.3928], rel=1e-12)
    assert np.all(conditions.ivsc_constant_gain_from_sliding([-5.0, -1.0], [0.5, 0.2], deviation, 1.2) == 0.0)
    assert np.all(np.isinf(conditions.ivsc_constant_gain_from_sliding([1.0, 1.0], [1.0, 0.2], deviation, 1.2)))
