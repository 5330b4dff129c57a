"""Baselines for fair comparison with TVSC and IVSC.

* :class:`ModelSMC`: the full-model sliding-mode law TVSC approximates (paper 000 (9), (17)) with the
  same sigma, beta and Phi, but tau* and mu* computed from the model at the current state every step:

      tau = h(q, q_dot) + g(q) - M(q) C q_dot + M(q) (C q_d_dot + q_d_ddot - beta sat(sigma/Phi))

* :class:`ComputedTorque`: computed-torque PD, tau = M(q) (q_d_ddot - Kd e_dot - Kp e) + h + g.
"""
from __future__ import annotations

from vsc_ros.core.control.base import (SLIDING_MODE_PARAMETERS, SLIDING_MODE_SIGNALS, ControlStep, VelocityEstimate,
                                       per_joint, velocity_source_spec)
from vsc_ros.core.control.law import ControlLaw
from vsc_ros.core.control.switching import saturation
from vsc_ros.core.models.base import ArmModel, matvec
from vsc_ros.core.parameters import MAX_RATE, ParameterSpec


class _NominalModelLaw(ControlLaw):
    """What both baselines share: the nominal model, per-joint gains, the velocity estimate (their only memory)."""

    def __init__(self, model: ArmModel, control_period: float, velocity_source: str, **gains):
        n = model.n_joints
        self.model = model
        for name, value in gains.items():
            setattr(self, name, per_joint(value, n, name, positive=True))
        self.velocity = VelocityEstimate(velocity_source, control_period)
        self.reset()

    def reset(self) -> None:
        self.velocity.reset()

    def _errors(self, q, q_dot_measured, q_ref, q_ref_dot, elapsed):
        """(q_dot, e = q - q_d, e_dot = q_dot - q_d_dot) of one sample."""
        q_dot = self.velocity(q, q_dot_measured, elapsed)
        return q_dot, q - q_ref, q_dot - q_ref_dot


class ModelSMC(_NominalModelLaw):
    """Sliding-mode control with the exact equivalent control of the nominal model."""

    PARAMETERS = SLIDING_MODE_PARAMETERS
    REACHING_BAND = "sliding_mode.boundary_layer"
    SWITCHING_GAINS = ("sliding_mode.beta",)
    PAPER = "000"
    SIGNALS = {**SLIDING_MODE_SIGNALS,
               "table_torque": "model torque tau*: model torque (full-model SMC, in place of tau^) (N m)"}

    @classmethod
    def from_parameters(cls, params: dict, model, previous=None) -> "ModelSMC":
        value = cls.parameter
        return cls(model, c=value(params, "sliding_mode.c"), beta=value(params, "sliding_mode.beta"),
                   boundary_layer=value(params, "sliding_mode.boundary_layer"), control_period=params["control_period"],
                   velocity_source=value(params, "sliding_mode.velocity_source"))

    def __init__(self, model: ArmModel, c, beta=45.0, boundary_layer=0.05, control_period=1e-3,
                 velocity_source: str = "difference"):
        super().__init__(model, control_period, velocity_source, c=c, beta=beta, boundary_layer=boundary_layer)

    def equivalent_control_estimate(self, q, q_dot):
        """(tau*, mu*) of the nominal model at the states: the exact estimates TVSC's tables approximate."""
        inertia = self.model.mass_matrix(q)
        return self.model.bias(q, q_dot) - matvec(inertia, self.c * q_dot), inertia

    def update(self, q, q_dot_measured, q_ref, q_ref_dot, q_ref_ddot, elapsed=None) -> ControlStep:
        """One sample; ``elapsed`` is the time since the previous one when it is not one period."""
        q_dot, error, error_rate = self._errors(q, q_dot_measured, q_ref, q_ref_dot, elapsed)
        sliding_surface = self.c * error + error_rate                           # paper 000 (21)
        inertia = self.model.mass_matrix(q)
        model_torque = self.model.bias(q, q_dot) - matvec(inertia, self.c * q_dot)   # tau* of (9)
        switching = saturation(sliding_surface, self.boundary_layer)
        effort = model_torque + matvec(inertia, self.c * q_ref_dot + q_ref_ddot
                                              - self.beta * switching)             # (17) with mu* = M
        return ControlStep(effort, {
            "sliding_surface": sliding_surface,
            "error": error,
            "error_rate": error_rate,
            "table_torque": model_torque,
            "switching": switching,
        })


class ComputedTorque(_NominalModelLaw):
    """Computed-torque PD control around the nominal model (no sliding variable, no switching gain)."""

    PARAMETERS = (
        ParameterSpec("computed_torque.kp", "double_array", "proportional gain Kp", minimum=0.0,
                      maximum=MAX_RATE ** 2, exclusive_minimum=True, default=[400.0], unit="1/s^2"),
        ParameterSpec("computed_torque.kd", "double_array", "derivative gain Kd", minimum=0.0, maximum=MAX_RATE,
                      exclusive_minimum=True, default=[40.0], unit="1/s"),
        velocity_source_spec("computed_torque", "measured"),
    )
    SIGNALS = {"error": "e: q - q_d (rad)", "error_rate": "e_dot: q_dot - q_d_dot (rad/s)"}

    @classmethod
    def from_parameters(cls, params: dict, model, previous=None) -> "ComputedTorque":
        value = cls.parameter
        return cls(model, kp=value(params, "computed_torque.kp"), kd=value(params, "computed_torque.kd"),
                   control_period=params["control_period"],
                   velocity_source=value(params, "computed_torque.velocity_source"))

    def __init__(self, model: ArmModel, kp=400.0, kd=40.0, control_period=1e-3,
                 velocity_source: str = "measured"):
        super().__init__(model, control_period, velocity_source, kp=kp, kd=kd)

    def update(self, q, q_dot_measured, q_ref, q_ref_dot, q_ref_ddot, elapsed=None) -> ControlStep:
        """One sample; ``elapsed`` is the time since the previous one when it is not one period."""
        q_dot, error, error_rate = self._errors(q, q_dot_measured, q_ref, q_ref_dot, elapsed)
        acceleration = q_ref_ddot - self.kd * error_rate - self.kp * error
        effort = matvec(self.model.mass_matrix(q), acceleration) + self.model.bias(q, q_dot)
        return ControlStep(effort, {"error": error, "error_rate": error_rate})
