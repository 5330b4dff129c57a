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
from vsc_ros.core.models.base import joint_columns, joint_stack, matrix_entries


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
        self._joint_gains = list(zip(self.c.tolist(), self.beta.tolist(), self.boundary_layer.tolist()))
        self.reset()

    def reset(self) -> None:
        self.velocity.reset()
        self._previous_table_torque = None

    def update(self, q, q_dot_measured, q_ref, q_ref_dot, q_ref_ddot, elapsed=None) -> ControlStep:
        """One sample; ``elapsed`` is the time since the previous one when it is not one period.

        Written per joint on :func:`~vsc_ros.core.models.base.joint_columns` (Python floats for one state,
        (B,) columns for a batch): the same operations either way, so a batch row equals the single run bit
        for bit, and one state costs no numpy call per term (the realtime loop runs this every period).
        """
        q_dot = self.velocity(q, q_dot_measured, elapsed)
        table_torque, table_inertia = self.tables.lookup(q, self.interpolation)
        previous, self._previous_table_torque = self._previous_table_torque, table_torque
        before = joint_columns(previous) if self.averaging and previous is not None else None
        position, velocity = joint_columns(q), joint_columns(q_dot)
        reference, reference_rate, reference_acceleration = (joint_columns(q_ref), joint_columns(q_ref_dot),
                                                              joint_columns(q_ref_ddot))
        torque = joint_columns(table_torque)
        inertia = matrix_entries(table_inertia)
        error, error_rate, sliding_surface, switching, averaged_torque, correction = [], [], [], [], [], []
        for i, (c, beta, phi) in enumerate(self._joint_gains):
            e = position[i] - reference[i]
            e_dot = velocity[i] - reference_rate[i]
            sigma = c * e + e_dot                                               # (21)
            sat = saturation(sigma, phi)
            error.append(e)
            error_rate.append(e_dot)
            sliding_surface.append(sigma)
            switching.append(sat)
            averaged_torque.append(torque[i] if before is None else 0.5 * (torque[i] + before[i]))   # (22)
            correction.append(c * reference_rate[i] + reference_acceleration[i] - beta * sat)
        effort = []
        for i, row in enumerate(inertia):
            weighted = row[0] * correction[0]
            for j in range(1, len(row)):
                weighted = weighted + row[j] * correction[j]
            effort.append(averaged_torque[i] + weighted)                      # (23)
        return ControlStep(joint_stack(effort), {
            "sliding_surface": joint_stack(sliding_surface),
            "error": joint_stack(error),
            "error_rate": joint_stack(error_rate),
            "table_torque": joint_stack(averaged_torque),
            "switching": joint_stack(switching),
        })
