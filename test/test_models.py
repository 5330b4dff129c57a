"""Arm models against numbers from outside the code under test.

Independent references: a Lagrangian derived here by hand (DH transforms, Jacobians and, for the
link-frame reading, the Lagrange-Euler pseudo-inertia, all in plain numpy, no Pinocchio) from
parameters copied here from paper 003's Table 1 and from Corke's ``mdl_puma560``; the review's
M(0) diagonals; the two-link arm's closed-form physics. A few tests check identities of the
interface itself (symmetry, bias at rest = gravity, ABA = solve); they say so.

Run: ``cd <repo> && .venv/bin/python -m pytest test/test_models.py -q``
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from vsc_ros.core.models import ARM_NAMES, ArmModel, make_arm, urdf_path
from vsc_ros.core.models.pinocchio_arm import PinocchioArm
from vsc_ros.core.models import puma560, puma560_armstrong
from vsc_ros.core.models.two_link import JOINT_NAMES as TWO_LINK_JOINTS, TwoLinkPaperArm

# every arm with the options it is tested under; "closed_form" marks the rounded paper model
ARMS = {
    "two_link_paper": ("two_link", {"coriolis_sign": "paper"}, True),
    "two_link_flipped": ("two_link", {"coriolis_sign": "flipped"}, True),
    "two_link_urdf": ("two_link_urdf", {}, False),
    "puma560": ("puma560", {}, False),
    "puma560_paper_load": ("puma560", {"load": "paper"}, False),
    "puma560_com": ("puma560", {"inertia_reference": "com"}, False),
    "puma560_com_paper_load": ("puma560", {"inertia_reference": "com", "load": "paper"}, False),
    "puma560_armstrong": ("puma560_armstrong", {}, False),
    "puma560_armstrong_paper_load": ("puma560_armstrong", {"load": "paper"}, False),
}
PINOCCHIO_ARMS = [key for key, (_, _, closed_form) in ARMS.items() if not closed_form]


def build(key) -> ArmModel:
    name, options, _ = ARMS[key]
    return make_arm(name, **options)


def random_states(n, count, seed, v_scale=3.0):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield rng.uniform(-math.pi, math.pi, n), rng.uniform(-v_scale, v_scale, n)


def rk4_free(arm, q, v, dt, steps):
    """Free motion (tau = 0) under the project's own integrator (the one simulate and plant_sim use)."""
    from vsc_ros.core.simulation import PlantIntegrator

    plant = PlantIntegrator(arm, control_period=dt, initial_position=q, initial_velocity=v,
                            effort_limits=np.zeros(arm.n_joints))
    zero = np.zeros(arm.n_joints)
    for _ in range(steps):
        plant.advance(zero)
    return plant.q, plant.q_dot


# --- the hand-derived Lagrangian ------------------------------------------------------------
# Parameters copied from the sources, not imported from vsc_ros: a wrong constant in the code fails.
G0 = 9.81
#: paper 003, Appendix Table 1 and the DH rows the project uses (alpha, a, d)
TABLE_1 = {
    "dh": [(-math.pi / 2, 0.0, 0.0), (0.0, 0.4318, 0.0), (math.pi / 2, -0.0191, 0.1505)],
    "mass": [12.96, 22.37, 5.01],
    "com": [(0.0, 0.3088, 0.0389), (-0.3289, 0.0050, 0.2038), (0.0204, 0.0137, 0.0037)],
    "k2": [(0.1816, 0.0152, 0.1811), (0.0596, 0.1930, 0.1514), (0.0151, 0.0155, 0.0021)],
    "motor": [0.7766, 2.3616, 0.5827],
}
#: paper 003 section 4, as printed: "m3 = 15.03, k3xx = 0.0906, k3yy = 0.093 and k3zz = 0.0126"
TABLE_1_LOADED = dict(TABLE_1, mass=[12.96, 22.37, 15.03], k2=TABLE_1["k2"][:2] + [(0.0906, 0.093, 0.0126)])
#: Corke's Robotics Toolbox mdl_puma560 (Armstrong, Khatib & Burdick 1986), links 1-3; Jm G^2 armature
ARMSTRONG = {
    "dh": [(math.pi / 2, 0.0, 0.0), (0.0, 0.4318, 0.0), (-math.pi / 2, 0.0203, 0.15005)],
    "mass": [0.0, 17.4, 4.8],
    "com": [(0.0, 0.0, 0.0), (-0.3638, 0.006, 0.2275), (-0.0203, -0.0141, 0.070)],
    "inertia": [(0.0, 0.35, 0.0), (0.13, 0.524, 0.539), (0.066, 0.086, 0.0125)],
    "motor": [200e-6 * 62.6111 ** 2, 200e-6 * 107.815 ** 2, 200e-6 * 53.7063 ** 2],
}
#: the same relative load: m3 x 3, k^2 x 6, so I about the centre of mass x 18
ARMSTRONG_LOADED = dict(ARMSTRONG, mass=[0.0, 17.4, 14.4],
                        inertia=ARMSTRONG["inertia"][:2] + [tuple(18 * v for v in ARMSTRONG["inertia"][2])])
