"""Arm models: rigid-body identities, the paper arm against its URDF, PUMA 560 URDF and load case.

Run: ``cd <repo> && .venv/bin/python -m pytest test/test_models.py -q``
"""
from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from vsc_ros.models import ARM_NAMES, ArmModel, make_arm, urdf_path
from vsc_ros.models.pinocchio_arm import PinocchioArm
from vsc_ros.models import puma560
from vsc_ros.models.two_link import JOINT_NAMES as TWO_LINK_JOINTS, TwoLinkPaperArm

# every arm with the options it is tested under; "closed_form" marks the rounded paper model
ARMS = {
    "two_link_paper": ("two_link", {"coriolis_sign": "paper"}, True),
    "two_link_flipped": ("two_link", {"coriolis_sign": "flipped"}, True),
    "two_link_urdf": ("two_link_urdf", {}, False),
    "puma560": ("puma560", {}, False),
    "puma560_paper_load": ("puma560", {"load": "paper"}, False),
    "puma560_origin": ("puma560", {"inertia_reference": "origin"}, False),
}


def build(key) -> ArmModel:
    name, options, _ = ARMS[key]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the 'origin' reading warns about link 2
        return make_arm(name, **options)


def random_states(n, count, seed, v_scale=3.0):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield rng.uniform(-math.pi, math.pi, n), rng.uniform(-v_scale, v_scale, n)


def rk4_free(arm, q, v, dt, steps):
    """Free motion (tau = 0) under the project's own integrator (the one simulate and plant_sim use)."""
    from vsc_ros.simulation import PlantIntegrator

    plant = PlantIntegrator(arm, control_period=dt, initial_position=q, initial_velocity=v,
                            effort_limits=np.zeros(arm.n_joints))
    zero = np.zeros(arm.n_joints)
    for _ in range(steps):
        plant.advance(zero)
    return plant.q, plant.q_dot


def energy(arm, q, v):
    return arm.kinetic_energy(q, v) + arm.potential_energy(q)


# --- identities every arm satisfies ----------------------------------------------------------
@pytest.mark.parametrize("key", ARMS)
def test_mass_matrix_symmetric_positive_definite(key):
    arm = build(key)
    for q, _ in random_states(arm.n_joints, 200, 1):
        M = arm.mass_matrix(q)
        assert M.shape == (arm.n_joints, arm.n_joints)
        assert np.array_equal(M, M.T)
        assert np.linalg.eigvalsh(M)[0] > 1e-3


@pytest.mark.parametrize("key", ARMS)
def test_gravity_is_gradient_of_potential(key):
    arm = build(key)
    closed_form = ARMS[key][2]
    # the printed G and the potential (17.65, 5.89) agree only up to the paper's rounding
    tol = 0.05 if closed_form else 1e-6
    eps = 1e-6
    worst = 0.0
    for q, _ in random_states(arm.n_joints, 200, 2):
        grad = np.array([(arm.potential_energy(q + eps * e) - arm.potential_energy(q - eps * e)) / (2 * eps)
                         for e in np.eye(arm.n_joints)])
        worst = max(worst, float(np.abs(grad - arm.gravity(q)).max()))
    assert worst < tol
    if not closed_form:
        assert worst < 1e-6


