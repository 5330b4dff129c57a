"""Control laws, tables and the paper scenarios, measured with the ROS-free simulator."""
import math

import numpy as np
import pytest

from vsc_ros import scenarios
from vsc_ros.analysis.metrics import result_metrics
from vsc_ros.control.ivsc import gains_from_poles
from vsc_ros.control.switching import continuous, saturation, sign
from vsc_ros.control.tables import TorqueTables
from vsc_ros.models.two_link import TwoLinkPaperArm


@pytest.fixture(scope="module")
def paper_tables():
    return TorqueTables.build(TwoLinkPaperArm(), c=[4.0, 3.0])


def _cell(deg):
    return tuple(int(round((d + 180) / 10)) for d in deg)


# paper 000 Table 1 (tau~1, tau~2) and Table 2 (mu) as printed
TABLE_1 = {(-180, -180): (-21.81, 0.67), (-180, -170): (-21.53, 0.39),
           (-170, -180): (-21.63, 0.58), (-170, -170): (-21.53, 0.12)}
TABLE_2 = {-180: [[1.36, 0.32], [0.32, 0.68]], -170: [[1.37, 0.33], [0.33, 0.68]]}


def test_table_1_reproduced(paper_tables):
    assert paper_tables.tau.shape == (37, 37, 2)
    for angles, printed in TABLE_1.items():
        assert paper_tables.tau[_cell(angles)] == pytest.approx(printed, abs=0.1), angles


def test_table_2_reproduced(paper_tables):
    for q2, printed in TABLE_2.items():
        for q1 in (-180, -170, 180):
            np.testing.assert_allclose(paper_tables.mu[_cell((q1, q2))], printed, atol=0.01)


def test_c_3_4_does_not_reproduce_table_1():
    """The reason the paper default is c = (4, 3): (3, 4) misses Table 1 by more than 1 N."""
    tables = TorqueTables.build(TwoLinkPaperArm(), c=[3.0, 4.0])
    errors = [abs(tables.tau[_cell(a)][0] - p[0]) for a, p in TABLE_1.items()]
    assert min(errors) > 1.0


def test_table_lookup_nearest_and_linear(paper_tables):
    at_grid = np.radians([60.0, 10.0])
    tau_n, mu_n = paper_tables.nearest(at_grid)
    tau_l, mu_l = paper_tables.linear(at_grid)
    np.testing.assert_allclose(tau_n, tau_l, atol=1e-12)
    np.testing.assert_allclose(mu_n, mu_l, atol=1e-12)
    # nearest picks the closer cell; linear lies between the two neighbours
    q = np.radians([64.0, 10.0])
    np.testing.assert_allclose(paper_tables.nearest(q)[0], paper_tables.tau[_cell((60, 10))])
    lo, hi = paper_tables.tau[_cell((60, 10))], paper_tables.tau[_cell((70, 10))]
    np.testing.assert_allclose(paper_tables.linear(q)[0], 0.6 * lo + 0.4 * hi, atol=1e-12)
    # a full-circle grid wraps: 190 deg is -170 deg
    np.testing.assert_allclose(paper_tables.nearest(np.radians([190.0, 0.0]))[0],
                               paper_tables.tau[_cell((-170, 0))])


def test_table_configurable_grid_and_puma_axes():
    tables = TorqueTables.build(TwoLinkPaperArm(), c=[4, 3], step_deg=5, range_deg=(-90, 90))
    assert tables.tau.shape == (37, 37, 2)
    with pytest.raises(ValueError, match="does not divide"):
        TorqueTables.build(TwoLinkPaperArm(), c=[4, 3], step_deg=7)
    puma = scenarios.build_arm(scenarios.load("tvsc_puma560"), nominal=True)
    puma_tables = TorqueTables.build(puma, c=[10, 10, 10])
    assert puma_tables.axes == (1, 2) and puma_tables.tau.shape == (37, 37, 3)