#: the arms below, read as: (parameters, "com" = Jacobian form with I = m diag(k^2) about the centre of
#: mass, "link_frame" = Lagrange-Euler pseudo-inertia about the link frame, "inertia" = I about the CoM)
HAND_MODELS = {
    "puma560": (TABLE_1, "link_frame"),
    "puma560_paper_load": (TABLE_1_LOADED, "link_frame"),
    "puma560_com": (TABLE_1, "com"),
    "puma560_com_paper_load": (TABLE_1_LOADED, "com"),
    "puma560_armstrong": (ARMSTRONG, "inertia"),
    "puma560_armstrong_paper_load": (ARMSTRONG_LOADED, "inertia"),
}
#: chosen configurations (rad): zero, the review's worst case of the rigid part, and arbitrary ones
CONFIGURATIONS = [(0.0, 0.0, 0.0), (0.0, -math.pi / 2, -math.pi / 2), (0.3, -0.7, 1.1),
                  (-1.2, 2.0, -2.5), (2.5, 1.0, 0.4)]
VELOCITY = np.array([0.5, -1.0, 1.5])


def dh_matrix(alpha, a, d, theta):
    """Standard DH: Rz(theta) Tz(d) Tx(a) Rx(alpha)."""
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st],
                     [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]])


def frames(dh, q):
    """[0T_0 = I, 0T_1, ..., 0T_n]."""
    T = [np.eye(4)]
    for (alpha, a, d), theta in zip(dh, q):
        T.append(T[-1] @ dh_matrix(alpha, a, d, theta))
    return T


def hand_mass_matrix(key, q):
    p, reading = HAND_MODELS[key]
    T = frames(p["dh"], q)
    n = len(q)
    M = np.diag(p["motor"]).astype(float)
    if reading == "link_frame":
        # Lagrange-Euler (Fu, Gonzalez & Lee 3.2): M_jk = sum_i tr(U_ij J_i U_ik^T), U_ij = dT_i/dq_j
        Q = np.zeros((4, 4))
        Q[0, 1], Q[1, 0] = -1.0, 1.0
        for i in range(1, n + 1):
            m, (x, y, z), (kxx, kyy, kzz) = p["mass"][i - 1], p["com"][i - 1], p["k2"][i - 1]
            J = np.array([[m * (-kxx + kyy + kzz) / 2, 0, 0, m * x], [0, m * (kxx - kyy + kzz) / 2, 0, m * y],
                          [0, 0, m * (kxx + kyy - kzz) / 2, m * z], [m * x, m * y, m * z, m]])
            U = [T[j - 1] @ Q @ np.linalg.inv(T[j - 1]) @ T[i] for j in range(1, i + 1)]
            for j in range(i):
                for k in range(i):
                    M[j, k] += np.trace(U[j] @ J @ U[k].T)
        return M
    for i in range(1, n + 1):
        m, c = p["mass"][i - 1], np.array(p["com"][i - 1])
        R, o = T[i][:3, :3], T[i][:3, 3]
        I_c = m * np.diag(p["k2"][i - 1]) if reading == "com" else np.diag(p["inertia"][i - 1])
        p_c = o + R @ c
        Jv, Jw = np.zeros((3, n)), np.zeros((3, n))
        for j in range(i):  # joint j+1 turns about z_j through o_j
            z, o_j = T[j][:3, 2], T[j][:3, 3]
            Jv[:, j], Jw[:, j] = np.cross(z, p_c - o_j), z
        M += m * Jv.T @ Jv + Jw.T @ R @ I_c @ R.T @ Jw
    return M