@pytest.mark.parametrize("key", ARMS)
def test_forward_dynamics_matches_solve(key):
    arm = build(key)
    rng = np.random.default_rng(3)
    for q, v in random_states(arm.n_joints, 200, 3):
        tau = rng.uniform(-50, 50, arm.n_joints)
        expect = np.linalg.solve(arm.mass_matrix(q), tau - arm.bias(q, v))
        np.testing.assert_allclose(arm.forward_dynamics(q, v, tau), expect, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("key", ARMS)
def test_bias_at_rest_is_gravity(key):
    arm = build(key)
    for q, _ in random_states(arm.n_joints, 50, 4):
        np.testing.assert_allclose(arm.bias(q, np.zeros(arm.n_joints)), arm.gravity(q), atol=1e-12)


@pytest.mark.parametrize("key", ["two_link_urdf", "puma560", "puma560_paper_load", "puma560_origin"])
def test_pinocchio_free_motion_conserves_energy(key):
    arm = build(key)
    for q, v in random_states(arm.n_joints, 3, 5, v_scale=2.0):
        e0 = energy(arm, q, v)
        q1, v1 = rk4_free(arm, q, v, 1e-3, 2000)
        assert abs(energy(arm, q1, v1) - e0) < 1e-7 * max(1.0, abs(e0))
        assert np.abs(v1 - v).max() > 1e-2  # it did move


def test_two_link_closed_form_energy_paper_sign_only():
    """Paper sign: drift only from the printed rounding (measured <= 0.3 J in 2 s); flipped sign: no."""
    drift = {}
    for sign in ("paper", "flipped"):
        arm = TwoLinkPaperArm(sign)
        d = []
        for q, v in random_states(2, 6, 6, v_scale=2.0):
            q1, v1 = rk4_free(arm, q, v, 1e-3, 2000)
            d.append(abs(energy(arm, q1, v1) - energy(arm, q, v)))
        drift[sign] = max(d)
    assert drift["paper"] < 0.5
    assert drift["flipped"] > 10.0


# --- the paper's two-link arm against its URDF ----------------------------------------------
def test_two_link_urdf_matches_notes():
    arm = make_arm("two_link_urdf")
    assert arm.joint_names == TWO_LINK_JOINTS
    np.testing.assert_array_equal(arm.effort_limits, [200.0, 200.0])
    for q, _ in random_states(2, 100, 7):
        c = math.cos(q[1])
        m12 = 0.68 + 0.36 * c
        np.testing.assert_allclose(arm.mass_matrix(q), [[2.08 + 0.72 * c, m12], [m12, 0.68]], atol=1e-12)
        g12 = 2.0 * 0.3 * 9.81 * math.cos(q[0] + q[1])
        g1 = (2.0 * 0.3 + 2.0 * 0.6) * 9.81 * math.cos(q[0]) + g12
        np.testing.assert_allclose(arm.gravity(q), [g1, g12], atol=1e-12)


def test_two_link_closed_form_agrees_with_urdf():
    paper, urdf = TwoLinkPaperArm("paper"), make_arm("two_link_urdf")
    dm = dg = 0.0
    for q, _ in random_states(2, 500, 8):
        dm = max(dm, float(np.abs(paper.mass_matrix(q) - urdf.mass_matrix(q)).max()))
        dg = max(dg, float(np.abs(paper.gravity(q) - urdf.gravity(q)).max()))
    assert dm < 0.02  # measured 0.0136: B's printed determinant 1.41 + 0.49 c is rounded
    assert dg < 0.05  # measured 0.022


def test_printed_a33_sign_is_the_physical_one():
    """Coriolis/centrifugal part h = bias - gravity against Pinocchio's RNEA of urdf/two_link.urdf.

    The printed sign agrees up to the rounded coefficients (0.49 for 0.4896, 0.24 for 0.2448: measured
    |dh| <= 0.011 |q_dot|^2); the flipped one ('flipped' in two_link.py) is off by up to 1.4 |q_dot|^2.
    """
    urdf = make_arm("two_link_urdf")
    worst = {}
    for sign in ("paper", "flipped"):
        arm = TwoLinkPaperArm(sign)
        w = 0.0
        for q, v in random_states(2, 500, 9):
            h = arm.bias(q, v) - arm.gravity(q)
            h_ref = urdf.bias(q, v) - urdf.gravity(q)
            w = max(w, float(np.abs(h - h_ref).max() / (v @ v)))
        worst[sign] = w
    assert worst["paper"] < 0.02
    assert worst["flipped"] > 0.5


def test_printed_velocity_terms_equal_exact_physics_before_rounding():
    """With exact coefficients (0.4896, 0.2448 and the exact determinant) the printed-sign A_v q_dot
    is -M^-1 h of the physical arm to round-off; h = 0.36 sin q2 [-(2 q1d q2d + q2d^2), q1d^2]."""
    for q, v in random_states(2, 100, 10):
        c, s = math.cos(q[1]), math.sin(q[1])
        m11, m12, m22 = 2.08 + 0.72 * c, 0.68 + 0.36 * c, 0.68
        det = m11 * m22 - m12 ** 2
        x3, x4 = v
        a33 = (0.4896 * s * x4 + m12 * (0.36 * s * x3)) / det  # printed sign (+)
        a34 = (0.2448 * s * x4) / det
        a43 = (-m12 * (0.72 * s * x4) + m11 * (-0.36 * s * x3)) / det
        a44 = (-m12 * (0.36 * s * x4)) / det
        acc = np.array([a33 * x3 + a34 * x4, a43 * x3 + a44 * x4])
        h = 0.36 * s * np.array([-(2 * x3 * x4 + x4 ** 2), x3 ** 2])
        M = np.array([[m11, m12], [m12, m22]])
        np.testing.assert_allclose(acc, -np.linalg.solve(M, h), atol=1e-12)


# --- PUMA 560 ------------------------------------------------------------------------------
def test_puma_shipped_urdf_matches_dh_model():
    dh = puma560.make_puma560()
    path = urdf_path("puma560")
    assert path.read_text() == puma560.puma560_urdf(), "urdf/puma560.urdf drifted: regenerate it"
    urdf = PinocchioArm.from_urdf(path, configuration_joints=(1, 2))
    assert urdf.joint_names == dh.joint_names == puma560.JOINT_NAMES
    np.testing.assert_array_equal(urdf.effort_limits, np.full(3, np.inf))
    np.testing.assert_allclose(urdf.model.armature, puma560.ARMATURE, rtol=0, atol=0)
    for q, v in random_states(3, 200, 11):
        np.testing.assert_allclose(urdf.mass_matrix(q), dh.mass_matrix(q), atol=1e-10)
        np.testing.assert_allclose(urdf.bias(q, v), dh.bias(q, v), atol=1e-10)
        np.testing.assert_allclose(urdf.gravity(q), dh.gravity(q), atol=1e-10)


def test_puma_urdf_text_matches_for_load_case():
    import tempfile
    loaded = puma560.make_puma560(load="paper")
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "loaded.urdf"
        p.write_text(puma560.puma560_urdf(**puma560.PAPER_LOAD))
        urdf = PinocchioArm.from_urdf(p)
    for q, v in random_states(3, 50, 12):
        np.testing.assert_allclose(urdf.mass_matrix(q), loaded.mass_matrix(q), atol=1e-10)
        np.testing.assert_allclose(urdf.bias(q, v), loaded.bias(q, v), atol=1e-10)


def test_puma_dh_kinematics():
    """Frame {3} origin from the DH product, computed by hand, against Pinocchio's placement."""
    import pinocchio as pin
    arm = puma560.make_puma560()
    model, data = arm.model, arm.data
    fid = model.getFrameId("puma_link3")
    for q, _ in random_states(3, 20, 13):
        T = np.eye(4)
        for (alpha, a, d), th in zip(puma560.DH, q):
            ct, st, ca, sa = math.cos(th), math.sin(th), math.cos(alpha), math.sin(alpha)
            T = T @ np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st],
                              [0, sa, ca, d], [0, 0, 0, 1]])
        pin.framesForwardKinematics(model, data, q)
        np.testing.assert_allclose(data.oMf[fid].homogeneous, T, atol=1e-12)


