"""MuJoCo as an independent plant engine, with the interface of :class:`vsc_ros.core.simulation.PlantIntegrator`.

The MuJoCo model is built with ``mjSpec`` from the plant's Pinocchio model (the arm's URDF as read by
Pinocchio, with the plant's uncertainty applied: :mod:`vsc_ros.core.models.uncertainty`); MuJoCo then
computes the dynamics with its own algorithms (CRB for M, RNE for the bias, its own RK4):

* one body per joint, at the joint's placement in its parent; one hinge about the joint's axis;
* inertias exactly as given (``explicitinertial``: mass, centre of mass, full inertia; none from geometry);
  there is no geometry at all, so no contact (and contacts are disabled as well);
* gravity the model's; motor inertia as joint ``armature``;
* viscous friction b as joint ``damping``, Coulomb friction f_c as ``frictionloss`` (MuJoCo's dry friction,
  a constraint: unlike the rk4 engine's f_c sgn(q_dot) it holds a joint at rest below f_c);
* joint limits (``joint_limits=True``) as MuJoCo limited joints with the model's position limits;
* effort limits as the actuators' control ranges (one motor per joint, gear 1); the effort is held over
  each control period (``ctrl`` set once) while ``substeps`` MuJoCo RK4 steps of Ts / substeps advance
  the state; the disturbance d(t) goes to ``qfrc_applied`` at the start of each substep (as the rk4 engine).

Regularisation (stated): a root body whose mass or inertia MuJoCo would refuse (Corke's PUMA link 1:
m = 0, I = diag(0, 0.35, 0)) and whose centre of mass lies on its hinge axis gets mass max(m, 1e-6 kg)
and I + k (E - a a^T), k = a^T I a, added about the two axes perpendicular to its hinge a. It turns only
about a fixed axis through a fixed point, so neither changes its dynamics (kinetic energy 1/2 q_dot^2
a^T I a, the mass never moves): exact. Any other body MuJoCo refuses is refused with MuJoCo's reason.

Batches: a (B, n) state is advanced row by row, row b with its own MjModel and MjData.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pinocchio as pin

from vsc_ros.core.models.base import ArmModel

#: mass given to a root body with none (kg); it sits on the fixed hinge axis and never moves
REGULARISED_MASS = 1e-6
#: MuJoCo's mjMAXVAL: a control, position, velocity or acceleration beyond it is "huge", and MuJoCo resets it
HUGE = 1e10
#: the warnings with which MuJoCo replaces a bad value (zero control, reset state) instead of failing
_BAD_VALUE_WARNINGS = tuple(int(w) for w in (mujoco.mjtWarning.mjWARN_BADCTRL, mujoco.mjtWarning.mjWARN_BADQACC,
                                             mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL))


class MujocoModelError(ValueError):
    """MuJoCo refused the arm (its compiler's reason, and what to do)."""


def _hinge_axis(model: pin.Model, j: int) -> np.ndarray:
    data = model.joints[j].createData()
    model.joints[j].calc(data, np.zeros(1), np.ones(1))
    return np.array(data.S).reshape(6)[3:]


def _physical(mass: float, inertia: np.ndarray) -> bool:
    moments = np.linalg.eigvalsh(inertia)
    return (mass > 1e-12 and moments[0] > 1e-12 and moments[0] + moments[1] >= moments[2] * (1 - 1e-9))


def _regularised(mass: float, com: np.ndarray, inertia: np.ndarray, axis: np.ndarray):
    """Root body: the exact regularisation of the module docstring, or the body unchanged when not exact."""
    off_axis = com - (com @ axis) * axis
    if _physical(mass, inertia) or np.linalg.norm(off_axis) > 1e-12:
        return mass, inertia
    k = float(axis @ inertia @ axis)
    return max(mass, REGULARISED_MASS), inertia + k * (np.eye(3) - np.outer(axis, axis))


def _empty_spec(name: str, timestep: float, gravity) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.modelname = name or "arm"
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    spec.option.gravity = np.array(gravity, dtype=float)
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.compiler.degree = False  # joint ranges in radians (MJCF's default is degrees)
    return spec


def _link_segment(model: pin.Model, j: int) -> np.ndarray:
    """End of body j's drawn segment in its frame: its (first) child joint's origin, else twice its centre of mass."""
    children = [c for c in range(j + 1, model.njoints) if model.parents[c] == j]
    return (np.array(model.jointPlacements[children[0]].translation) if children
            else 2.0 * np.array(model.inertias[j].lever))


def add_arm(spec: mujoco.MjSpec, model: pin.Model, damping, frictionloss, joint_limits: bool = False,
            prefix: str = "", rgba=None) -> None:
    """Bodies, hinges and motors of ``model`` under the world body of ``spec`` (see the module docstring).

    ``rgba``: also visual capsules along the links (no contact, no inertia), for MuJoCo's renderer.
    """
    bodies = {0: spec.worldbody}
    limited = mujoco.mjtLimited.mjLIMITED_TRUE if joint_limits else mujoco.mjtLimited.mjLIMITED_FALSE
    for j in range(1, model.njoints):
        placement, inertia = model.jointPlacements[j], model.inertias[j]
        axis = _hinge_axis(model, j)
        mass, rotational = float(inertia.mass), np.array(inertia.inertia)
        if model.parents[j] == 0:
            mass, rotational = _regularised(mass, np.array(inertia.lever), rotational, axis)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(placement.rotation).reshape(9))
        body = bodies[model.parents[j]].add_body(name=f"{prefix}{model.names[j]}_body", pos=placement.translation,
                                                 quat=quat, mass=mass, ipos=np.array(inertia.lever),
                                                 fullinertia=[rotational[0, 0], rotational[1, 1], rotational[2, 2],
                                                              rotational[0, 1], rotational[0, 2], rotational[1, 2]],
                                                 explicitinertial=True)
        i = model.joints[j].idx_v
        body.add_joint(name=f"{prefix}{model.names[j]}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=axis,
                       armature=float(model.armature[i]), damping=float(damping[i]),
                       frictionloss=float(frictionloss[i]), limited=limited,
                       range=[float(model.lowerPositionLimit[i]), float(model.upperPositionLimit[i])])
        spec.add_actuator(name=f"{prefix}{model.names[j]}_motor", target=f"{prefix}{model.names[j]}",
                          trntype=mujoco.mjtTrn.mjTRN_JOINT)
        end = _link_segment(model, j)
        if rgba is not None and np.linalg.norm(end) > 1e-6:
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=np.concatenate([np.zeros(3), end]),
                          size=[0.035, 0, 0], rgba=rgba, contype=0, conaffinity=0)
        bodies[j] = body


