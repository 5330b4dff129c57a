"""IVSC: integral variable structure control (Chern & Wu 1992, paper 003).

Per sample, with the integral state z (z_dot = theta_d - theta, (2)) and gains C, K_I:

    sigma   = C (theta - K_I z) + theta_dot                                      (4b), (24)
    U_eq    = h0 + g0 + M0 (-C theta_dot + C K_I (theta_d - theta))              (6b), (22)
    dtau    = (Psi |theta - K_I z| + Phi |theta_dot| + phi) P(sigma)             (17), (22)
    U       = U_eq + M0 dtau                                                     (6a), (6c)

with P(sigma) = sigma / (|sigma| + delta1 + delta2 |theta - theta_d|) (18)-(19), or sign(sigma).
M0, h0 + g0 come from the controller's nominal model (paper (20): B0 theta_dot - W0 = h0 + g0).
Gains from desired poles lambda1, lambda2 (29): c = -(lambda1 + lambda2), k = -lambda1 lambda2 / (lambda1 + lambda2).

Paper 003 prints the law twice, and the two differ: (22) has B0 theta_dot (h0, the nominal
Coriolis/centrifugal torque) in U_eq, the control function written out in section 4 drops it. The
default follows (22), which is what the derivation (6b) gives; ``coriolis_term=False`` is the
section-4 variant, U_eq = g0 + M0 (...). Measured on ``ivsc_puma560`` (README "PUMA 560 inertia"):
without the term the largest deviation from the ideal response (14) grows from 0.0034 to 0.0095 rad
(link-frame reading, joint 1; centre-of-mass reading 0.0035 to 0.015 rad; ``puma560_armstrong``
0.0037 to 0.021 rad).

The paper leaves z(0) open. ``integral_start="plane"`` (default) starts z where sigma(0) = 0, so the
run has no reaching phase wherever it starts; from rest at theta = 0 that is z(0) = 0, paper 003's
case. ``"zero"`` always starts at 0 (see :func:`initial_integral_state`).
"""
from __future__ import annotations

import numpy as np

from vsc_ros.core.control.base import ControlStep, VelocityEstimate, per_joint, velocity_source_spec
from vsc_ros.core.control.law import ControlLaw
from vsc_ros.core.control.switching import continuous, sign
from vsc_ros.core.models.base import ArmModel, matvec
from vsc_ros.core.parameters import MAX_ACCELERATION, MAX_RATE, MAX_VELOCITY, ParameterSpec

SWITCHING_FUNCTIONS = ("continuous", "sign")
INTEGRAL_STARTS = ("zero", "plane")
GAINS_FROM = ("poles", "direct")

_DIRECT = (("ivsc.gains_from", ("direct",)),)
_POLES = (("ivsc.gains_from", ("poles",)),)
PARAMETERS = (
    ParameterSpec("ivsc.gains_from", "string", "poles: c, k from pole_real +/- j pole_imag (29); direct: ivsc.c, "
                  "ivsc.k", choices=GAINS_FROM, default="poles"),
    ParameterSpec("ivsc.pole_real", "double_array", "real part of the desired poles", minimum=-MAX_RATE,
                  maximum=0.0, default=[-20.0], unit="1/s", acts_when=_POLES),
    ParameterSpec("ivsc.pole_imag", "double_array", "imaginary part of the desired poles", minimum=0.0,
                  maximum=MAX_RATE, default=[15.0], unit="1/s", acts_when=_POLES),
    ParameterSpec("ivsc.c", "double_array", "switching-plane slope c_i when gains_from = direct", minimum=0.0,
                  maximum=MAX_RATE, exclusive_minimum=True, default=[40.0], unit="1/s", acts_when=_DIRECT),
    ParameterSpec("ivsc.k", "double_array", "integral gain k_i when gains_from = direct", minimum=0.0,
                  maximum=MAX_RATE, exclusive_minimum=True, default=[15.625], unit="1/s", acts_when=_DIRECT),
    ParameterSpec("ivsc.position_gain", "double_array", "Psi of (17), <= 0", minimum=-MAX_RATE ** 2, maximum=0.0,
                  default=[-500.0], unit="1/s^2"),
    ParameterSpec("ivsc.velocity_gain", "double_array", "Phi of (17), <= 0", minimum=-MAX_RATE, maximum=0.0,
                  default=[-10.0], unit="1/s"),
    ParameterSpec("ivsc.constant_gain", "double_array", "phi of (17), <= 0", minimum=-MAX_ACCELERATION,
                  maximum=0.0, default=[-1.0], unit="rad/s^2"),
    ParameterSpec("ivsc.delta_constant", "double_array", "delta_1 of (19)", minimum=0.0, maximum=MAX_VELOCITY,
                  exclusive_minimum=True, default=[0.1], unit="rad/s"),
    ParameterSpec("ivsc.delta_error_gain", "double_array", "delta_2 of (19)", minimum=0.0, maximum=MAX_RATE,
                  default=[10.0], unit="1/s"),
    ParameterSpec("ivsc.switching_function", "string", "P of (18) or sign of (17)", choices=SWITCHING_FUNCTIONS,
                  default="continuous"),
    ParameterSpec("ivsc.coriolis_term", "bool", "U_eq includes B^0 theta_dot (nominal Coriolis/centrifugal "
                  "torque) as (22) does; false: the law printed in paper 003 section 4, without it", default=True),
    ParameterSpec("ivsc.integral_start", "string", "z(0): plane = on sigma = 0 (no reaching phase; 0 from rest at "
                  "0), zero = 0", choices=INTEGRAL_STARTS, read_only=True, default="plane"),
    velocity_source_spec("ivsc", "measured"),
)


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


