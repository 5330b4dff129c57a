"""Options whose effect was never shown (issue 15, item 4): each one, set by its scenario name (or on the
``vsc-ros simulate`` command line), changes the result the way a hand computation says.

ROS-free and fast. The expected numbers come from the papers' formulas written out here (law (23) is
affine in the table torque; the IVSC switching term of (17) with Psi |theta| + Phi |theta_dot| + phi; a
backward difference of two written-out angles), not from the code under test; where the code's own
output is used (M(q) of the arm model, sigma of a recorded sample), it is an input to the hand formula
that the option does not change, checked elsewhere (test_hand_worked.py, test_models.py).
"""
from __future__ import annotations

import csv

import numpy as np
import pytest

from helpers import vsc
from vsc_ros import scenarios
from vsc_ros.core.control.tables import TorqueTables

TS = 1e-3   # every scenario used here: control_period 0.001 s


def _params(name, *overrides):
    return scenarios.apply_overrides(scenarios.load(name), list(overrides))


def _controller(name, *overrides):
    params = _params(name, *overrides)
    return scenarios.build_controller(params, scenarios.build_arm(params, nominal=True))


# --- table.file -------------------------------------------------------------------------------------
def test_table_file_gives_the_effort_of_its_own_tables(tmp_path):
    """Tables saved and loaded through ``table.file`` give the effort of the tables built in place, bit for
    bit (float64 in .npz is exact); a file whose tau* is shifted by d gives, at the first sample (same
    state: nothing else differs yet), an effort shifted by exactly d: (23) is tau^ + mu^ (...), and
    (22) has nothing to average at the first sample."""
    params = _params("tvsc_two_link")
    model = scenarios.build_arm(params, nominal=True)
    tables = scenarios.build_tables(params, model)
    same, shifted = tmp_path / "same.npz", tmp_path / "shifted.npz"
    tables.save(same)
    d = np.array([1.5, -0.75])
    TorqueTables(tables.axes, tables.grid, tables.tau + d, tables.mu, tables.joint_names, tables.c,
                 tables.mean_velocity).save(shifted)

    def efforts(*overrides):
        result = scenarios.run_simulation(scenarios.build(_params("tvsc_two_link", *overrides)), 0.05)
        return result.effort

    built = efforts()
    np.testing.assert_array_equal(efforts(f"table.file={same}"), built)
    other = efforts(f"table.file={shifted}")
    np.testing.assert_allclose(other[0] - built[0], d, rtol=0, atol=1e-12)
    assert np.max(np.abs(other - built)) > 0.5   # and the run differs from there on


# --- table.interpolation ----------------------------------------------------------------------------
def test_table_interpolation_option_picks_the_cell_or_the_weighted_neighbours():
    """q1 = 64 deg on the 10-degree grid: ``nearest`` takes the 60-degree cell, ``linear`` 0.6 of it and 0.4
    of the 70-degree one (hand weights: 4/10 of the way). Table torque is the (22) signal at the first
    sample (nothing to average)."""
    params = _params("tvsc_two_link")
    tables = scenarios.build_tables(params, scenarios.build_arm(params, nominal=True))

    def cell(q1, q2):
        return int(round((q1 + 180) / 10)), int(round((q2 + 180) / 10))

    q = np.radians([64.0, 10.0])
    zero = np.zeros(2)
    for option, expected in (("nearest", tables.tau[cell(60, 10)]),
                             ("linear", 0.6 * tables.tau[cell(60, 10)] + 0.4 * tables.tau[cell(70, 10)])):
        law = _controller("tvsc_two_link", f"table.interpolation={option}")
        step = law.update(q, zero, q, zero, zero)
        np.testing.assert_allclose(step.signals["table_torque"], expected, rtol=0, atol=1e-12)
    assert np.max(np.abs(tables.tau[cell(60, 10)] - tables.tau[cell(70, 10)])) > 0.1   # the two differ