def _spec(model: pin.Model, timestep: float, damping, frictionloss, joint_limits: bool) -> mujoco.MjSpec:
    """An ``MjSpec`` of ``model`` (see the module docstring)."""
    spec = _empty_spec(model.name, timestep, model.gravity.linear)
    add_arm(spec, model, damping, frictionloss, joint_limits)
    return spec


#: the arm (blue) and the reference ghost (grey, translucent) of :func:`visual_model`
VISUAL_COPIES = (("", (0.12, 0.47, 0.71, 1.0)), ("ghost_", (0.6, 0.6, 0.6, 0.35)))


def visual_model(model: pin.Model, copies=VISUAL_COPIES) -> mujoco.MjModel:
    """``model`` once per copy (name prefix, colour) with capsules along the links, for MuJoCo's renderer; the
    state of copy i is qpos[i n:(i + 1) n]. A ground plane (drawn only) sits at the base. Only the kinematics
    matter, so every body gets 1 kg and 1e-3 kg m^2 (an arm MuJoCo refuses as bodies is still drawn)."""
    model = pin.Model(model)
    for j in range(1, model.njoints):
        model.inertias[j] = pin.Inertia(1.0, np.array(model.inertias[j].lever), 1e-3 * np.eye(3))
    spec = _empty_spec(model.name, 1e-3, model.gravity.linear)
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.1], rgba=[0.9, 0.9, 0.9, 1],
                            contype=0, conaffinity=0)
    spec.worldbody.add_light(pos=[0.0, -3.0, 3.0], dir=[0.0, 0.7, -0.7], diffuse=[0.8, 0.8, 0.8])
    spec.worldbody.add_light(pos=[0.0, 0.0, 4.0], dir=[0.0, 0.0, -1.0], diffuse=[0.5, 0.5, 0.5])
    zeros = np.zeros(model.nv)
    for prefix, rgba in copies:
        add_arm(spec, model, zeros, zeros, prefix=prefix, rgba=rgba)
    try:
        return spec.compile()
    except ValueError as error:
        reason = str(error).strip().replace("\n", " ")
        raise MujocoModelError(f"MuJoCo cannot draw arm {model.name!r}: {reason}") from None