def hand_potential(key, q):
    """V = sum_i m_i g0 z(c_i), base z up."""
    p, _ = HAND_MODELS[key]
    T = frames(p["dh"], q)
    return sum(m * G0 * (T[i + 1] @ np.append(c, 1.0))[2] for i, (m, c) in enumerate(zip(p["mass"], p["com"])))


def hand_gravity(key, q, eps=1e-6):
    q = np.asarray(q, dtype=float)
    return np.array([(hand_potential(key, q + eps * e) - hand_potential(key, q - eps * e)) / (2 * eps)
                     for e in np.eye(len(q))])


def hand_coriolis(key, q, v, eps=1e-6):
    """h_i = sum_jk (dM_ij/dq_k - 1/2 dM_jk/dq_i) v_j v_k, the Christoffel form, dM by central differences."""
    q = np.asarray(q, dtype=float)
    dM = [(hand_mass_matrix(key, q + eps * e) - hand_mass_matrix(key, q - eps * e)) / (2 * eps)
          for e in np.eye(len(q))]
    return np.array([sum((dM[k][i, j] - 0.5 * dM[i][j, k]) * v[j] * v[k]
                         for j in range(len(q)) for k in range(len(q))) for i in range(len(q))])


def hand_energy(key, q, v):
    return 0.5 * v @ hand_mass_matrix(key, q) @ v + hand_potential(key, q)


# --- identities of the interface (internal consistency; the numbers are checked further down) ---
@pytest.mark.parametrize("key", ARMS)
def test_mass_matrix_symmetric_positive_definite(key):
    arm = build(key)
    for q, _ in random_states(arm.n_joints, 200, 1):
        M = arm.mass_matrix(q)
        assert M.shape == (arm.n_joints, arm.n_joints)
        assert np.array_equal(M, M.T)
        assert np.linalg.eigvalsh(M)[0] > 1e-3