# --- velocity sources: backward difference vs measured ---------------------------------------------
VELOCITY_OPTIONS = [("tvsc_two_link", "sliding_mode.velocity_source"),
                    ("model_smc_two_link", "sliding_mode.velocity_source"),
                    ("computed_torque_two_link", "computed_torque.velocity_source"),
                    ("ivsc_puma560", "ivsc.velocity_source")]


@pytest.mark.parametrize("scenario,option", VELOCITY_OPTIONS)
def test_velocity_source_difference_is_the_backward_difference_of_the_angles(scenario, option):
    """``difference``: q_dot(0) = 0 and q_dot(1) = (q(1) - q(0)) / Ts whatever velocity is measured. By hand:
    q(0) = (0.1, 0.2[, 0.3]), q(1) = q(0) + Ts (0.5, -1.0[, 2.0]) -> q_dot(1) = (0.5, -1.0[, 2.0]). So the
    ``difference`` law fed a wrong measured velocity equals the ``measured`` law fed 0 then the hand
    difference, and differs from the ``measured`` law fed the wrong one."""
    n = 3 if "puma" in scenario else 2
    q0 = np.array([0.1, 0.2, 0.3][:n])
    rate = np.array([0.5, -1.0, 2.0][:n])
    q1 = q0 + TS * rate
    wrong = np.array([7.0, -3.0, 5.0][:n])
    # at sample 1 e = 0 and e_dot = -0.01: sigma = -0.01, inside the sliding laws' boundary layer (0.05), so
    # their effort depends on the velocity there (outside it sat(sigma / Phi) = -1 hides a wrong estimate)
    q_ref, q_ref_dot, q_ref_ddot = q1, rate + 0.01, np.full(n, -0.2)
    difference = _controller(scenario, f"{option}=difference")
    measured = _controller(scenario, f"{option}=measured")
    fooled = _controller(scenario, f"{option}=measured")
    for q, hand_velocity in ((q0, np.zeros(n)), (q1, rate)):
        by_difference = difference.update(q, wrong, q_ref, q_ref_dot, q_ref_ddot).effort
        by_hand = measured.update(q, hand_velocity, q_ref, q_ref_dot, q_ref_ddot).effort
        by_wrong = fooled.update(q, wrong, q_ref, q_ref_dot, q_ref_ddot).effort
        np.testing.assert_allclose(by_difference, by_hand, rtol=1e-9, atol=1e-9)
        assert np.max(np.abs(by_wrong - by_hand)) > 1e-3


# --- IVSC switching function and position gain -----------------------------------------------------
C, K = 40.0, 15.625            # ivsc_puma560: poles -20 +/- j15 -> c = 2 * 20, k = (20^2 + 15^2) / c (29), (30)
PSI, PHI, PHI0 = -500.0, -10.0, -1.0   # its (31a)-(31c)
DELTA1, DELTA2 = 0.1, 10.0             # its (19)