def test_table_save_load_and_formats(tmp_path, paper_tables):
    path = tmp_path / "tables.npz"
    paper_tables.save(path)
    loaded = TorqueTables.load(path)
    np.testing.assert_array_equal(loaded.tau, paper_tables.tau)
    np.testing.assert_array_equal(loaded.mu, paper_tables.mu)
    assert loaded.joint_names == paper_tables.joint_names
    data = paper_tables.to_json_dict()
    assert len(data["grid_deg"]) == 2 and data["grid_deg"][0][0] == -180.0
    assert np.array(data["tau"]).shape == (37, 37, 2) and np.array(data["mu"]).shape == (37, 37, 2, 2)
    assert "-21.76" in paper_tables.to_text()
    (tmp_path / "bad.npz").write_text("not numpy")
    with pytest.raises(ValueError, match="not a vsc_ros table"):
        TorqueTables.load(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match="does not exist"):
        TorqueTables.load(tmp_path / "missing.npz")


def test_switching_functions():
    sigma = np.array([-1.0, -0.01, 0.0, 0.02, 3.0])
    np.testing.assert_allclose(saturation(sigma, 0.05), [-1, -0.2, 0, 0.4, 1])
    np.testing.assert_allclose(sign(sigma), [-1, -1, 0, 1, 1])
    p = continuous(sigma, 0.1)
    assert np.all(np.abs(p) < 1) and np.all(np.sign(p) == np.sign(sigma))


def test_gains_from_poles_paper_values():
    c, k = gains_from_poles([(-20 + 15j, -20 - 15j)] * 3)
    np.testing.assert_allclose(c, 40.0)
    np.testing.assert_allclose(k, 15.625)
    with pytest.raises(ValueError, match="left half-plane"):
        gains_from_poles([(1.0, -2.0)])


def _run(name, *overrides, duration=None):
    params = scenarios.apply_overrides(scenarios.load(name), list(overrides))
    scenario = scenarios.build(params)
    result = scenarios.run_simulation(scenario, duration)
    return result, {row["name"]: row for row in result_metrics(result)}


@pytest.fixture(scope="module")
def tvsc_run():
    return _run("tvsc_two_link")


def test_tvsc_two_link_reproduces_paper(tvsc_run):
    result, metrics = tvsc_run
    for row in metrics.values():
        assert row["reaching_time_s"] <= 0.15          # paper: about 0.1 s
        assert row["settling_time_s"] <= 1.5           # paper: 1.3 s and 1 s
        assert row["final_abs_error_rad"] <= 0.01
    late = result.t >= 0.5
    torque = result.signals["table_torque"][late]
    # Fig. 4: link 1 "2~23" (sign as Table 1: negative), link 2 "-4~-12"
    assert -23.5 <= torque[:, 0].min() <= -20.0 and -4.0 <= torque[:, 0].max() <= -1.5
    assert -12.5 <= torque[:, 1].min() <= -10.0 and -5.0 <= torque[:, 1].max() <= -3.5


def test_tvsc_sliding_variable_stays_in_boundary_layer(tvsc_run):
    result, _ = tvsc_run
    sigma = result.signals["sliding_surface"]
    after = result.t >= 0.2
    assert np.abs(sigma[after]).max() <= 0.05


def _ideal_step(t, c=40.0, k=15.625):
    """Step response of c k / (s^2 + c s + c k) (paper 003 (14))."""
    wn = math.sqrt(c * k)
    zeta = c / (2 * wn)
    wd = wn * math.sqrt(1 - zeta ** 2)
    return 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta ** 2) * np.sin(wd * t))


@pytest.fixture(scope="module")
def ivsc_run():
    return _run("ivsc_puma560")


def test_ivsc_puma560_follows_ideal_response(ivsc_run):
    result, _ = ivsc_run
    deviation = np.abs(result.q - _ideal_step(result.t)[:, None]).max(axis=0)
    assert np.all(deviation <= 0.01), deviation
    at_one_second = np.searchsorted(result.t, 1.0)
    assert np.abs(result.q[at_one_second] - 1.0).max() <= 1e-3


def test_ivsc_sign_switching_chatters(ivsc_run):
    _, continuous_metrics = ivsc_run
    _, sign_metrics = _run("ivsc_puma560", "switching_function=sign")
    for name, row in continuous_metrics.items():
        assert sign_metrics[name]["effort_total_variation"] >= 10 * row["effort_total_variation"]


