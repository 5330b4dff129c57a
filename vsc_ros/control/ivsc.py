"""IVSC: integral variable structure control (Chern & Wu 1992, paper 003).

Per sample, with the integral state z (z_dot = theta_d - theta, (2)) and gains C, K_I:

    sigma   = C (theta - K_I z) + theta_dot                                      (4b), (24)
    U_eq    = h0 + g0 + M0 (-C theta_dot + C K_I (theta_d - theta))              (6b), (22)
    dtau    = (Psi |theta - K_I z| + Phi |theta_dot| + phi) P(sigma)             (17), (22)
    U       = U_eq + M0 dtau                                                     (6a), (6c)

with P(sigma) = sigma / (|sigma| + delta1 + delta2 |theta - theta_d|) (18)-(19), or sign(sigma).
M0, h0 + g0 come from the controller's nominal model (paper (20): B0 theta_dot - W0 = h0 + g0).
Gains from desired poles lambda1, lambda2 (29): c = -(lambda1 + lambda2), k = -lambda1 lambda2 / (lambda1 + lambda2).
"""
from __future__ import annotations

import numpy as np

from vsc_ros.models.base import ArmModel

from .base import ControlStep, VelocityEstimate, per_joint
from .switching import continuous, sign

SWITCHING_FUNCTIONS = ("continuous", "sign")


def gains_from_poles(poles) -> tuple[np.ndarray, np.ndarray]:
    """(c, k) per joint from a pair of desired closed-loop poles per joint, eqn (29).

    ``poles`` is a sequence of (lambda1, lambda2) pairs (complex pairs must be conjugate) or one pair
    for every joint. The sliding-mode dynamics are then theta/theta_d = c k / (s^2 + c s + c k) (14).
    """
    pairs = np.asarray(poles, dtype=complex).reshape(-1, 2)
    c = -(pairs[:, 0] + pairs[:, 1])                       # (29a)
    ck = pairs[:, 0] * pairs[:, 1]
    if np.any(np.abs(c.imag) > 1e-9) or np.any(np.abs(ck.imag) > 1e-9):
        raise ValueError(f"poles {poles} must be real or complex-conjugate pairs")
    c, ck = c.real, ck.real
    if np.any(c <= 0) or np.any(ck <= 0):
        raise ValueError(f"poles {poles} must lie in the open left half-plane")
    return c, ck / c                                         # (29b)


def ideal_step_response(t, c, k, initial, final, step_time: float = 0.0) -> np.ndarray:
    """theta(t) in sliding mode, theta/theta_d = c k / (s^2 + c s + c k) (14), for a step at ``step_time``.

    ``t`` is (N,), the gains and step ends per joint; returns (N, n) rad. With the roots p1, p2 of
    s^2 + c s + c k: y = 1 + (p2 e^(p1 t) - p1 e^(p2 t)) / (p1 - p2), or 1 - (1 - p t) e^(p t) for a double root.
    """
    t = np.asarray(t, dtype=float)
    c, k = np.asarray(c, dtype=float), np.asarray(k, dtype=float)
    initial, final = np.asarray(initial, dtype=float), np.asarray(final, dtype=float)
    elapsed = np.maximum(t - step_time, 0.0)
    response = np.empty((len(t), len(c)))
    for j in range(len(c)):
        p1, p2 = np.roots([1.0, c[j], c[j] * k[j]]).astype(complex)
        if abs(p1 - p2) < 1e-9 * max(1.0, abs(p1)):
            y = 1.0 - (1.0 - p1.real * elapsed) * np.exp(p1.real * elapsed)
        else:
            y = (1.0 + (p2 * np.exp(p1 * elapsed) - p1 * np.exp(p2 * elapsed)) / (p1 - p2)).real
        response[:, j] = initial[j] + (final[j] - initial[j]) * y
    return response


class IVSC:
    """Integral sliding-mode controller of paper 003 around a nominal :class:`ArmModel`."""

    def __init__(self, model: ArmModel, c, k, position_gain=-500.0, velocity_gain=-10.0,
                 constant_gain=-1.0, delta_constant=0.1, delta_error_gain=10.0,
                 switching_function: str = "continuous", control_period=1e-3,
                 velocity_source: str = "measured"):
        n = model.n_joints
        self.model = model
        self.c = per_joint(c, n, "c", positive=True)
        self.k = per_joint(k, n, "k", positive=True)
        # (23a)-(23c): the switching gains must be negative to drive sigma to zero
        self.position_gain = per_joint(position_gain, n, "position_gain")
        self.velocity_gain = per_joint(velocity_gain, n, "velocity_gain")
        self.constant_gain = per_joint(constant_gain, n, "constant_gain")
        for name in ("position_gain", "velocity_gain", "constant_gain"):
            if np.any(getattr(self, name) > 0):
                raise ValueError(f"{name} must be <= 0 (paper 003 (23)), got {getattr(self, name).tolist()}")
        self.delta_constant = per_joint(delta_constant, n, "delta_constant", positive=True)
        self.delta_error_gain = per_joint(delta_error_gain, n, "delta_error_gain")
        if np.any(self.delta_error_gain < 0):
            raise ValueError(f"delta_error_gain must be >= 0, got {self.delta_error_gain.tolist()}")
        if switching_function not in SWITCHING_FUNCTIONS:
            raise ValueError(f"switching_function must be one of {SWITCHING_FUNCTIONS}, "
                             f"got {switching_function!r}")
        self.switching_function = switching_function
        self.control_period = float(control_period)
        self.velocity = VelocityEstimate(velocity_source, control_period)
        self.boundary_layer = self.delta_constant  # width used for the reaching-time metric
        self.reset()

    def reset(self) -> None:
        self.velocity.reset()
        self.integral_state = np.zeros(self.model.n_joints)
        self._previous_error = None

    def update(self, q, q_dot_measured, q_ref, q_ref_dot, q_ref_ddot, elapsed=None) -> ControlStep:
        """One sample; ``elapsed`` is the time since the previous one when it is not one period."""
        q_dot = self.velocity(q, q_dot_measured, elapsed)
        if self._previous_error is not None:  # (2): z_dot = theta_d - theta, held since the last sample
            step = self.control_period if elapsed is None else elapsed
            self.integral_state = self.integral_state - step * self._previous_error
        position_error = q - q_ref
        plane_position = q - self.k * self.integral_state
        sliding_surface = self.c * plane_position + q_dot                          # (4b)
        inertia = self.model.mass_matrix(q)
        equivalent_control = self.model.bias(q, q_dot) + inertia @ (
            -self.c * q_dot - self.c * self.k * position_error)                     # (22)
        if self.switching_function == "continuous":
            delta = self.delta_constant + self.delta_error_gain * np.abs(position_error)  # (19)
            switching = continuous(sliding_surface, delta)                          # (18)
        else:
            switching = sign(sliding_surface)                                       # (17)
        switching_torque = (self.position_gain * np.abs(plane_position)
                            + self.velocity_gain * np.abs(q_dot)
                            + self.constant_gain) * switching                       # (17), (22)
        effort = equivalent_control + inertia @ switching_torque                    # (6a), (6c)
        self._previous_error = position_error
        return ControlStep(effort, {
            "sliding_surface": sliding_surface,
            "error": position_error,
            "error_rate": q_dot - q_ref_dot,
            "equivalent_control": equivalent_control,
            "switching_torque": inertia @ switching_torque,
            "integral_state": self.integral_state.copy(),
        })
