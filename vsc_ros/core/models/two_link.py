"""Paper 000's two-link arm (Huang & Chang, Appendix), in closed form exactly as printed.

The Appendix writes the plant as x_dot = A x + B tau + G, eqn (19), with x = [q1, q2, q1_dot, q2_dot]:

    [q1_ddot, q2_ddot] = A_v(q2, q_dot) q_dot + B(q2) tau + G(q1, q2)

where every entry shares the printed denominator den = 1.41 + 0.49 cos q2 - (0.68 + 0.36 cos q2)^2.
In the interface of :class:`ArmModel` that is M = B^-1, h + g = -M (A_v q_dot + G), g = -M G.

The printed model is a physical arm (two 2 kg links, l1 = 0.6 m, centre of mass at 0.3 m,
I_com = 0.5 kg m^2, g = 9.81 m/s^2; ``urdf/two_link.urdf``) up to the rounding of its printed
coefficients. The printed A33 term ``(0.68 + 0.36 cos x2)(0.36 sin x2 x3)`` has the sign the
Christoffel symbols of M give (``test_models.py`` checks it against Pinocchio on the URDF arm; the
project notes claimed the opposite). ``coriolis_sign="flipped"`` reverses that term, the variant the
notes suspected, so its effect can be measured; it does not conserve energy.
"""
from __future__ import annotations

import math

import numpy as np

from vsc_ros.core.models.base import ArmModel, cos, joint_columns, joint_stack, matvec, sin

JOINT_NAMES = ("joint1", "joint2")
CORIOLIS_SIGNS = ("paper", "flipped")

#: the physical arm the Appendix rounds (urdf/two_link.urdf): per link mass (kg), centre of mass
#: (x along the link, y across it, m) and inertia about it (kg m^2); l1 (m), g (m/s^2)
PHYSICAL_LINKS = ((2.0, (0.3, 0.0, 0.0), 0.5), (2.0, (0.3, 0.0, 0.0), 0.5))
PHYSICAL_L1 = 0.6
PHYSICAL_GRAVITY = 9.81