def test_ivsc_load_applies_to_plant_only():
    loaded = scenarios.build(scenarios.load("ivsc_puma560_loaded"))
    q = np.zeros(3)
    assert loaded.plant.mass_matrix(q)[2, 2] > 2.0 * loaded.model.mass_matrix(q)[2, 2]
    nominal = scenarios.build(scenarios.load("ivsc_puma560"))
    np.testing.assert_allclose(loaded.model.mass_matrix(q), nominal.plant.mass_matrix(q))


def test_ivsc_loaded_converges_but_leaves_ideal_response():
    """Measured, not the paper's claim: the loaded joint 3 converges yet leaves the ideal response."""
    result, metrics = _run("ivsc_puma560_loaded")
    assert all(row["final_abs_error_rad"] < 0.01 for row in metrics.values())
    deviation = np.abs(result.q - _ideal_step(result.t)[:, None]).max(axis=0)
    assert deviation[2] > 0.05  # the paper's "almost maintained" does not hold here (see README)


def test_model_smc_is_at_least_as_accurate_as_tvsc(tvsc_run):
    _, tvsc_metrics = tvsc_run
    _, model_metrics = _run("model_smc_two_link")
    for name in tvsc_metrics:
        assert model_metrics[name]["rms_error_rad"] <= tvsc_metrics[name]["rms_error_rad"] * 1.05


def test_computed_torque_on_exact_model_tracks_from_reference_start():
    """Simulator sanity: matched-model computed torque started on the path stays on it."""
    result, metrics = _run("computed_torque_two_link", "initial_position_deg=[80.0, 10.0]",
                           f"initial_velocity=[0.0, {math.radians(40) * math.pi}]", duration=1.0)
    assert max(row["rms_error_rad"] for row in metrics.values()) < 1e-4


def test_effort_limits_clip_applied_effort():
    result, metrics = _run("tvsc_two_link", "effort_limit=[50.0, 30.0]", duration=0.5)
    assert np.abs(result.effort[:, 0]).max() <= 50.0 and np.abs(result.effort[:, 1]).max() <= 30.0
    assert np.abs(result.commanded_effort[:, 0]).max() > 50.0


def test_linear_interpolation_and_measured_velocity_options():
    _, metrics = _run("tvsc_two_link", "interpolation=linear", "sliding_mode.velocity_source=measured")
    assert all(row["final_abs_error_rad"] <= 0.01 for row in metrics.values())


def test_ideal_step_response_matches_second_order_formula():
    from vsc_ros.control.ivsc import ideal_step_response

    t = np.linspace(0, 1, 501)
    response = ideal_step_response(t, [40.0, 40.0], [15.625, 10.0], [0.0, 0.5], [1.0, -0.5])
    np.testing.assert_allclose(response[:, 0], _ideal_step(t), atol=1e-12)
    # a double root (c = 4 k): critically damped, monotone to the final value
    critical = ideal_step_response(t, [40.0], [10.0], [0.0], [1.0])[:, 0]
    assert np.all(np.diff(critical) >= -1e-12) and critical[-1] == pytest.approx(1.0, abs=1e-6)
    assert response[0, 1] == pytest.approx(0.5) and response[-1, 1] == pytest.approx(-0.5, abs=1e-6)


def test_own_arm_from_urdf_matches_the_paper_arm(tvsc_run, tmp_path):
    """arm: urdf drives any URDF; the shipped two-link URDF is the paper's arm up to its rounding."""
    _, paper = tvsc_run
    _, urdf = _run("tvsc_two_link_urdf")
    for name, row in paper.items():
        assert urdf[name]["settling_time_s"] == pytest.approx(row["settling_time_s"], abs=0.02)
        assert urdf[name]["final_abs_error_rad"] <= 0.01
    # a copy of the URDF given by path, tables over one joint only
    import shutil

    from vsc_ros.models import urdf_path

    own = tmp_path / "my_arm.urdf"
    shutil.copy(urdf_path("two_link"), own)
    params = scenarios.apply_overrides(scenarios.load("tvsc_two_link_urdf"),
                                       [f"urdf_file={own}", "table.joints=[joint2]"])
    built = scenarios.build(params)
    assert built.controller.tables.axes == (1,) and built.controller.tables.tau.shape == (37, 2)
    with pytest.raises(scenarios.ScenarioError, match="not all joints"):
        scenarios.build(scenarios.apply_overrides(params, ["table.joints=[elbow]"]))
    with pytest.raises(scenarios.ScenarioError, match="not found"):
        scenarios.build(scenarios.apply_overrides(params, [f"urdf_file={tmp_path / 'missing.urdf'}"]))


