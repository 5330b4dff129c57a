"""Control laws, tables and the paper scenarios, measured with the ROS-free simulator."""
import math

import numpy as np
import pytest

from vsc_ros import scenarios
from vsc_ros.analysis.metrics import result_metrics
from vsc_ros.core.control.ivsc import gains_from_poles
from vsc_ros.core.control.switching import continuous, saturation, sign
from vsc_ros.core.control.tables import TorqueTables
from vsc_ros.core.models.two_link import TwoLinkPaperArm


@pytest.fixture(scope="module")
def paper_tables():
    return TorqueTables.build(TwoLinkPaperArm(), c=[4.0, 3.0])


def _cell(deg):
    return tuple(int(round((d + 180) / 10)) for d in deg)


# paper 000 Table 1 (tau~1, tau~2) and Table 2 (mu) as printed: rows q1 = -180, -170, 180 deg,
# columns q2 = -180, -170, 180 deg (the rows print alike: M and tau* at q_dot fixed hardly depend on q1
# there, the 180 column repeats -180)
TABLE_1 = {}
for _q1, _row in ((-180, ((-21.81, 0.67), (-21.53, 0.39), (-21.81, 0.67))),
                  (-170, ((-21.63, 0.58), (-21.53, 0.12), (-21.63, 0.58))),
                  (180, ((-21.81, 0.67), (-21.53, 0.39), (-21.81, 0.67)))):
    for _q2, _printed in zip((-180, -170, 180), _row):
        TABLE_1[(_q1, _q2)] = _printed
TABLE_2 = {-180: [[1.36, 0.32], [0.32, 0.68]], -170: [[1.37, 0.33], [0.33, 0.68]],
           180: [[1.36, 0.32], [0.32, 0.68]]}
#: docs/results-paper000.md "Table note": the printed Appendix reproduces Table 1 to 0.053 N and Table 2 to 0.008, the
#: unrounded physical arm to 0.016 N and 0.0045; the tests hold them to these bounds
TABLE_TOLERANCES = {"two_link": (0.06, 0.01), "two_link_urdf": (0.02, 0.005)}


@pytest.mark.parametrize("arm", list(TABLE_TOLERANCES))
def test_tables_1_and_2_reproduced_as_printed(arm):
    from vsc_ros.core.models import make_arm

    tables = TorqueTables.build(make_arm(arm), c=[4.0, 3.0])
    assert tables.tau.shape == (37, 37, 2)
    tau_tol, mu_tol = TABLE_TOLERANCES[arm]
    for angles, printed in TABLE_1.items():
        np.testing.assert_allclose(tables.tau[_cell(angles)], printed, rtol=0, atol=tau_tol, err_msg=str(angles))
    for q2, printed in TABLE_2.items():
        for q1 in (-180, -170, 180):
            np.testing.assert_allclose(tables.mu[_cell((q1, q2))], printed, rtol=0, atol=mu_tol)


def test_unrounded_arm_is_closer_to_table_1_than_the_printed_appendix():
    """The paper's tables came from the unrounded model: measured 0.053 -> 0.016 N, 0.008 -> 0.0045."""
    from vsc_ros.core.models import make_arm

    errors = {}
    for arm in ("two_link", "two_link_urdf"):
        tables = TorqueTables.build(make_arm(arm), c=[4.0, 3.0])
        errors[arm] = (max(np.abs(tables.tau[_cell(a)] - p).max() for a, p in TABLE_1.items()),
                       max(np.abs(tables.mu[_cell((q1, q2))] - p).max() for q2, p in TABLE_2.items()
                           for q1 in (-180, -170, 180)))
    np.testing.assert_allclose(errors["two_link"], (0.0529, 0.0079), atol=5e-4)
    np.testing.assert_allclose(errors["two_link_urdf"], (0.0163, 0.0045), atol=5e-4)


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
    # the text layout's first row against the printed Table 1 row q1 = -180 deg (docs/results-paper000.md tolerance
    # 0.06 N)
    first_row = loaded.to_text().splitlines()[2].split()
    assert float(first_row[0]) == -180.0
    np.testing.assert_allclose([float(v) for v in first_row[1:]], [-21.81, 0.67, -21.53, 0.39, -21.81, 0.67],
                               rtol=0, atol=0.06)
    (tmp_path / "bad.npz").write_text("not numpy")
    with pytest.raises(ValueError, match="not a vsc_ros table"):
        TorqueTables.load(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match="does not exist"):
        TorqueTables.load(tmp_path / "missing.npz")