def test_ivsc_switching_function_option_sign_against_continuous_by_hand():
    """At one state, z(0) = 0 (integral_start zero, so the plane position is theta itself):
    sigma = c theta + theta_dot; U_eq does not depend on the switching function, so
    U(sign) - U(continuous) = M(theta) [(Psi |theta| + Phi |theta_dot| + phi) (sgn sigma - P(sigma))],
    P = sigma / (|sigma| + delta1 + delta2 |theta - theta_d|) (18)-(19). Joint 3 lies well inside P's
    linear range (|sigma| = 0.05 << delta), where sgn and P differ most."""
    theta = np.array([0.02, -0.01, 0.001])
    theta_dot = np.array([0.3, 0.1, 0.01])
    theta_d = np.array([0.5, -0.2, 0.0])
    sigma = C * theta + theta_dot                                  # (1.1, -0.3, 0.05)
    np.testing.assert_allclose(sigma, [1.1, -0.3, 0.05], rtol=1e-12)
    delta = DELTA1 + DELTA2 * np.abs(theta - theta_d)              # (4.9, 2.0, 0.11)
    p = sigma / (np.abs(sigma) + delta)                            # (0.18333, -0.13043, 0.3125)
    np.testing.assert_allclose(p, [1.1 / 6.0, -0.3 / 2.3, 0.05 / 0.16], rtol=1e-12)
    gain = PSI * np.abs(theta) + PHI * np.abs(theta_dot) + PHI0    # (-14, -7, -1.6)
    np.testing.assert_allclose(gain, [-14.0, -7.0, -1.6], rtol=1e-12)
    inertia = scenarios.build_arm(_params("ivsc_puma560"), nominal=True).mass_matrix(theta)
    expected = inertia @ (gain * (np.sign(sigma) - p))
    zero = np.zeros(3)
    efforts = {}
    for option in ("continuous", "sign"):
        law = _controller("ivsc_puma560", f"ivsc.switching_function={option}", "ivsc.integral_start=zero")
        step = law.update(theta, theta_dot, theta_d, zero, zero)
        np.testing.assert_allclose(step.signals["sliding_surface"], sigma, rtol=1e-12)
        efforts[option] = step.effort
    np.testing.assert_allclose(efforts["sign"] - efforts["continuous"], expected, rtol=1e-9, atol=1e-9)
    assert np.min(np.abs(expected)) > 1e-3


def _simulate_csv(tmp_path, name, *overrides):
    out = tmp_path / f"{name}.csv"
    sets = [arg for override in overrides for arg in ("--set", override)]
    result = vsc("simulate", "ivsc_puma560", "--duration", "0.005", "--csv", out, *sets)
    assert result.returncode == 0, result.stderr
    rows = list(csv.DictReader(out.open()))
    joints = ("puma_joint1", "puma_joint2", "puma_joint3")
    return {what: np.array([[float(row[f"{what}.{j}"]) for j in joints] for row in rows])
            for what in ("q", "q_ref", "effort", "sigma")}


def test_ivsc_position_gain_set_on_the_command_line_acts_as_psi_of_17(tmp_path):
    """``vsc-ros simulate ivsc_puma560 --set ivsc.position_gain=-2000`` against the scenario's -500.

    Sample 0 (at rest at 0, theta_d = 1 rad, z(0) on the plane): the plane position theta - k z is 0, so
    Psi has no effect: equal efforts, equal state at sample 1. Sample 1: z(1) = z(0) - Ts (theta(0) -
    theta_d) = 0 + 0.001 (z_dot = theta_d - theta, (2)), so the plane position is theta(1) - k 0.001, and
    U(-2000) - U(-500) = M(theta(1)) [(-1500) |theta(1) - 0.015625| P(sigma(1))] with P of (18)-(19)."""
    base = _simulate_csv(tmp_path, "base")
    stiff = _simulate_csv(tmp_path, "stiff", "ivsc.position_gain=-2000")
    np.testing.assert_array_equal(stiff["effort"][0], base["effort"][0])
    np.testing.assert_array_equal(stiff["q"][1], base["q"][1])
    np.testing.assert_array_equal(base["q"][0], np.zeros(3))
    np.testing.assert_array_equal(base["q_ref"][0], np.ones(3))
    theta, sigma = base["q"][1], base["sigma"][1]
    plane_position = theta - K * 0.001
    p = sigma / (np.abs(sigma) + DELTA1 + DELTA2 * np.abs(theta - 1.0))
    inertia = scenarios.build_arm(_params("ivsc_puma560"), nominal=True).mass_matrix(theta)
    expected = inertia @ ((-2000.0 - PSI) * np.abs(plane_position) * p)
    print(f"\nsample 1: sigma {sigma}, effort difference {stiff['effort'][1] - base['effort'][1]} "
          f"(by hand {expected})")
    np.testing.assert_allclose(stiff["effort"][1] - base["effort"][1], expected, rtol=1e-6, atol=1e-9)
    assert np.min(np.abs(expected)) > 1e-4
