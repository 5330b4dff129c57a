"""TVSC: table look-up variable structure control (Huang & Chang, paper 000).

Per sample k, with e = q - q_d and the joint velocity from backward differences by default:

    sigma   = C e + e_dot                                         (4), (21)
    tau^(k) = 1/2 (tau~(k) + tau~(k-1))                           (22)  buffer averaging
    tau     = tau^ + mu^ (C q_d_dot + q_d_ddot - beta sat(sigma/Phi))   (23)

where tau~ and mu^ are picked from the tables of tau* and mu* (:mod:`vsc_ros.core.control.tables`).
Law (23) prints "alpha x_d double-dot"; with x = [q, q_dot] the derivation (17) needs
alpha x_d-dot = C q_d_dot + q_d_ddot, which is what is implemented.
"""
from __future__ import annotations

from vsc_ros.core.control.base import ControllerMemory, ControlStep, VelocityEstimate, per_joint
from vsc_ros.core.control.switching import saturation
from vsc_ros.core.control.tables import INTERPOLATIONS, TorqueTables
from vsc_ros.core.models.base import matvec


class TVSC(ControllerMemory):
    """Table look-up sliding-mode controller over prebuilt :class:`TorqueTables`."""

    MEMORY = ("_previous_table_torque",)

    def __init__(self, tables: TorqueTables, beta=45.0, boundary_layer=0.05, control_period=1e-3,
                 interpolation: str = "nearest", averaging: bool = True,
                 velocity_source: str = "difference"):
        n = len(tables.joint_names)
        self.tables = tables
        self.c = tables.c  # the sliding surface must use the c the tables were built with
        self.beta = per_joint(beta, n, "beta", positive=True)
        self.boundary_layer = per_joint(boundary_layer, n, "boundary_layer", positive=True)
        if interpolation not in INTERPOLATIONS:
            raise ValueError(f"interpolation must be one of {INTERPOLATIONS}, got {interpolation!r}")
        self.interpolation = interpolation
        self.averaging = bool(averaging)
        self.velocity = VelocityEstimate(velocity_source, control_period)
        self.reset()

    def reset(self) -> None:
        self.velocity.reset()
        self._previous_table_torque = None

    def update(self, q, q_dot_measured, q_ref, q_ref_dot, q_ref_ddot, elapsed=None) -> ControlStep:
        """One sample; ``elapsed`` is the time since the previous one when it is not one period."""
        q_dot = self.velocity(q, q_dot_measured, elapsed)
        error = q - q_ref
        error_rate = q_dot - q_ref_dot
        sliding_surface = self.c * error + error_rate                       # (21)
        table_torque, table_inertia = self.tables.lookup(q, self.interpolation)
        if self.averaging and self._previous_table_torque is not None:
            averaged_torque = 0.5 * (table_torque + self._previous_table_torque)  # (22)
        else:
            averaged_torque = table_torque
        self._previous_table_torque = table_torque
        switching = saturation(sliding_surface, self.boundary_layer)
        effort = averaged_torque + matvec(table_inertia,
            self.c * q_ref_dot + q_ref_ddot - self.beta * switching)        # (23)
        return ControlStep(effort, {
            "sliding_surface": sliding_surface,
            "error": error,
            "error_rate": error_rate,
            "table_torque": averaged_torque,
            "switching": switching,
        })