def test_tvsc_signals_read_late_are_the_signals_of_their_own_sample():
    """TVSC builds its signals when they are read (the node reads them every signals_every-th sample): a step's
    signals read after later samples must be what that sample computed, by hand from (21) and its inputs."""
    params = scenarios.load("tvsc_two_link")
    model = scenarios.build_arm(params, nominal=True)
    controller = scenarios.build_controller(params, model)
    c = np.asarray(params["sliding_mode.c"], dtype=float) * np.ones(2)
    q_ref, zero = np.array([0.5, -0.3]), np.zeros(2)
    states = [np.array([0.1, 0.2]), np.array([0.102, 0.199]), np.array([0.105, 0.197])]
    steps = [controller.update(q, None, q_ref, zero, zero) for q in states]
    for k in (1, 2):
        error = states[k] - q_ref
        error_rate = (states[k] - states[k - 1]) / params["control_period"]   # the backward difference
        np.testing.assert_allclose(steps[k].signals["error"], error, rtol=1e-12)
        np.testing.assert_allclose(steps[k].signals["error_rate"], error_rate, rtol=1e-9)
        np.testing.assert_allclose(steps[k].signals["sliding_surface"], c * error + error_rate, rtol=1e-9)
    assert steps[1].signals is steps[1].signals   # built once


def test_switching_functions():
    sigma = np.array([-1.0, -0.01, 0.0, 0.02, 3.0])
    np.testing.assert_allclose(saturation(sigma, 0.05), [-1, -0.2, 0, 0.4, 1])
    np.testing.assert_allclose(sign(sigma), [-1, -1, 0, 1, 1])


def test_continuous_switch_is_eqns_18_19_at_chosen_points():
    """P = sigma / (|sigma| + delta1 + delta2 |theta - theta_d|), paper 003 (18)-(19), delta1 = 0.1, delta2 = 10."""
    points = [  # (sigma, theta - theta_d, P by hand)
        (0.3, 0.5, 0.3 / 5.4),
        (-2.0, -0.01, -2.0 / 2.2),
        (0.05, 0.0, 0.05 / 0.15),
        (-0.5, 0.2, -0.5 / 2.6),
    ]
    sigma = np.array([p[0] for p in points])
    delta = 0.1 + 10.0 * np.abs([p[1] for p in points])
    np.testing.assert_allclose(continuous(sigma, delta), [0.0555556, -0.9090909, 0.3333333, -0.1923077],
                               rtol=0, atol=1e-7)


class _ToyArm:
    """M = diag(2, 3), g = (1, -1), h = 0.5 q_dot: every term of (22) computable by hand."""

    joint_names = ("a", "b")
    n_joints = 2
    configuration_joints = (0, 1)

    def mass_matrix(self, q):
        return np.diag([2.0, 3.0])

    def gravity(self, q):
        return np.array([1.0, -1.0])

    def bias(self, q, q_dot):
        return self.gravity(q) + 0.5 * np.asarray(q_dot)


@pytest.mark.parametrize("coriolis_term,switching_function,expected", [
    (True, "continuous", [852.6958, 1980.9362]),
    (False, "continuous", [852.4458, 1980.4362]),
    (True, "sign", [749.25, 2125.0]),
])
def test_ivsc_law_22_by_hand(coriolis_term, switching_function, expected):
    """One sample of (4b), (17)-(19), (22) at theta = (0.2, -0.1), theta_dot = (0.5, 1), theta_d = (1, 1), z = 0.

    sigma = 40 theta + theta_dot = (8.5, -3); U_eq = h + g + M (-40 theta_dot + 625 (theta_d - theta))
    = (1.25 + 960, -0.5 + 1942.5); Psi|theta| + Phi|theta_dot| + phi = (-106, -61); delta = 0.1 + 10 |e|
    = (8.1, 11.1); P = (8.5 / 16.6, -3 / 14.1); U = U_eq + M dtau. Without B0 theta_dot, h drops
    (-0.25, -0.5); with sign(sigma), dtau = (-106, 61).
    """
    from vsc_ros.core.control.ivsc import IVSC

    controller = IVSC(_ToyArm(), c=40.0, k=15.625, coriolis_term=coriolis_term,
                      switching_function=switching_function, integral_start="zero")
    step = controller.update(np.array([0.2, -0.1]), np.array([0.5, 1.0]), np.ones(2), np.zeros(2), np.zeros(2))
    np.testing.assert_allclose(step.signals["sliding_surface"], [8.5, -3.0], atol=1e-12)
    np.testing.assert_allclose(step.effort, expected, rtol=0, atol=1e-4)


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