def test_sliding_mode_rejects_a_disturbance_computed_torque_does_not():
    """Paper 000's claim that TVSC "can deal with external disturbance very well", against computed torque."""
    disturbance = ["disturbance_constant=10", "disturbance_amplitude=10",
                   f"disturbance_frequency={2 * math.pi}"]
    _, tvsc = _run("tvsc_two_link", *disturbance)
    _, computed_torque = _run("computed_torque_two_link", *disturbance)
    assert all(row["final_abs_error_rad"] <= 0.01 for row in tvsc.values())
    assert computed_torque["joint2"]["final_abs_error_rad"] > 0.02


def test_trajectories_have_analytic_derivatives():
    from vsc_ros.trajectory import make_reference

    sinusoid = make_reference("sinusoid", 2, offset=[1.0, 0.2], amplitude=[0.3, 0.7],
                              angular_frequency=[math.pi, 2.0], phase=[0.0, -math.pi / 2])
    for t in (0.0, 0.37, 1.9):
        h = 1e-6
        q_minus, q_dot_minus, _ = sinusoid(t - h)
        q_plus, q_dot_plus, _ = sinusoid(t + h)
        _, q_dot, q_ddot = sinusoid(t)
        np.testing.assert_allclose(q_dot, (q_plus - q_minus) / (2 * h), atol=1e-6)
        np.testing.assert_allclose(q_ddot, (q_dot_plus - q_dot_minus) / (2 * h), atol=1e-5)
    step = make_reference("step", 3, initial=[0.0] * 3, final=[1.0] * 3, step_time=0.5)
    assert step(0.49)[0].tolist() == [0.0] * 3 and step(0.5)[0].tolist() == [1.0] * 3
    hold = make_reference("hold", 2, position=[0.4, -0.1])
    assert hold(3.0)[0].tolist() == [0.4, -0.1] and not hold(3.0)[1].any()
    with pytest.raises(ValueError, match="reference type"):
        make_reference("ramp", 2)


def test_ivsc_gains_given_directly_equal_the_pole_placement():
    _, from_poles = _run("ivsc_puma560", duration=0.5)
    _, direct = _run("ivsc_puma560", "gains_from=direct", "ivsc.c=40", "ivsc.k=15.625", duration=0.5)
    for name, row in from_poles.items():
        assert direct[name]["rms_error_rad"] == pytest.approx(row["rms_error_rad"], rel=1e-9)


def test_skipped_samples_use_the_elapsed_time():
    """A real-time loop may skip states: velocity and integral then span the time that really passed."""
    from vsc_ros.control.base import VelocityEstimate

    estimate = VelocityEstimate("difference", 1e-3)
    estimate(np.array([0.0, 1.0]), None)
    np.testing.assert_allclose(estimate(np.array([0.002, 1.0]), None, elapsed=2e-3), [1.0, 0.0])
    every = scenarios.build(scenarios.load("ivsc_puma560")).controller
    skipping = scenarios.build(scenarios.load("ivsc_puma560")).controller
    q, q_dot, ref = np.full(3, 0.2), np.zeros(3), (np.ones(3), np.zeros(3), np.zeros(3))
    for _ in range(3):
        last_every = every.update(q, q_dot, *ref)
    skipping.update(q, q_dot, *ref)
    last_skipping = skipping.update(q, q_dot, *ref, elapsed=2e-3)
    np.testing.assert_allclose(last_skipping.signals["integral_state"], last_every.signals["integral_state"])
    np.testing.assert_allclose(last_skipping.effort, last_every.effort)