@pytest.mark.parametrize("key", ARMS)
def test_forward_dynamics_matches_solve(key):
    """Identity: ABA against CRBA/RNEA of the same model; the hand Lagrangian backs the numbers."""
    arm = build(key)
    rng = np.random.default_rng(3)
    for q, v in random_states(arm.n_joints, 200, 3):
        tau = rng.uniform(-50, 50, arm.n_joints)
        expect = np.linalg.solve(arm.mass_matrix(q), tau - arm.bias(q, v))
        np.testing.assert_allclose(arm.forward_dynamics(q, v, tau), expect, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("key", ARMS)
def test_bias_at_rest_is_gravity(key):
    """Identity of the interface (h(q, 0) = 0); g itself is checked against the hand Lagrangian."""
    arm = build(key)
    for q, _ in random_states(arm.n_joints, 50, 4):
        np.testing.assert_allclose(arm.bias(q, np.zeros(arm.n_joints)), arm.gravity(q), atol=1e-12)


# --- independent numbers -----------------------------------------------------------------------
@pytest.mark.parametrize("key", list(HAND_MODELS))
def test_puma_matches_hand_derived_lagrangian(key):
    """M(q), g(q), h(q, q_dot) and q_ddot against the Lagrangian written out above."""
    arm = build(key)
    for q in CONFIGURATIONS:
        q = np.array(q)
        M = hand_mass_matrix(key, q)
        g = hand_gravity(key, q)
        h = hand_coriolis(key, q, VELOCITY)
        np.testing.assert_allclose(arm.mass_matrix(q), M, rtol=0, atol=1e-9, err_msg=f"M at q = {q}")
        np.testing.assert_allclose(arm.gravity(q), g, rtol=0, atol=1e-6, err_msg=f"g at q = {q}")
        np.testing.assert_allclose(arm.bias(q, VELOCITY), h + g, rtol=0, atol=1e-5, err_msg=f"h at q = {q}")
        tau = np.array([30.0, -20.0, 10.0])
        np.testing.assert_allclose(arm.forward_dynamics(q, VELOCITY, tau), np.linalg.solve(M, tau - h - g),
                                   rtol=0, atol=1e-5)
        V0 = arm.potential_energy(np.zeros(3)) - hand_potential(key, np.zeros(3))
        assert arm.potential_energy(q) - hand_potential(key, q) == pytest.approx(V0, abs=1e-9)


def test_puma_mass_matrix_at_zero_matches_the_review():
    """M(0) diagonals the fidelity review computed outside the project (motor inertia included)."""
    review = {"puma560_com": (7.56, 7.00, 0.66), "puma560": (4.19, 4.58, 0.66),
              "puma560_armstrong": (3.68, 3.95, 0.69)}
    for key, diagonal in review.items():
        np.testing.assert_allclose(np.diag(build(key).mass_matrix(np.zeros(3))), diagonal, atol=0.006,
                                   err_msg=key)


def test_two_link_urdf_potential_is_the_physical_one():
    """V = 17.658 sin q1 + 5.886 sin(q1 + q2) (m g l of the notes' arm) up to a constant, and g = dV/dq."""
    arm = make_arm("two_link_urdf")
    V0 = arm.potential_energy(np.zeros(2))
    for q, _ in random_states(2, 50, 2):
        V = 17.658 * math.sin(q[0]) + 5.886 * math.sin(q[0] + q[1])
        assert arm.potential_energy(q) - V0 == pytest.approx(V, abs=1e-9)


def test_two_link_closed_form_gravity_is_gradient_of_physical_potential():
    """The printed G (through M = B^-1) against dV/dq of the physical arm: equal up to the printed rounding."""
    worst = 0.0
    for key in ("two_link_paper", "two_link_flipped"):
        arm = build(key)
        for q, _ in random_states(2, 200, 2):
            grad = np.array([17.65 * math.cos(q[0]) + 5.89 * math.cos(q[0] + q[1]), 5.89 * math.cos(q[0] + q[1])])
            worst = max(worst, float(np.abs(grad - arm.gravity(q)).max()))
    assert worst < 0.05  # measured 0.022


@pytest.mark.parametrize("key", ["puma560", "puma560_paper_load", "puma560_com", "puma560_armstrong"])
def test_pinocchio_free_motion_conserves_hand_energy(key):
    """Integrated with the arm's model, measured with the hand-derived energy: a wrong model drifts."""
    arm = build(key)
    for q, v in random_states(arm.n_joints, 2, 5, v_scale=2.0):
        e0 = hand_energy(key, q, v)
        q1, v1 = rk4_free(arm, q, v, 1e-3, 2000)
        assert abs(hand_energy(key, q1, v1) - e0) < 1e-6 * max(1.0, abs(e0))
        assert np.abs(v1 - v).max() > 1e-2  # it did move


def test_two_link_urdf_free_motion_conserves_physical_energy():
    arm = make_arm("two_link_urdf")

    def energy(q, v):
        c = math.cos(q[1])
        M = np.array([[2.08 + 0.72 * c, 0.68 + 0.36 * c], [0.68 + 0.36 * c, 0.68]])
        return 0.5 * v @ M @ v + 17.658 * math.sin(q[0]) + 5.886 * math.sin(q[0] + q[1])

    for q, v in random_states(2, 3, 5, v_scale=2.0):
        q1, v1 = rk4_free(arm, q, v, 1e-3, 2000)
        assert abs(energy(q1, v1) - energy(q, v)) < 1e-7 * max(1.0, abs(energy(q, v)))


def energy(arm, q, v):
    return arm.kinetic_energy(q, v) + arm.potential_energy(q)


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
@pytest.mark.parametrize("name,generator,key", [
    ("puma560", puma560.puma560_urdf, "puma560"),
    ("puma560_armstrong", puma560_armstrong.puma560_armstrong_urdf, "puma560_armstrong")])
def test_puma_shipped_urdf_matches_hand_lagrangian(name, generator, key):
    path = urdf_path(name)
    assert path.read_text() == generator(), f"urdf/{name}.urdf drifted: regenerate it"
    urdf = PinocchioArm.from_urdf(path, configuration_joints=(1, 2))
    assert urdf.joint_names == puma560.JOINT_NAMES
    np.testing.assert_array_equal(urdf.effort_limits, np.full(3, np.inf))
    np.testing.assert_allclose(urdf.model.armature, HAND_MODELS[key][0]["motor"], rtol=1e-12, atol=0)
    for q in CONFIGURATIONS:
        np.testing.assert_allclose(urdf.mass_matrix(q), hand_mass_matrix(key, q), atol=1e-9)
        np.testing.assert_allclose(urdf.gravity(q), hand_gravity(key, q), atol=1e-6)


@pytest.mark.parametrize("reading,key", [("link_frame", "puma560_paper_load"), ("com", "puma560_com_paper_load")])
def test_puma_urdf_text_for_load_case_matches_hand_lagrangian(tmp_path, reading, key):
    p = tmp_path / "loaded.urdf"
    p.write_text(puma560.puma560_urdf(**puma560.PAPER_LOAD, inertia_reference=reading))
    urdf = PinocchioArm.from_urdf(p)
    for q in CONFIGURATIONS:
        np.testing.assert_allclose(urdf.mass_matrix(q), hand_mass_matrix(key, q), atol=1e-9)
        np.testing.assert_allclose(urdf.bias(q, VELOCITY), hand_coriolis(key, q, VELOCITY) + hand_gravity(key, q),
                                   atol=1e-5)


def test_puma_dh_kinematics():
    """Frame {3} origin from the DH product, computed by hand, against Pinocchio's placement."""
    import pinocchio as pin
    for key in ("puma560", "puma560_armstrong"):
        arm = build(key)
        model, data = arm.model, arm.data
        fid = model.getFrameId("puma_link3")
        for q, _ in random_states(3, 20, 13):
            pin.framesForwardKinematics(model, data, q)
            np.testing.assert_allclose(data.oMf[fid].homogeneous, frames(HAND_MODELS[key][0]["dh"], q)[3],
                                       atol=1e-12)


def test_puma_configuration_joints_and_q1_independence():
    for key in ("puma560", "puma560_com", "puma560_armstrong"):
        arm = build(key)
        assert arm.configuration_joints == (1, 2)
        for q, v in random_states(3, 50, 14):
            q_shift = q.copy()
            q_shift[0] += 1.234
            np.testing.assert_allclose(arm.mass_matrix(q_shift), arm.mass_matrix(q), atol=1e-12)
            np.testing.assert_allclose(arm.bias(q_shift, v), arm.bias(q, v), atol=1e-12)


def test_puma_link_frame_reading_is_no_rigid_body_but_its_mass_matrix_is_positive_definite():
    """Link 2 read about its frame: central inertia eigenvalue -0.84 kg m^2, pseudo-inertia indefinite.
    M(q) with the motor inertia is positive definite over the (q2, q3) circle (5 deg grid, measured
    smallest eigenvalue 0.65 kg m^2 nominal, 0.98 loaded); the rigid-body part alone is not (-0.41)."""
    central = [np.linalg.eigvalsh(inertia.inertia)[0] for inertia in puma560.link_inertias()]
    assert central[0] > 0 and central[2] > 0 and central[1] == pytest.approx(-0.8408, abs=1e-3)
    assert np.linalg.eigvalsh(puma560.pseudo_inertia(22.37, (-0.3289, 0.0050, 0.2038),
                                                     (0.0596, 0.1930, 0.1514)))[0] < -0.9
    assert all(np.linalg.eigvalsh(inertia.inertia)[0] > 0 for inertia in puma560.link_inertias(
        inertia_reference="com"))
    grid = np.radians(np.arange(-180.0, 180.0, 5.0))

    def smallest(arm):
        return min(np.linalg.eigvalsh(arm.mass_matrix(np.array([0.0, a, b])))[0] for a in grid for b in grid)

    assert smallest(build("puma560")) == pytest.approx(0.651, abs=0.005)
    assert smallest(build("puma560_paper_load")) == pytest.approx(0.982, abs=0.005)
    assert smallest(build("puma560_com")) > 0.6
    rigid = PinocchioArm(puma560.build_puma560_model(armature=None), configuration_joints=(1, 2))
    assert smallest(rigid) == pytest.approx(-0.405, abs=0.005)
    with pytest.raises(ValueError, match="not positive definite"):
        puma560.make_puma560(armature=None)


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
        puma560.make_puma560(inertia_reference="origin")
    with pytest.raises(ValueError, match="cannot be combined"):
        puma560_armstrong.make_puma560_armstrong(load_mass_3=10.0, load="paper")
    with pytest.raises(ValueError, match="valid options: load, load_mass_3, gyration_scale_3, effort_limits"):
        make_arm("puma560_armstrong", inertia_reference="com")
    limited = puma560.make_puma560(effort_limits=[97.6, 186.4, 89.4])
    np.testing.assert_array_equal(limited.effort_limits, [97.6, 186.4, 89.4])
    np.testing.assert_array_equal(puma560.make_puma560().effort_limits, np.full(3, np.inf))
    assert puma560.DEFAULT_INERTIA_REFERENCE == "link_frame"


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
    assert set(ARM_NAMES) == {"two_link", "two_link_urdf", "urdf", "puma560", "puma560_armstrong"}
    for name in ARM_NAMES:
        options = {"path": "two_link.urdf"} if name == "urdf" else {}
        assert isinstance(make_arm(name, **options), ArmModel)
    assert isinstance(make_arm("two_link", coriolis_sign="flipped"), TwoLinkPaperArm)
    with pytest.raises(ValueError, match="needs a URDF file"):
        make_arm("urdf")
    with pytest.raises(ValueError, match="valid names: two_link, two_link_urdf, urdf, puma560, puma560_armstrong"):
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


def _two_link_urdf_with(joint2_type: str, tmp_path: Path) -> Path:
    """urdf/two_link.urdf with joint2 of another type (prismatic: along the link; continuous: no limits)."""
    text = urdf_path("two_link").read_text()
    head, tail = text.split('<joint name="joint2" type="revolute">', 1)
    if joint2_type == "continuous":
        tail = tail.replace('<limit lower="-6.283185307179586" upper="6.283185307179586"', "<limit", 1)
    path = tmp_path / f"two_link_{joint2_type}.urdf"
    path.write_text(f'{head}<joint name="joint2" type="{joint2_type}">{tail}')
    return path


@pytest.mark.parametrize("joint2_type,needle", [
    ("prismatic", "prismatic (it moves in metres; hold it with urdf.locked_joints)"), ("continuous", "continuous")])
def test_non_revolute_urdf_joints_are_refused_by_name(tmp_path, joint2_type, needle):
    """Issue 8, 4: a prismatic joint was run as if it were revolute (degrees, 2 pi wrap); now the arm, and
    `vsc-ros simulate` of a scenario on it, refuse it naming the joint."""
    import subprocess
    import sys

    import yaml

    path = _two_link_urdf_with(joint2_type, tmp_path)
    with pytest.raises(ValueError, match=rf"joint .joint2. is {re.escape(needle)}.*revolute joints only"):
        PinocchioArm.from_urdf(path)
    scenario = yaml.safe_load((Path(__file__).resolve().parents[1] / "config" / "tvsc_two_link_urdf.yaml").read_text())
    scenario["/**"]["ros__parameters"]["urdf_file"] = str(path)
    scenario_file = tmp_path / "mine.yaml"
    scenario_file.write_text(yaml.safe_dump(scenario))
    result = subprocess.run([sys.executable, "-m", "vsc_ros", "simulate", str(scenario_file), "--duration", "0.1"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "joint 'joint2'" in result.stderr, result.stderr


def test_one_state_float_integration_equals_the_array_integration_bit_for_bit():
    """A single run integrates on Python floats (TwoLinkPaperArm.forward_dynamics_floats, rk4_step_floats); a
    batch of one row goes through the numpy path: the same operations, so the same bits, under random efforts
    and a disturbance, over 3000 periods with 2 substeps."""
    from vsc_ros.core.models.two_link import TwoLinkPaperArm
    from vsc_ros.core.simulation import Disturbance, PlantIntegrator

    rng = np.random.default_rng(7)
    arm = TwoLinkPaperArm()
    disturbance = Disturbance(np.array([0.5, -0.2]), np.array([3.0, 1.0]), np.array([2.0, 5.0]))
    one = PlantIntegrator(arm, 1e-3, substeps=2, initial_position=[1.0, 0.3], disturbance=disturbance)
    batch = PlantIntegrator(arm, 1e-3, substeps=2, initial_position=[[1.0, 0.3]], disturbance=disturbance)
    assert one.q.shape == (2,) and batch.q.shape == (1, 2)
    for _ in range(3000):
        tau = rng.normal(size=2) * 40.0
        one.advance(tau)
        batch.advance(tau[None, :])
        assert np.array_equal(one.q, batch.q[0]) and np.array_equal(one.q_dot, batch.q_dot[0])
    assert np.all(np.abs(one.q) > 0.1)   # it moved
