"""Joints locked by name: a URDF arm with some joints held at fixed positions (Pinocchio's reduced model).

A gripper's fingers (the Panda's two prismatic ``panda_finger_joint*``) or any joint a user wants frozen are
removed from the model with ``pinocchio.buildReducedModel``: each locked joint becomes a fixed placement at
its locked position and its child body's inertia is merged into its parent, so M(q), h + g and the forward
dynamics of the remaining joints are those of the full arm with the locked joints held there (Featherstone,
*Rigid Body Dynamics Algorithms*, 2008, sec. 4.2: a fixed joint adds the child's spatial inertia to the
parent's). Joints that are not revolute are refused by :class:`~vsc_ros.core.models.pinocchio_arm.PinocchioArm`
only when they are not locked.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import pinocchio as pin

__all__ = ["locked_configuration", "reduce_model"]


def _positions(locked_joints: Sequence[str], locked_positions: Sequence[float] | None) -> list[float]:
    positions = [0.0] if locked_positions is None or len(locked_positions) == 0 else list(locked_positions)
    if len(positions) == 1:
        positions = positions * len(locked_joints)
    if len(positions) != len(locked_joints):
        raise ValueError(f"urdf.locked_positions needs {len(locked_joints)} values (one per locked joint) or one, "
                         f"has {len(positions)}")
    return [float(p) for p in positions]


def locked_configuration(model: pin.Model, locked_joints: Sequence[str],
                         locked_positions: Sequence[float] | None = None) -> tuple[list[int], np.ndarray]:
    """The joint ids of ``locked_joints`` and the full model's configuration that holds them at their positions.

    ``locked_positions``: one per locked joint, or one for all (default 0), in the joint's own unit (rad for a
    revolute joint, m for a prismatic one; a continuous joint takes its angle). ValueError naming the joint
    for an unknown or repeated name, or a position outside the joint's URDF limits.
    """
    names = [model.names[j] for j in range(1, model.njoints)]
    unknown = [name for name in locked_joints if name not in names]
    if unknown:
        raise ValueError(f"urdf.locked_joints: {', '.join(map(repr, unknown))} not a joint of model {model.name!r} "
                         f"(its joints: {', '.join(names)})")
    if len(set(locked_joints)) != len(locked_joints):
        raise ValueError(f"urdf.locked_joints names a joint twice: {list(locked_joints)}")
    q = pin.neutral(model)
    ids = []
    for name, position in zip(locked_joints, _positions(locked_joints, locked_positions)):
        j = model.getJointId(name)
        joint = model.joints[j]
        if joint.nq == 2 and joint.nv == 1:          # continuous (unbounded revolute): cos, sin
            q[joint.idx_q:joint.idx_q + 2] = (np.cos(position), np.sin(position))
        elif joint.nq == 1:
            lower, upper = model.lowerPositionLimit[joint.idx_q], model.upperPositionLimit[joint.idx_q]
            if lower < upper and not lower - 1e-12 <= position <= upper + 1e-12:
                raise ValueError(f"urdf.locked_positions: {name} at {position:g} is outside its limits "
                                 f"[{lower:g}, {upper:g}]")
            q[joint.idx_q] = position
        else:
            raise ValueError(f"urdf.locked_joints: {name} has {joint.nq} coordinates; only one-coordinate joints "
                             f"(and continuous ones) can be locked at a position")
        ids.append(j)
    return ids, q


def reduce_model(model: pin.Model, locked_joints: Sequence[str],
                 locked_positions: Sequence[float] | None = None) -> pin.Model:
    """``model`` with ``locked_joints`` held at ``locked_positions`` (Pinocchio's ``buildReducedModel``);
    ``model`` itself when nothing is locked. Limits, armature and names of the other joints are kept."""
    if not locked_joints:
        return model
    ids, q = locked_configuration(model, locked_joints, locked_positions)
    reduced = pin.buildReducedModel(model, ids, q)
    reduced.name = model.name
    return reduced