def ideal_step_response(t, c, k, initial, final, step_time: float = 0.0, position0=None,
                        integral0=None) -> np.ndarray:
    """theta(t) of the sliding-mode dynamics (13) for a step of theta_d at ``step_time``, (N, n) rad.

    In sliding mode theta_dot = -c (theta - k z), z_dot = theta_d - theta (12)-(13), i.e.
    theta/theta_d = c k / (s^2 + c s + c k) (14). The transfer function alone assumes a start at rest at
    the equilibrium of the initial reference; here the motion starts where the run starts:
    theta(0) = ``position0`` (default ``initial``) and z(0) = ``integral0`` (default 0, where
    :meth:`IVSC.reset` starts the integral), with theta_d = ``initial`` before ``step_time`` and
    ``final`` from then on. With theta(0) = 0, z(0) = 0 and initial = 0 this is the textbook step
    response 1 + (p2 e^(p1 t) - p1 e^(p2 t)) / (p1 - p2) of the roots p1, p2 of s^2 + c s + c k.
    (The reaching phase before sigma = 0, from the plant's initial velocity, is not part of it.)
    """
    t = np.asarray(t, dtype=float)
    c, k = np.asarray(c, dtype=float), np.asarray(k, dtype=float)
    initial, final = np.asarray(initial, dtype=float), np.asarray(final, dtype=float)
    position0 = initial if position0 is None else np.asarray(position0, dtype=float)
    integral0 = np.zeros(len(c)) if integral0 is None else np.asarray(integral0, dtype=float)
    response = np.empty((len(t), len(c)))
    before = t < step_time
    for j in range(len(c)):
        state0 = np.array([position0[j], integral0[j]])
        # theta_d = initial on [0, step_time), from theta(0), z(0)
        at_step = _sliding_mode_motion(np.array([step_time]), c[j], k[j], state0, initial[j])[0] \
            if step_time > 0 else state0
        response[before, j] = _sliding_mode_motion(np.maximum(t[before], 0.0), c[j], k[j], state0,
                                                   initial[j])[:, 0]
        response[~before, j] = _sliding_mode_motion(t[~before] - step_time, c[j], k[j], at_step,
                                                    final[j])[:, 0]
    return response


def _sliding_mode_motion(elapsed, c: float, k: float, state0, reference: float) -> np.ndarray:
    """[theta, z](elapsed) of (13) with a constant theta_d from ``state0``, (N, 2).

    x = x_eq + e^(A t) (x0 - x_eq), A = [[-c, c k], [-1, 0]], x_eq = [theta_d, theta_d / k]; for the roots
    p1 != p2 of s^2 + c s + c k, e^(A t) = (e^(p1 t) (A - p2 I) - e^(p2 t) (A - p1 I)) / (p1 - p2), for a
    double root p, e^(p t) (I + (A - p I) t).
    """
    A = np.array([[-c, c * k], [-1.0, 0.0]])
    offset = np.asarray(state0, dtype=float) - np.array([reference, reference / k])
    p1, p2 = np.roots([1.0, c, c * k]).astype(complex)
    tt = np.asarray(elapsed, dtype=float)[:, None, None]
    identity = np.eye(2)
    if abs(p1 - p2) < 1e-9 * max(1.0, abs(p1)):
        p = p1.real
        transition = np.exp(p * tt) * (identity + (A - p * identity) * tt)
    else:
        transition = ((np.exp(p1 * tt) * (A - p2 * identity) - np.exp(p2 * tt) * (A - p1 * identity))
                      / (p1 - p2)).real
    return np.array([reference, reference / k]) + transition @ offset


def initial_integral_state(position, velocity, c, k, integral_start: str = "plane") -> np.ndarray:
    """z(0) of the integral (2): 0, or with ``"plane"`` the value that puts the start on sigma = 0 (4b).

    sigma(0) = c (theta(0) - k z(0)) + theta_dot(0) = 0 gives z(0) = (theta(0) + theta_dot(0) / c) / k. From
    theta(0) = 0 at rest both are 0 (paper 003's case, no reaching phase). Elsewhere z(0) = 0 leaves
    sigma(0) = c theta(0): measured on ``ivsc_puma560`` at rest at a 30 deg reference, the arm then swings
    0.22 rad away before the integral brings it back; from the plane it stays put.
    """
    if integral_start not in INTEGRAL_STARTS:
        raise ValueError(f"integral_start must be one of {INTEGRAL_STARTS}, got {integral_start!r}")
    position = np.asarray(position, dtype=float)
    if integral_start == "zero":
        return np.zeros(position.shape)
    return (position + np.asarray(velocity, dtype=float) / c) / k


