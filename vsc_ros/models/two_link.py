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

from .base import ArmModel

JOINT_NAMES = ("joint1", "joint2")
CORIOLIS_SIGNS = ("paper", "flipped")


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
    def _den(c2: float) -> float:
        return 1.41 + 0.49 * c2 - (0.68 + 0.36 * c2) ** 2

    def _appendix(self, q, q_dot):
        """The Appendix's entries as floats: (A33, A34, A43, A44, B31, B32, B42, G3, G4); B41 = B32.

        Plain float arithmetic: forward dynamics runs four times per RK4 step, and building small
        numpy matrices would cost more than the formulas.
        """
        c1, c2, s2 = math.cos(q[0]), math.cos(q[1]), math.sin(q[1])
        c12 = math.cos(q[0] + q[1])
        x3, x4 = float(q_dot[0]), float(q_dot[1])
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
        _, _, _, _, b31, b32, b42, _, _ = self._appendix(q, (0.0, 0.0))
        return np.array([[b31, b32], [b32, b42]])

    def _velocity_matrix(self, q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
        """A_v(q, q_dot) of (19): [[A33, A34], [A43, A44]]."""
        a33, a34, a43, a44 = self._appendix(q, q_dot)[:4]
        return np.array([[a33, a34], [a43, a44]])

    def _gravity_term(self, q: np.ndarray) -> np.ndarray:
        """G(q) of (19): [G3, G4] (an acceleration)."""
        g3, g4 = self._appendix(q, (0.0, 0.0))[7:]
        return np.array([g3, g4])

    # --- ArmModel ------------------------------------------------------------------------------
    def forward_dynamics(self, q, q_dot, tau):
        """q_ddot = A_v q_dot + B tau + G, eqn (19) with the Appendix."""
        a33, a34, a43, a44, b31, b32, b42, g3, g4 = self._appendix(q, q_dot)
        x3, x4 = float(q_dot[0]), float(q_dot[1])
        t1, t2 = float(tau[0]), float(tau[1])
        return np.array([a33 * x3 + a34 * x4 + b31 * t1 + b32 * t2 + g3,
                         a43 * x3 + a44 * x4 + b32 * t1 + b42 * t2 + g4])

    def mass_matrix(self, q):
        """M = B^-1 (the Appendix's B is M^-1 with a rounded determinant)."""
        c2 = math.cos(q[1])
        m11, m12, m22 = 2.08 + 0.72 * c2, 0.68 + 0.36 * c2, 0.68
        scale = self._den(c2) / (m11 * m22 - m12 * m12)
        return scale * np.array([[m11, m12], [m12, m22]])

    def bias(self, q, q_dot):
        """h + g = -M (A_v q_dot + G)."""
        a33, a34, a43, a44, _, _, _, g3, g4 = self._appendix(q, q_dot)
        x3, x4 = float(q_dot[0]), float(q_dot[1])
        return -self.mass_matrix(q) @ np.array([a33 * x3 + a34 * x4 + g3, a43 * x3 + a44 * x4 + g4])

    def gravity(self, q):
        return -self.mass_matrix(q) @ self._gravity_term(q)

    def potential_energy(self, q):
        """V with dV/dq = g of the underlying physical arm (17.65 = (m1 lc1 + m2 l1) g, 5.89 = m2 lc2 g).

        Matches the printed G only up to its rounding.
        """
        return 17.65 * math.sin(q[0]) + 5.89 * math.sin(q[0] + q[1])