def compile_arm(model: pin.Model, timestep: float, damping=None, frictionloss=None,
                joint_limits: bool = False) -> mujoco.MjModel:
    """The MuJoCo model of a Pinocchio arm model, or :class:`MujocoModelError` with MuJoCo's reason."""
    n = model.nv
    damping = np.zeros(n) if damping is None else np.broadcast_to(np.asarray(damping, dtype=float), (n,))
    frictionloss = (np.zeros(n) if frictionloss is None
                    else np.broadcast_to(np.asarray(frictionloss, dtype=float), (n,)))
    try:
        return _spec(model, timestep, damping, frictionloss, joint_limits).compile()
    except ValueError as error:
        reason = str(error).strip().replace("\n", " ")
        raise MujocoModelError(f"MuJoCo refuses arm {model.name!r}: {reason}. MuJoCo takes physical rigid bodies "
                               "only (positive inertia obeying the triangle inequality); for the PUMA 560 of "
                               "paper 003 use puma560.inertia_reference: com; where only A + B >= C fails "
                               "(Corke's PUMA 560), plant.balance_inertia: true; or plant.engine: rk4") from None


def _unwrap(plant: ArmModel):
    """(list of pin.Model, one per batch row or one for all, viscous, coulomb) of a plant from build_arm."""
    from vsc_ros.core.models.pinocchio_arm import PinocchioArm
    from vsc_ros.core.models.uncertainty import JointFriction

    viscous = coulomb = np.zeros(plant.n_joints)
    arm = plant
    if isinstance(plant, JointFriction):
        arm, viscous, coulomb = plant.arm, plant.viscous, plant.coulomb
    if not isinstance(arm, PinocchioArm):
        raise MujocoModelError(f"plant.engine mujoco needs an arm with a rigid-body model (two_link_urdf, puma560, "
                               f"puma560_armstrong, urdf); {type(arm).__name__} is a closed form (arm two_link: "
                               "the printed Appendix): use arm two_link_urdf, the physical arm it rounds")
    models = [m for m, _ in arm._pairs] if arm._pairs is not None else [arm.model]
    return models, np.asarray(viscous, dtype=float), np.asarray(coulomb, dtype=float)