def gains_from_parameters(params: dict, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(c, k) per joint of a scenario: from the poles (29), or ``ivsc.c`` and ``ivsc.k`` directly."""
    value = IVSC.parameter
    if value(params, "ivsc.gains_from") == "direct":
        return value(params, "ivsc.c"), value(params, "ivsc.k")
    real = np.resize(np.asarray(value(params, "ivsc.pole_real"), dtype=float), n)
    imag = np.resize(np.asarray(value(params, "ivsc.pole_imag"), dtype=float), n)
    return gains_from_poles([(r + 1j * i, r - 1j * i) for r, i in zip(real, imag)])


class IVSC(ControlLaw):
    """Integral sliding-mode controller of paper 003 around a nominal :class:`ArmModel`."""

    MEMORY = ("integral_state", "_previous_error")
    PARAMETERS = PARAMETERS
    #: |sigma| <= delta_1 of P(sigma) (19) counts as reached
    REACHING_BAND = "ivsc.delta_constant"
    SWITCHING_GAINS = ("ivsc.position_gain", "ivsc.velocity_gain", "ivsc.constant_gain")
    PAPER = "003"
    SIGNALS = {"sliding_surface": "sigma: C (theta - K_I z) + theta_dot (4b) (rad/s)",
               "error": "e: theta - theta_d (rad)", "error_rate": "e_dot: theta_dot - theta_d_dot (rad/s)",
               "equivalent_control": "U_eq: the equivalent control of (22) (N m)",
               "switching_torque": "M0 dtau: the switching torque of (17), (22) (N m)",
               "integral_state": "z: the integral state, z_dot = theta_d - theta (2) (rad s)"}

    @classmethod
    def from_parameters(cls, params: dict, model, previous=None) -> "IVSC":
        value = cls.parameter
        c, k = gains_from_parameters(params, model.n_joints)
        return cls(model, c, k, position_gain=value(params, "ivsc.position_gain"),
                   velocity_gain=value(params, "ivsc.velocity_gain"),
                   constant_gain=value(params, "ivsc.constant_gain"),
                   delta_constant=value(params, "ivsc.delta_constant"),
                   delta_error_gain=value(params, "ivsc.delta_error_gain"),
                   switching_function=value(params, "ivsc.switching_function"),
                   coriolis_term=value(params, "ivsc.coriolis_term"),
                   integral_start=value(params, "ivsc.integral_start"),
                   control_period=params["control_period"], velocity_source=value(params, "ivsc.velocity_source"))

    def __init__(self, model: ArmModel, c, k, position_gain=-500.0, velocity_gain=-10.0,
                 constant_gain=-1.0, delta_constant=0.1, delta_error_gain=10.0,
                 switching_function: str = "continuous", control_period=1e-3,
                 velocity_source: str = "measured", coriolis_term: bool = True,
                 integral_start: str = "plane"):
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
        if not isinstance(coriolis_term, (bool, np.bool_)):
            raise ValueError(f"coriolis_term must be true or false, got {coriolis_term!r}")
        self.coriolis_term = bool(coriolis_term)
        if integral_start not in INTEGRAL_STARTS:
            raise ValueError(f"integral_start must be one of {INTEGRAL_STARTS}, got {integral_start!r}")
        self.integral_start = integral_start
        self.control_period = float(control_period)
        self.velocity = VelocityEstimate(velocity_source, control_period)
        self.reaching_band = self.delta_constant   # |sigma| <= delta_1 counts as reached (metrics)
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
        else:  # first sample: z(0)
            self.integral_state = initial_integral_state(q, q_dot, self.c, self.k, self.integral_start)
        position_error = q - q_ref
        plane_position = q - self.k * self.integral_state
        sliding_surface = self.c * plane_position + q_dot                          # (4b)
        inertia = self.model.mass_matrix(q)
        # (22): B0 theta_dot - W0 = h0 + g0; section 4's printed law keeps only -W0 = g0
        nominal_torque = self.model.bias(q, q_dot) if self.coriolis_term else self.model.gravity(q)
        equivalent_control = nominal_torque + matvec(inertia,
            -self.c * q_dot - self.c * self.k * position_error)                     # (22)
        if self.switching_function == "continuous":
            delta = self.delta_constant + self.delta_error_gain * np.abs(position_error)  # (19)
            switching = continuous(sliding_surface, delta)                          # (18)
        else:
            switching = sign(sliding_surface)                                       # (17)
        switching_torque = (self.position_gain * np.abs(plane_position)
                            + self.velocity_gain * np.abs(q_dot)
                            + self.constant_gain) * switching                       # (17), (22)
        effort = equivalent_control + matvec(inertia, switching_torque)            # (6a), (6c)
        self._previous_error = position_error
        return ControlStep(effort, {
            "sliding_surface": sliding_surface,
            "error": position_error,
            "error_rate": q_dot - q_ref_dot,
            "equivalent_control": equivalent_control,
            "switching_torque": matvec(inertia, switching_torque),
            "integral_state": self.integral_state.copy(),
        })