#: measured here (docs/results-paper003.md "PUMA 560 inertia"), max |q - ideal| per joint against the ideal step
#: response
#: written out above, peak |tau| and max |e| over the last 0.5 s. Pinned, not bounded: a model change
#: that moves them (e.g. one that brings the paper's "almost maintained" back) must be explained here.
IVSC_MEASURED = {
    ("ivsc_puma560", ()): ((0.00319, 0.00319, 0.00344), (2615.5, 2866.3, 458.6), None),
    ("ivsc_puma560", ("puma560.inertia_reference=com",)): ((0.00351, 0.00325, 0.00343), (4736.7, 4395.9, 461.1),
                                                          None),
    ("ivsc_puma560", ("coriolis_term=false",)): ((0.00946, 0.00445, 0.00555), (2615.5, 2866.3, 458.6), None),
    ("ivsc_puma560", ("coriolis_term=false", "puma560.inertia_reference=com")): (
        (0.01516, 0.00715, 0.00625), (4736.7, 4395.9, 461.1), None),
    ("ivsc_puma560_loaded", ()): ((0.07152, 0.11249, 0.57187), (2615.5, 2866.3, 581.9), (0.00115, 0.00145, 0.00549)),
    ("ivsc_puma560_loaded", ("puma560.inertia_reference=com",)): (
        (0.03943, 0.05967, 0.5831), (4736.7, 4395.9, 587.9), (2.14e-05, 0.000215, 0.00207)),
    ("ivsc_puma560_armstrong", ()): ((0.00369, 0.00345, 0.00332), (2213.6, 2519.4, 463.0), None),
    ("ivsc_puma560_armstrong", ("coriolis_term=false",)): ((0.02141, 0.00452, 0.00878), (2213.6, 2519.4, 463.0),
                                                           None),
    ("ivsc_puma560_armstrong_loaded", ()): ((0.05951, 0.11802, 0.64262), (2213.6, 2519.4, 582.3),
                                            (0.000302, 0.0021, 0.0123)),
}


@pytest.mark.parametrize("scenario,overrides", list(IVSC_MEASURED))
def test_ivsc_puma_deviation_from_ideal_response_pinned(scenario, overrides):
    """Nominal: every reading within 0.004 rad of (14) (0.01-0.02 rad without B0 theta_dot). Loaded: the
    joints converge but joint 3 leaves the ideal response by 0.57-0.64 rad on all three PUMA models;
    the paper's "almost maintained" is not reproduced with its gains."""
    deviation, peak, final = IVSC_MEASURED[(scenario, overrides)]
    result, metrics = _run(scenario, *overrides)
    measured = np.abs(result.q - _ideal_step(result.t)[:, None]).max(axis=0)
    np.testing.assert_allclose(measured, deviation, rtol=0.01, atol=2e-5)
    np.testing.assert_allclose([row["peak_abs_effort"] for row in metrics.values()], peak, rtol=1e-3)
    if final is not None:
        np.testing.assert_allclose([row["final_abs_error_rad"] for row in metrics.values()], final, rtol=0.02)