class TwoLinkPaperArm(ArmModel):
    """Closed-form two-link arm of paper 000's Appendix."""

    configuration_joints = (0, 1)

    def __init__(self, coriolis_sign: str = "paper", effort_limits=None):
        if coriolis_sign not in CORIOLIS_SIGNS:
            raise ValueError(f"coriolis_sign must be one of {CORIOLIS_SIGNS}, got {coriolis_sign!r}")
        self.coriolis_sign = coriolis_sign
        self._a33_sign = 1.0 if coriolis_sign == "paper" else -1.0
        self.joint_names = JOINT_NAMES
        self.effort_limits = (np.full(2, np.inf) if effort_limits is None
                              else np.asarray(effort_limits, dtype=float).reshape(2))

    # --- the Appendix, term by term -------------------------------------------------------------
    @staticmethod
    def _den(c2):
        m12 = 0.68 + 0.36 * c2
        return 1.41 + 0.49 * c2 - m12 * m12  # a product, not ** 2: float pow and numpy's square may differ by 1 ulp

    def _appendix(self, q, q_dot):
        """The Appendix's entries: (A33, A34, A43, A44, B31, B32, B42, G3, G4); B41 = B32.

        Floats for one state (forward dynamics runs four times per RK4 step, and small numpy
        matrices would cost more than the formulas), (B,) arrays for a batch: the same formulas.
        """
        return self._entries(*joint_columns(q), *joint_columns(q_dot))

    def _entries(self, q1, q2, x3, x4, cos=cos, sin=sin):
        """:meth:`_appendix` on the components (floats or (B,) arrays); the float path passes math's cos and
        sin (the same values: :func:`vsc_ros.core.models.base.cos` picks math for a float anyway)."""
        c1, c2, s2, c12 = cos(q1), cos(q2), sin(q2), cos(q1 + q2)
        den = self._den(c2)
        m12 = 0.68 + 0.36 * c2
        a33 = (0.49 * s2 * x4 + self._a33_sign * m12 * (0.36 * s2 * x3)) / den
        a34 = (0.24 * s2 * x4) / den
        a43 = (-m12 * (0.72 * s2 * x4) + (2.08 + 0.72 * c2) * (-0.36 * s2 * x3)) / den
        a44 = (-m12 * (0.36 * s2 * x4)) / den
        b31, b32, b42 = 0.68 / den, -m12 / den, (2.08 + 0.72 * c2) / den
        g3 = (-12.0 * c1 + 2.12 * c2 * c12) / den
        g4 = (12.0 * c1 + 6.35 * c1 * c2 - c12 * (8.23 + 2.12 * c2)) / den
        return a33, a34, a43, a44, b31, b32, b42, g3, g4

    def _input_matrix(self, q: np.ndarray) -> np.ndarray:
        """B(q) of (19): [[B31, B32], [B41, B42]]."""
        _, _, _, _, b31, b32, b42, _, _ = self._appendix(q, np.zeros_like(q))
        return joint_stack([[b31, b32], [b32, b42]])

    def _velocity_matrix(self, q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
        """A_v(q, q_dot) of (19): [[A33, A34], [A43, A44]]."""
        a33, a34, a43, a44 = self._appendix(q, q_dot)[:4]
        return joint_stack([[a33, a34], [a43, a44]])

    def _gravity_term(self, q: np.ndarray) -> np.ndarray:
        """G(q) of (19): [G3, G4] (an acceleration)."""
        g3, g4 = self._appendix(q, np.zeros_like(q))[7:]
        return joint_stack([g3, g4])

    # --- ArmModel ------------------------------------------------------------------------------
    def forward_dynamics(self, q, q_dot, tau):
        """q_ddot = A_v q_dot + B tau + G, eqn (19) with the Appendix."""
        a33, a34, a43, a44, b31, b32, b42, g3, g4 = self._appendix(q, q_dot)
        x3, x4 = joint_columns(q_dot)
        t1, t2 = joint_columns(tau)
        return joint_stack([a33 * x3 + a34 * x4 + b31 * t1 + b32 * t2 + g3,
                            a43 * x3 + a44 * x4 + b32 * t1 + b42 * t2 + g4])

    def forward_dynamics_floats(self, q: list, q_dot: list, tau: list) -> list:
        """:meth:`forward_dynamics` of one state on Python floats (lists), bit for bit the same: the same
        operations in the same order, without numpy's per-call cost (the realtime loop integrates one state)."""
        a33, a34, a43, a44, b31, b32, b42, g3, g4 = self._entries(q[0], q[1], q_dot[0], q_dot[1], math.cos, math.sin)
        x3, x4 = q_dot
        t1, t2 = tau
        return [a33 * x3 + a34 * x4 + b31 * t1 + b32 * t2 + g3,
                a43 * x3 + a44 * x4 + b32 * t1 + b42 * t2 + g4]

    def mass_matrix(self, q):
        """M = B^-1 (the Appendix's B is M^-1 with a rounded determinant)."""
        c2 = cos(joint_columns(q)[1])
        m11, m12, m22 = 2.08 + 0.72 * c2, 0.68 + 0.36 * c2, 0.68
        scale = self._den(c2) / (m11 * m22 - m12 * m12)
        return joint_stack([[scale * m11, scale * m12], [scale * m12, scale * m22]])

    def bias(self, q, q_dot):
        """h + g = -M (A_v q_dot + G)."""
        a33, a34, a43, a44, _, _, _, g3, g4 = self._appendix(q, q_dot)
        x3, x4 = joint_columns(q_dot)
        return -matvec(self.mass_matrix(q), joint_stack([a33 * x3 + a34 * x4 + g3, a43 * x3 + a44 * x4 + g4]))

    def gravity(self, q):
        return -matvec(self.mass_matrix(q), self._gravity_term(q))

    def potential_energy(self, q):
        """V with dV/dq = g of the underlying physical arm (17.65 = (m1 lc1 + m2 l1) g, 5.89 = m2 lc2 g).

        Matches the printed G only up to its rounding.
        """
        return 17.65 * math.sin(q[0]) + 5.89 * math.sin(q[0] + q[1])


class TwoLinkArm(ArmModel):
    """The physical planar two-link arm, in closed form from its link parameters (batchable).

    Link i has mass m_i, centre of mass (x_i, y_i) in its own frame (x along the link, y in the
    plane), inertia I_i about its centre of mass and the joint axis; l1 joins the joints, a_i is
    motor inertia (armature), gravity g acts against the plane's y. With k_x = m2 l1 x2,
    k_y = m2 l1 y2 and p(q2) = k_x cos q2 - k_y sin q2:

        M11 = I1 + m1 |c1|^2 + I2 + m2 (l1^2 + |c2|^2) + 2 p + a1,  M12 = I2 + m2 |c2|^2 + p,
        M22 = I2 + m2 |c2|^2 + a2
        h   = [-w (2 q1_dot q2_dot + q2_dot^2), w q1_dot^2],  w = k_x sin q2 + k_y cos q2 = -dp/dq2
        g1  = g (m1 x1 + m2 l1) cos q1 - g m1 y1 sin q1 + g2,  g2 = g m2 (x2 cos q12 - y2 sin q12)

    The Appendix's arm (:class:`TwoLinkPaperArm`) is this arm with :data:`PHYSICAL_LINKS` and its
    coefficients rounded as printed. Every parameter may be a (B,) array: then ``batch_shape`` is
    (B,) and row b of a state batch is the plant with parameters b.
    """

    configuration_joints = (0, 1)

    def __init__(self, mass, com_x, com_y, inertia, armature=(0.0, 0.0), l1: float = PHYSICAL_L1,
                 gravity: float = PHYSICAL_GRAVITY, effort_limits=None):
        mass, com_x, com_y, inertia, armature = np.broadcast_arrays(
            *(np.asarray(v, dtype=float) for v in (mass, com_x, com_y, inertia, armature)))
        if mass.shape[-1:] != (2,):
            raise ValueError(f"two-link parameters need 2 values (one per link), got shape {mass.shape}")
        if np.any(mass <= 0) or np.any(inertia < 0) or np.any(armature < 0):
            raise ValueError("two-link arm: masses must be > 0, inertias and armature >= 0")
        self.joint_names = JOINT_NAMES
        self.batch_shape = mass.shape[:-1]
        self.effort_limits = (np.full(2, np.inf) if effort_limits is None
                              else np.asarray(effort_limits, dtype=float).reshape(2))
        (m1, m2), (x1, x2), (y1, y2), (i1, i2), (a1, a2) = (np.moveaxis(v, -1, 0)
                                                            for v in (mass, com_x, com_y, inertia, armature))
        second = i2 + m2 * (x2 * x2 + y2 * y2)
        self._m11 = i1 + m1 * (x1 * x1 + y1 * y1) + second + m2 * l1 * l1 + a1
        self._m12 = second
        self._m22 = second + a2
        self._kx, self._ky = m2 * l1 * x2, m2 * l1 * y2
        self._g1x, self._g1y = gravity * (m1 * x1 + m2 * l1), gravity * m1 * y1
        self._g2x, self._g2y = gravity * m2 * x2, gravity * m2 * y2

    def _terms(self, q):
        q1, q2 = joint_columns(q)
        c2, s2 = cos(q2), sin(q2)
        p = self._kx * c2 - self._ky * s2
        w = self._kx * s2 + self._ky * c2
        c12, s12 = cos(q1 + q2), sin(q1 + q2)
        g2 = self._g2x * c12 - self._g2y * s12
        g1 = self._g1x * cos(q1) - self._g1y * sin(q1) + g2
        return self._m11 + 2.0 * p, self._m12 + p, self._m22, w, g1, g2

    def mass_matrix(self, q):
        m11, m12, m22, _, _, _ = self._terms(q)
        return joint_stack([[m11, m12], [m12, m22]])

    def gravity(self, q):
        return joint_stack(self._terms(q)[4:])

    def bias(self, q, q_dot):
        _, _, _, w, g1, g2 = self._terms(q)
        v1, v2 = joint_columns(q_dot)
        return joint_stack([-w * (2.0 * v1 * v2 + v2 * v2) + g1, w * v1 * v1 + g2])

    def forward_dynamics(self, q, q_dot, tau):
        """q_ddot = M^-1 (tau - h - g), the 2 x 2 inverse written out."""
        m11, m12, m22, w, g1, g2 = self._terms(q)
        v1, v2 = joint_columns(q_dot)
        t1, t2 = joint_columns(tau)
        r1 = t1 + w * (2.0 * v1 * v2 + v2 * v2) - g1
        r2 = t2 - w * v1 * v1 - g2
        det = m11 * m22 - m12 * m12
        return joint_stack([(m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det])

    def potential_energy(self, q):
        q1, q2 = joint_columns(q)
        return (self._g1x * sin(q1) + self._g1y * cos(q1)
                + self._g2x * sin(q1 + q2) + self._g2y * cos(q1 + q2))