class MujocoIntegrator:
    """The plant's side of the loop on MuJoCo, with :class:`~vsc_ros.core.simulation.PlantIntegrator`'s interface
    (made by :func:`vsc_ros.core.simulation.make_integrator`)."""

    engine = "mujoco"

    def __init__(self, state, joint_limits: bool = False):
        """``state``: a :class:`~vsc_ros.core.simulation.PlantIntegrator` of the plant, which keeps the state,
        the effort limits and the counters exactly as the rk4 engine does (its checks included); MuJoCo
        advances it."""
        self._state = state
        plant = state.plant
        self.plant, self.control_period, self.substeps = plant, state.control_period, state.substeps
        models, viscous, coulomb = _unwrap(plant)
        shape = self._state.q.shape
        rows = shape[0] if len(shape) == 2 else 1
        timestep = self.control_period / self.substeps
        compiled = [compile_arm(m, timestep, v, c, joint_limits) for m, v, c in
                    zip(models if len(models) == rows else models * rows,
                        np.broadcast_to(viscous, (rows, plant.n_joints)),
                        np.broadcast_to(coulomb, (rows, plant.n_joints)))]
        self.models = compiled
        # MuJoCo prints its warnings to stdout; they are counted per MjData and reported here as divergence
        mujoco.set_mju_user_warning(lambda text: None)
        self.datas = [mujoco.MjData(m) for m in compiled]
        for b, data in enumerate(self.datas):
            data.qpos[:] = self._state.q.reshape(rows, -1)[b]
            data.qvel[:] = self._state.q_dot.reshape(rows, -1)[b]
        self.set_effort_limits(self._state.effort_limits)

    # --- the PlantIntegrator interface ---------------------------------------------------------
    q = property(lambda self: self._state.q)
    q_dot = property(lambda self: self._state.q_dot)
    time = property(lambda self: self._state.time)
    step_index = property(lambda self: self._state.step_index)
    limited_count = property(lambda self: self._state.limited_count)
    diverged_at = property(lambda self: self._state.diverged_at)
    effort_limits = property(lambda self: self._state.effort_limits)

    @property
    def disturbance(self):
        return self._state.disturbance

    @disturbance.setter
    def disturbance(self, value) -> None:
        self._state.disturbance = value

    def set_effort_limits(self, limits) -> None:
        """As PlantIntegrator's, and the actuators' control ranges (an unlimited joint: no range)."""
        self._state.set_effort_limits(limits)
        rows = np.broadcast_to(self._state.effort_limits, (len(self.models), self.plant.n_joints))
        for model, row in zip(self.models, rows):
            model.actuator_ctrllimited[:] = np.isfinite(row)
            model.actuator_ctrlrange[:] = np.where(np.isfinite(row), row, 0.0)[:, None] * np.array([-1.0, 1.0])

    def clip(self, effort: np.ndarray) -> np.ndarray:
        return self._state.clip(effort)

    def _advance_row(self, b: int, effort, t0: float) -> bool:
        """Row b: ``substeps`` MuJoCo steps with ``effort`` held; False when its state stopped being finite."""
        model, data = self.models[b], self.datas[b]
        if not np.all(np.abs(effort) <= HUGE):  # NaN or huge: MuJoCo would zero it and go on
            return False
        data.ctrl[:] = effort
        dt = model.opt.timestep
        disturbance = self._state.disturbance
        bad = sum(data.warning[w].number for w in _BAD_VALUE_WARNINGS)
        for i in range(self.substeps):
            if disturbance is not None and disturbance.active:
                torque = disturbance(t0 + i * dt)
                data.qfrc_applied[:] = torque if torque.ndim == 1 else torque[b]
            mujoco.mj_step(model, data)
        return (sum(data.warning[w].number for w in _BAD_VALUE_WARNINGS) == bad
                and bool(np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))))

    def advance(self, applied_effort: np.ndarray) -> None:
        """Integrate one control period with ``applied_effort`` held (zero-order hold)."""
        state, t0 = self._state, self._state.time
        if state.diverged_at is None:
            if not self._advance_row(0, applied_effort, t0):
                raise FloatingPointError(f"plant state diverged at t = {t0:.4f} s (MuJoCo)")
            state.q, state.q_dot = self.datas[0].qpos.copy(), self.datas[0].qvel.copy()
        else:
            efforts = np.broadcast_to(applied_effort, state.q.shape)
            q, q_dot = state.q.copy(), state.q_dot.copy()
            for b, data in enumerate(self.datas):
                if not math.isnan(state.diverged_at[b]):
                    continue
                if self._advance_row(b, efforts[b], t0):
                    q[b], q_dot[b] = data.qpos, data.qvel
                else:  # frozen at its last finite state, as the rk4 engine does
                    state.diverged_at[b] = t0
            state.q, state.q_dot = q, q_dot
        state.step_index += 1

    def advance_braked(self) -> np.ndarray:
        """One period with the brakes engaged (see :meth:`PlantIntegrator.advance_braked`): the arm held at
        rest in MuJoCo's state too, so the first period after the release starts from it."""
        torque = self._state.advance_braked()
        for data in self.datas:
            data.qvel[:] = 0.0
            data.time += self.control_period
        return torque