def test_ideal_response_starts_where_the_run_starts():
    """From rest at 30 deg (plant and reference) to 1 rad. With z(0) on the plane (default) the run is in
    sliding mode from the start and follows (13) from theta(0), z(0) within 0.0016 rad (measured). With
    z(0) = 0 it is not (sigma(0) = c theta(0) = 20.9 rad/s): 0.165 rad off the transfer-function curve
    (start at rest at theta_d = 30 deg, the old yardstick), 0.279 rad off (13) from its own start (the
    velocity jump of a sliding mode that does not exist yet)."""
    from vsc_ros.core.control.ivsc import ideal_step_response

    start = ["initial_position_deg=[30, 30, 30]", "reference.initial_deg=[30, 30, 30]"]
    params = scenarios.apply_overrides(scenarios.load("ivsc_puma560"), start)
    result = scenarios.run_simulation(scenarios.build(params))
    ideal = scenarios.ideal_response(params, result.t, 3)
    np.testing.assert_allclose(ideal[0], np.radians(30.0), atol=1e-12)
    assert np.abs(result.q - ideal).max() == pytest.approx(0.0016, abs=2e-4)
    zero = scenarios.apply_overrides(params, ["integral_start=zero"])
    result_zero = scenarios.run_simulation(scenarios.build(zero))
    assert result_zero.signals["sliding_surface"][0] == pytest.approx(np.full(3, 40 * math.radians(30)))
    assert np.abs(result_zero.q - scenarios.ideal_response(zero, result_zero.t, 3)).max() == pytest.approx(
        0.279, abs=0.002)
    theta0 = np.full(3, math.radians(30))
    at_rest = ideal_step_response(result.t, [40.0] * 3, [15.625] * 3, theta0, np.ones(3),
                                  position0=theta0, integral0=theta0 / 15.625)
    assert np.abs(result_zero.q - at_rest).max() == pytest.approx(0.165, abs=0.002)


def test_integral_start_on_the_plane_holds_an_arm_at_rest():
    """At rest at a 30 deg reference: z(0) on sigma = 0 keeps the arm there; z(0) = 0 swings it 0.22 rad."""
    hold = ["initial_position_deg=[30, 30, 30]", "reference.initial_deg=[30, 30, 30]",
            "reference.final_deg=[30, 30, 30]"]
    plane, _ = _run("ivsc_puma560", *hold, duration=1.0)
    zero, _ = _run("ivsc_puma560", *hold, "integral_start=zero", duration=1.0)
    assert np.abs(plane.q - math.radians(30)).max() < 1e-9
    assert np.abs(zero.q - math.radians(30)).max() == pytest.approx(0.2249, abs=1e-3)