def test_puma_configuration_joints_and_q1_independence():
    arm = puma560.make_puma560()
    assert arm.configuration_joints == (1, 2)
    for q, v in random_states(3, 50, 14):
        q_shift = q.copy()
        q_shift[0] += 1.234
        np.testing.assert_allclose(arm.mass_matrix(q_shift), arm.mass_matrix(q), atol=1e-12)
        np.testing.assert_allclose(arm.bias(q_shift, v), arm.bias(q, v), atol=1e-12)


def test_puma_link_inertias():
    for m, c, Ic in puma560.link_parameters():
        assert np.linalg.eigvalsh(Ic)[0] > 0
    for m, c, Ic in puma560.link_parameters(**puma560.PAPER_LOAD):
        assert np.linalg.eigvalsh(Ic)[0] > 0
    # reading Table 1's k^2 about the frame origin makes link 2 unphysical (measured eigenvalue -0.84)
    with pytest.warns(UserWarning, match="link 2"):
        params = puma560.link_parameters(inertia_reference="origin")
    eig = [np.linalg.eigvalsh(Ic)[0] for _, _, Ic in params]
    assert eig[0] > 0 and eig[2] > 0 and eig[1] < -0.5


def test_puma_load_case_triples_joint3_inertia_and_does_not_mutate():
    nominal = puma560.make_puma560()
    q0 = np.zeros(3)
    M_before = nominal.mass_matrix(q0)
    loaded = make_arm("puma560", load="paper")
    same = puma560.make_puma560(load_mass_3=15.03, gyration_scale_3=6.0)
    assert loaded.model is not nominal.model
    np.testing.assert_array_equal(nominal.mass_matrix(q0), M_before)
    np.testing.assert_array_equal(puma560.make_puma560().mass_matrix(q0), M_before)
    np.testing.assert_allclose(same.mass_matrix(q0), loaded.mass_matrix(q0), atol=1e-14)
    assert loaded.model.inertias[3].mass == pytest.approx(15.03)
    assert nominal.model.inertias[3].mass == pytest.approx(5.01)
    for q, _ in random_states(3, 50, 15):
        ratio = loaded.mass_matrix(q)[2, 2] / nominal.mass_matrix(q)[2, 2]
        assert 2.7 < ratio < 3.3  # measured 3.00 at q = 0
    # link-3 gravity grows with the mass: joint-3 gravity torque scales by exactly 3 (CoM kept)
    for q, _ in random_states(3, 20, 16):
        np.testing.assert_allclose(loaded.gravity(q)[2], 3.0 * nominal.gravity(q)[2], rtol=1e-9, atol=1e-12)


