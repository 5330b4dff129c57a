"""Metric definitions and control laws against numbers worked out by hand (issue 15, item 4).

Every ROS == simulate check compares metrics computed by the same functions, so a wrong definition
would pass there; these fix the definitions on small signals whose answers are counted off by hand, and
the laws (TVSC (22)-(23) with and without averaging, the full-model SMC, computed torque) on one or two
samples written out term by term. IVSC's hand-worked numbers are in test_control.py.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from vsc_ros.analysis.metrics import joint_metrics
from vsc_ros.core.control.baselines import ComputedTorque, ModelSMC
from vsc_ros.core.control.tables import TorqueTables
from vsc_ros.core.control.tvsc import TVSC
from vsc_ros.core.models.two_link import TwoLinkPaperArm

# ---------------------------------------------------------------------------------------------------
# metrics: 10 samples at 1 ms, two joints

T = np.arange(10) * 1e-3
#: |e| of joint 1: above 0.01 rad last at index 4 (0.015), so it settles at t[5] = 5 ms
ERROR_1 = [0.05, 0.03, 0.02, 0.005, 0.015, 0.004, 0.002, 0.001, 0.0, 0.0]
#: joint 2: still above 0.01 at the last sample: never settled
ERROR_2 = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.02]
#: efforts: total variation 10 + 6 + 0 + 10 + 6 = 32 (joint 1); 2 * 3 = 6 (joint 2); peaks 10 and 3
EFFORT = np.array([[0, 10, 4, 4, -6, 0, 0, 0, 0, 0], [0, 0, 0, 3, 0, 0, 0, 0, 0, 0]], dtype=float).T
#: sigma of joint 1 enters the boundary layer 0.05 at index 3 (3 ms); joint 2 starts inside it (0 s)
SIGMA = np.array([[0.5, 0.2, 0.06, 0.04, 0.01, 0, 0, 0, 0, 0], [0.01] * 10]).T


def _metrics(final_window=0.003):
    q_ref = np.zeros((10, 2))
    q = np.array([ERROR_1, [-e for e in ERROR_2]]).T   # error of either sign: |q - q_ref|
    return joint_metrics(("j1", "j2"), T, q, q_ref, EFFORT, SIGMA, np.array([0.05, 0.05]),
                         final_window=final_window)


def test_settling_time_is_the_sample_after_the_last_one_outside_the_tolerance():
    first, second = _metrics()
    assert first["settling_time_s"] == pytest.approx(0.005, abs=1e-12)
    assert second["settling_time_s"] is None


def test_reaching_time_is_the_first_sample_inside_the_boundary_layer():
    first, second = _metrics()
    assert first["reaching_time_s"] == pytest.approx(0.003, abs=1e-12)
    assert second["reaching_time_s"] == 0.0


def test_total_variation_peak_rms_and_final_error():
    first, second = _metrics()
    assert first["effort_total_variation"] == pytest.approx(32.0, rel=1e-12)
    assert second["effort_total_variation"] == pytest.approx(6.0, rel=1e-12)
    assert first["peak_abs_effort"] == 10.0 and second["peak_abs_effort"] == 3.0
    # sum of squares 0.0025 + 0.0009 + 0.0004 + 0.000025 + 0.000225 + 0.000016 + 0.000004 + 0.000001 = 0.004071
    assert first["rms_error_rad"] == pytest.approx(math.sqrt(0.004071 / 10), rel=1e-12)
    assert second["rms_error_rad"] == pytest.approx(math.sqrt(0.0004 / 10), rel=1e-12)
    # the last 3 ms of a 10 ms run (samples 7, 8, 9): max |e|
    assert first["final_abs_error_rad"] == pytest.approx(0.001, abs=1e-15)
    assert second["final_abs_error_rad"] == pytest.approx(0.02, abs=1e-15)


# ---------------------------------------------------------------------------------------------------
# TVSC (22)-(23) on a hand-made table: q2 grid {0, 1} rad, nearest cell

def _tables():
    tau = [[1.0, 2.0], [3.0, 4.0]]                            # tau~ at q2 = 0 and q2 = 1
    mu = [[[2.0, 0.0], [0.0, 1.0]], [[1.0, 0.5], [0.5, 1.0]]]
    return TorqueTables((1,), [[0.0, 1.0]], tau, mu, ("j1", "j2"), [4.0, 3.0], [0.0, 0.0])


def _tvsc(**options):
    return TVSC(_tables(), beta=10.0, boundary_layer=0.5, velocity_source="measured", **options)


Q_DOT, Q_REF, Q_REF_DOT, Q_REF_DDOT = np.array([0.2, -0.1]), np.zeros(2), np.array([1.0, 0.5]), np.array([0.5, -1.0])


def test_tvsc_law_23_with_averaging_22():
    law = _tvsc()
    # sample 1, q = (0.1, 0.1): cell q2 = 0. e = (0.1, 0.1), e_dot = (-0.8, -0.6), sigma = 4 * 0.1 - 0.8,
    # 3 * 0.1 - 0.6 = (-0.4, -0.3); sat(sigma / 0.5) = (-0.8, -0.6);
    # v = C qd_dot + qd_ddot - beta sat = (4 + 0.5 + 8, 1.5 - 1 + 6) = (12.5, 6.5); mu v = (25, 6.5)
    first = law.update(np.array([0.1, 0.1]), Q_DOT, Q_REF, Q_REF_DOT, Q_REF_DDOT)
    np.testing.assert_allclose(first.effort, [1.0 + 25.0, 2.0 + 6.5], rtol=1e-12)   # nothing to average yet
    # sample 2, q = (0.1, 0.9): cell q2 = 1. sigma = (-0.4, 2.7 - 0.6 = 2.1), sat = (-0.8, 1);
    # v = (12.5, 1.5 - 1 - 10 = -9.5); mu v = (12.5 - 4.75, 6.25 - 9.5) = (7.75, -3.25);
    # (22): tau^ = ((3, 4) + (1, 2)) / 2 = (2, 3)
    second = law.update(np.array([0.1, 0.9]), Q_DOT, Q_REF, Q_REF_DOT, Q_REF_DDOT)
    np.testing.assert_allclose(second.effort, [2.0 + 7.75, 3.0 - 3.25], rtol=1e-12)
    np.testing.assert_allclose(second.signals["switching"], [-0.8, 1.0], rtol=1e-12)


def test_tvsc_without_averaging_takes_the_table_entry_itself():
    law = _tvsc(averaging=False)
    law.update(np.array([0.1, 0.1]), Q_DOT, Q_REF, Q_REF_DOT, Q_REF_DDOT)
    second = law.update(np.array([0.1, 0.9]), Q_DOT, Q_REF, Q_REF_DOT, Q_REF_DDOT)
    np.testing.assert_allclose(second.effort, [3.0 + 7.75, 4.0 - 3.25], rtol=1e-12)


# ---------------------------------------------------------------------------------------------------
# the baselines at q = 0 on paper 000's arm (Appendix), where its Coriolis terms (sin q2) vanish

M0 = np.array([[2.786381322957, 1.034941634241], [1.034941634241, 0.676692607004]])
G0 = np.array([23.52140077821, 5.879377431907])   # h + g at q = 0: gravity alone
Q0, Q_REF0 = np.zeros(2), np.array([0.1, -0.05])


def test_the_arm_at_zero_is_what_the_hand_numbers_take():
    arm = TwoLinkPaperArm()
    np.testing.assert_allclose(arm.mass_matrix(Q0), M0, rtol=1e-11)
    np.testing.assert_allclose(arm.bias(Q0, Q_DOT), G0, rtol=1e-11)


def test_full_model_smc_by_hand():
    law = ModelSMC(TwoLinkPaperArm(), c=[4.0, 3.0], beta=10.0, boundary_layer=0.5, velocity_source="measured")
    # e = (-0.1, 0.05), e_dot = (-0.8, -0.6), sigma = (-0.4 - 0.8, 0.15 - 0.6) = (-1.2, -0.45), sat = (-1, -0.9)
    # v = C qd_dot + qd_ddot - beta sat - C q_dot = (4 + 0.5 + 10 - 0.8, 1.5 - 1 + 9 + 0.3) = (13.7, 9.8)
    step = law.update(Q0, Q_DOT, Q_REF0, Q_REF_DOT, Q_REF_DDOT)
    expected = [G0[0] + M0[0, 0] * 13.7 + M0[0, 1] * 9.8, G0[1] + M0[1, 0] * 13.7 + M0[1, 1] * 9.8]
    np.testing.assert_allclose(step.effort, expected, rtol=1e-11)
    np.testing.assert_allclose(step.signals["sliding_surface"], [-1.2, -0.45], rtol=1e-12)


def test_computed_torque_by_hand():
    law = ComputedTorque(TwoLinkPaperArm(), kp=400.0, kd=40.0, velocity_source="measured")
    # a = qd_ddot - Kd e_dot - Kp e = (0.5 + 32 + 40, -1 + 24 - 20) = (72.5, 3)
    step = law.update(Q0, Q_DOT, Q_REF0, Q_REF_DOT, Q_REF_DDOT)
    expected = [G0[0] + M0[0, 0] * 72.5 + M0[0, 1] * 3.0, G0[1] + M0[1, 0] * 72.5 + M0[1, 1] * 3.0]
    np.testing.assert_allclose(step.effort, expected, rtol=1e-11)