def test_ideal_step_response_solves_the_sliding_mode_dynamics():
    """Against a fine RK4 of (13) written here, from theta(0), z(0) off the equilibrium, step at 0.2 s."""
    from vsc_ros.core.control.ivsc import ideal_step_response

    c, k, theta0, z0, before, after, step_time = 40.0, 15.625, 0.4, 0.01, 0.3, 1.0, 0.2
    dt = 1e-5
    x = np.array([theta0, z0])
    samples = {}
    for i in range(int(round(0.6 / dt)) + 1):
        if i % 10000 == 0:
            samples[round(i * dt, 6)] = x[0]
        ref = before if i * dt < step_time - 1e-12 else after

        def f(state):
            return np.array([-c * (state[0] - k * state[1]), ref - state[0]])

        k1 = f(x)
        k2 = f(x + dt / 2 * k1)
        k3 = f(x + dt / 2 * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    t = np.array(sorted(samples))
    response = ideal_step_response(t, [c], [k], [before], [after], step_time, position0=[theta0], integral0=[z0])
    np.testing.assert_allclose(response[:, 0], [samples[v] for v in t], atol=1e-6)


def test_table_file_c_must_match_sliding_mode_c(tmp_path):
    path = tmp_path / "c34.npz"
    TorqueTables.build(TwoLinkPaperArm(), c=[3.0, 4.0]).save(path)
    params = scenarios.apply_overrides(scenarios.load("tvsc_two_link"), [f"table.file={path}"])
    with pytest.raises(scenarios.ScenarioError,
                       match=r"built with c = \[3.0, 4.0\], but sliding_mode.c = \[4.0, 3.0\]"):
        scenarios.build(params)
    matching = scenarios.build(scenarios.apply_overrides(params, ["sliding_mode.c=[3, 4]"]))
    np.testing.assert_array_equal(matching.controller.c, [3.0, 4.0])


def test_table_grid_not_spanning_the_circle_warns_once_and_counts():
    """q1 = 100 deg on a -90..90 deg grid answers from the 90 deg edge: 4.05 N m off the full-circle table."""
    half = TorqueTables.build(TwoLinkPaperArm(), c=[4, 3], range_deg=(-90, 90))
    full = TorqueTables.build(TwoLinkPaperArm(), c=[4, 3])
    q = np.radians([100.0, 10.0])
    with pytest.warns(UserWarning, match=r"joint1 = 100.0 deg.*clamped_lookups"):
        tau, _ = half.nearest(q)
    assert half.clamped_lookups == 1
    np.testing.assert_allclose(tau, half.nearest(np.radians([90.0, 10.0]))[0])
    assert abs(tau[0] - full.nearest(q)[0][0]) == pytest.approx(4.05, abs=0.01)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # warned once: later clamps are only counted
        half.linear(np.radians([-120.0, 10.0]))
        half.nearest(np.radians([0.0, 95.0]))
        half.nearest(np.radians([90.0, -90.0]))  # on the edge: not clamped
        full.nearest(np.radians([190.0, -200.0]))  # a full circle wraps
    assert half.clamped_lookups == 3 and full.clamped_lookups == 0


def test_inertia_reference_and_armstrong_load_through_scenarios():
    """puma560.inertia_reference reaches plant and controller model alike; the load only the plant."""
    q = np.zeros(3)
    for reading, joint1 in (("link_frame", 4.19), ("com", 7.56)):
        built = scenarios.build(scenarios.apply_overrides(scenarios.load("ivsc_puma560_loaded"),
                                                          [f"inertia_reference={reading}"]))
        assert built.model.mass_matrix(q)[0, 0] == pytest.approx(joint1, abs=0.005)
        assert built.plant.mass_matrix(q)[0, 0] > built.model.mass_matrix(q)[0, 0]  # link 3 loaded
    with pytest.raises(scenarios.ScenarioError, match="must be one of"):
        scenarios.apply_overrides(scenarios.load("ivsc_puma560"), ["inertia_reference=origin"])
    armstrong = scenarios.build(scenarios.load("ivsc_puma560_armstrong_loaded"))
    assert armstrong.model.mass_matrix(q)[2, 2] == pytest.approx(0.686, abs=0.001)
    assert armstrong.plant.model.inertias[3].mass == pytest.approx(14.4)
    assert armstrong.model.model.inertias[3].mass == pytest.approx(4.8)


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
    from vsc_ros.core.control.ivsc import ideal_step_response

    t = np.linspace(0, 1, 501)
    # joint 2 at rest at the equilibrium of theta_d = 0.5 (z = 0.5 / k) before the step to -0.5
    response = ideal_step_response(t, [40.0, 40.0], [15.625, 10.0], [0.0, 0.5], [1.0, -0.5],
                                   position0=[0.0, 0.5], integral0=[0.0, 0.05])
    np.testing.assert_allclose(response[:, 0], _ideal_step(t), atol=1e-12)
    # a double root (c = 4 k, p = -20): critically damped, 1 - (1 + 20 t) e^(-20 t)
    critical = 1.0 - (1.0 + 20.0 * t) * np.exp(-20.0 * t)
    np.testing.assert_allclose(ideal_step_response(t, [40.0], [10.0], [0.0], [1.0])[:, 0], critical, atol=1e-12)
    np.testing.assert_allclose(response[:, 1], 0.5 - critical, atol=1e-12)


def test_own_arm_from_urdf_matches_the_paper_arm(tvsc_run, tmp_path):
    """arm: urdf drives any URDF; the shipped two-link URDF is the paper's arm up to its rounding."""
    _, paper = tvsc_run
    _, urdf = _run("tvsc_two_link_urdf")
    for name, row in paper.items():
        assert urdf[name]["settling_time_s"] == pytest.approx(row["settling_time_s"], abs=0.02)
        assert urdf[name]["final_abs_error_rad"] <= 0.01
    # a copy of the URDF given by path, tables over one joint only
    import shutil

    from vsc_ros.core.models import urdf_path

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
    from vsc_ros.core.reference import make_reference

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
    from vsc_ros.core.control.base import VelocityEstimate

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


# --- controller memory: state() / restore() ----------------------------------------------------
def _controller_and_samples(name):
    """A scenario's controller and 12 states that flip between two 10-degree table cells (5 deg +- 2e-5 rad),
    with the reference 1e-4 rad behind: |sigma| stays inside TVSC's boundary layer, so the velocity memory,
    the averaging (22) and the integral (2) all show in the effort."""
    params = scenarios.load(name)
    scenario = scenarios.build(params)
    n = scenario.model.n_joints
    flips = np.array([(-1.0) ** k for k in range(12)])[:, None]
    q = np.radians(5.0) + 2e-5 * flips * np.ones(n)
    q_dot = 0.04 * flips * np.ones(n)
    refs = [(q[k] - 1e-4, np.zeros(n), np.zeros(n)) for k in range(12)]
    return params, scenario, q, q_dot, refs


@pytest.mark.parametrize("name", ["tvsc_two_link", "ivsc_puma560", "model_smc_two_link", "computed_torque_two_link"])
def test_restored_controller_continues_exactly_and_a_fresh_one_does_not(name):
    """A controller rebuilt from the same parameters and given ``state()`` of one that ran 6 samples
    produces, sample for sample, what the original produces; without restore (a fresh start) TVSC's
    averaging (22), IVSC's integral (2) and the velocity differences make it differ."""
    params, scenario, q, q_dot, refs = _controller_and_samples(name)
    original = scenario.controller
    for k in range(6):
        original.update(q[k], q_dot[k], *refs[k])
    restored = scenarios.build(params).controller
    fresh = scenarios.build(params).controller
    restored.restore(original.state())
    differs = False
    for k in range(6, 12):
        expected = original.update(q[k], q_dot[k], *refs[k]).effort
        np.testing.assert_array_equal(restored.update(q[k], q_dot[k], *refs[k]).effort, expected)
        differs |= not np.allclose(fresh.update(q[k], q_dot[k], *refs[k]).effort, expected, rtol=0, atol=1e-12)
    memoryless = not type(fresh).MEMORY and fresh.velocity.source == "measured"   # nothing to carry
    assert differs or memoryless, "a fresh controller matched the original: state() holds nothing that matters"


def test_state_is_a_copy_and_foreign_keys_are_ignored():
    _, scenario, q, q_dot, refs = _controller_and_samples("ivsc_puma560")
    controller = scenario.controller
    controller.update(q[0], q_dot[0], *refs[0])
    controller.update(q[1], q_dot[1], *refs[1])
    saved = controller.state()
    before = saved["integral_state"].copy()
    controller.update(q[2], q_dot[2], *refs[2])
    np.testing.assert_array_equal(saved["integral_state"], before)   # not aliased to the live array
    tvsc = scenarios.build(scenarios.load("tvsc_two_link")).controller
    tvsc.restore({"controller": "IVSC", "integral_state": np.ones(3)})  # nothing TVSC holds: no change
    assert tvsc.state()["_previous_table_torque"] is None


def test_effort_step_at_a_switch_against_the_100_ms_before_by_hand():
    """effort_step_at on a hand-made effort: samples every 10 ms, the switch at t = 0.2 s (sample 20)."""
    from vsc_ros.analysis.metrics import effort_step_at

    t = np.arange(30) * 0.01
    effort = np.zeros((30, 2))
    effort[:, 0] = np.arange(30) * 0.5            # changes of 0.5 every sample
    effort[5, 1] = 9.0                             # a 9 N m blip at 0.05 s: outside the 100 ms before 0.2 s
    effort[15, 1] = 2.0                            # inside: changes of 2 at samples 15 and 16
    effort[20:, 1] = 1.5                           # the step at the switch: 1.5
    found = effort_step_at(t, effort, 0.2)
    assert found["t_s"] == pytest.approx(0.2)
    assert found["effort_step_nm"] == pytest.approx([0.5, 1.5])
    assert found["largest_step_before_nm"] == pytest.approx([0.5, 2.0])
    assert found["step_within_history"] is True
    effort[20:, 1] = 3.0
    assert effort_step_at(t, effort, 0.2)["step_within_history"] is False
    with pytest.raises(ValueError, match="no sample before"):
        effort_step_at(t, effort, 0.0)