def test_puma_options_validated():
    with pytest.raises(ValueError, match="load"):
        puma560.make_puma560(load="heavy")
    with pytest.raises(ValueError, match="cannot be combined"):
        puma560.make_puma560(load_mass_3=10.0, load="paper")
    with pytest.raises(ValueError, match="positive"):
        puma560.make_puma560(load_mass_3=-1.0)
    with pytest.raises(ValueError, match="inertia_reference"):
        puma560.make_puma560(inertia_reference="centroid")
    limited = puma560.make_puma560(effort_limits=[97.6, 186.4, 89.4])
    np.testing.assert_array_equal(limited.effort_limits, [97.6, 186.4, 89.4])
    np.testing.assert_array_equal(puma560.make_puma560().effort_limits, np.full(3, np.inf))


# --- PinocchioArm -------------------------------------------------------------------------
def test_pinocchio_arm_returns_fresh_arrays():
    arm = make_arm("puma560")
    q, v = np.array([0.1, 0.2, 0.3]), np.array([0.5, -0.4, 0.3])
    M1 = arm.mass_matrix(q)
    b1 = arm.bias(q, v)
    g1 = arm.gravity(q)
    a1 = arm.forward_dynamics(q, v, np.zeros(3))
    keep = [x.copy() for x in (M1, b1, g1, a1)]
    q2, v2 = np.array([1.0, -1.0, 2.0]), np.array([-2.0, 1.0, 0.5])
    arm.mass_matrix(q2), arm.bias(q2, v2), arm.gravity(q2), arm.forward_dynamics(q2, v2, np.ones(3))
    for x, k in zip((M1, b1, g1, a1), keep):
        np.testing.assert_array_equal(x, k)
    # lists work as inputs
    np.testing.assert_allclose(arm.mass_matrix(list(q)), M1)
    # the explicit mirroring path (for bindings whose crba leaves the lower triangle empty)
    arm._mirror = True
    np.testing.assert_array_equal(arm.mass_matrix(q), M1)


def test_pinocchio_arm_joint_names_and_limits():
    import pinocchio as pin
    path = urdf_path("two_link")
    with pytest.raises(ValueError, match="do not match"):
        PinocchioArm(pin.buildModelFromUrdf(str(path)), joint_names=("joint2", "joint1"))
    model = pin.buildModelFromUrdf(str(path))
    model.effortLimit = np.array([0.0, 50.0])
    np.testing.assert_array_equal(PinocchioArm(model).effort_limits, [np.inf, 50.0])
    with pytest.raises(FileNotFoundError):
        PinocchioArm.from_urdf(path.with_name("missing.urdf"))


# --- registry -----------------------------------------------------------------------------
def test_make_arm_names_and_errors():
    assert set(ARM_NAMES) == {"two_link", "two_link_urdf", "urdf", "puma560"}
    for name in ARM_NAMES:
        options = {"path": "two_link.urdf"} if name == "urdf" else {}
        assert isinstance(make_arm(name, **options), ArmModel)
    assert isinstance(make_arm("two_link", coriolis_sign="flipped"), TwoLinkPaperArm)
    with pytest.raises(ValueError, match="needs a URDF file"):
        make_arm("urdf")
    with pytest.raises(ValueError, match="valid names: two_link, two_link_urdf, urdf, puma560"):
        make_arm("puma")
    with pytest.raises(ValueError, match="valid options: coriolis_sign"):
        make_arm("two_link", load="paper")
    with pytest.raises(ValueError, match="valid options: none"):
        make_arm("two_link_urdf", coriolis_sign="paper")
    with pytest.raises(ValueError, match="coriolis_sign"):
        make_arm("two_link", coriolis_sign="wrong")


def test_urdf_path():
    assert urdf_path("two_link") == urdf_path("two_link.urdf")
    assert urdf_path("two_link").is_file()
    with pytest.raises(FileNotFoundError, match="looked in"):
        urdf_path("no_such_arm")
