"""Serial revolute chains given by standard Denavit-Hartenberg rows: the Pinocchio model and its URDF.

Standard (distal) DH: link i's frame {i} sits at the distal end of link i,

    0T_i = prod_k  Rz(theta_k) Tz(d_k) Tx(a_k) Rx(alpha_k),     theta_k = q_k.

Joint i rotates about z_{i-1}. In the Pinocchio model joint i's frame is {i-1} turned by q_i about
z_{i-1}; link i's body frame {i} sits at the constant placement Tz(d_i) Tx(a_i) Rx(alpha_i) in it.
Each link's inertia is a ``pin.Inertia`` expressed in its DH frame {i}. Base frame {0}: z up, gravity
(0, 0, -g). Reflected motor inertia is joint armature: it adds diag(I_a) to M(q) and nothing else.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import pinocchio as pin

from vsc_ros.core.models.pinocchio_arm import ARMATURE_TAG

#: placeholder position limits written to URDF files (the dynamics ignore them)
_POSITION_LIMIT = 2.0 * math.pi


def dh_transform(alpha: float, a: float, d: float) -> pin.SE3:
    """Constant part Tz(d) Tx(a) Rx(alpha) of a standard DH link transform."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    R = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    return pin.SE3(R, np.array([a, 0.0, d]))


def build_dh_model(name: str, dh: Sequence[tuple[float, float, float]], inertias: Sequence[pin.Inertia],
                   joint_names: Sequence[str], link_names: Sequence[str],
                   armature: Sequence[float] | None, gravity: float) -> pin.Model:
    """A ``pin.Model`` of revolute joints from DH rows (alpha, a, d) and link inertias in the DH frames."""
    model = pin.Model()
    model.name = name
    parent = 0
    placement = pin.SE3.Identity()  # joint 1 at the base origin, axis z_0
    for i, ((alpha, a, d), inertia) in enumerate(zip(dh, inertias)):
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, joint_names[i])
        X = dh_transform(alpha, a, d)  # link frame {i} in joint i's frame
        model.appendBodyToJoint(jid, X.act(inertia), pin.SE3.Identity())
        model.addBodyFrame(link_names[i], jid, X, model.addJointFrame(jid))
        parent, placement = jid, X
    n = len(dh)
    model.effortLimit = np.full(n, np.inf)
    model.armature = np.zeros(n) if armature is None else np.asarray(armature, dtype=float).reshape(n)
    model.gravity = pin.Motion(np.array([0.0, 0.0, -float(gravity)]), np.zeros(3))
    return model


def _fmt(x: float) -> str:
    """15 significant digits (error < 1e-15 relative); round-off below 1e-12 (-0.0, 1e-16 products) is 0."""
    x = float(x)
    return "0" if abs(x) < 1e-12 else f"{x:.15g}"


#: display sizes (m) of the ``<visual>`` geometry: link radius, base pedestal height
_LINK_RADIUS = 0.05
_PEDESTAL = 0.6
_LINK_MATERIAL = ("link", "0.85 0.55 0.15 1")
_JOINT_MATERIAL = ("joint", "0.3 0.3 0.35 1")


def _visual(shape: str, size: str, xyz, rpy, material: str) -> list[str]:
    origin = f'xyz="{" ".join(_fmt(v) for v in xyz)}" rpy="{" ".join(_fmt(v) for v in rpy)}"'
    return ["    <visual>", f"      <origin {origin}/>",
            f"      <geometry><{shape} {size}/></geometry>", f'      <material name="{material}"/>', "    </visual>"]


def _link_visuals(X: pin.SE3, forearm: float) -> list[str]:
    """A link from its joint (frame origin, axis z) to the next: d along z, then a along x (``X`` = Tz(d) Tx(a)
    Rx(alpha)); ``forearm`` > 0: a cylinder of that length along the next frame's z."""
    r = _LINK_RADIUS
    d, a = float(X.translation[2]), float(X.translation[0])
    lines = _visual("cylinder", f'radius="{_fmt(1.4 * r)}" length="{_fmt(3 * r)}"', (0, 0, 0), (0, 0, 0),
                    _JOINT_MATERIAL[0])
    if abs(d) > 1e-9:
        lines += _visual("cylinder", f'radius="{_fmt(r)}" length="{_fmt(abs(d))}"', (0, 0, d / 2), (0, 0, 0),
                         _LINK_MATERIAL[0])
    if abs(a) > 1e-9:
        lines += _visual("cylinder", f'radius="{_fmt(r)}" length="{_fmt(abs(a))}"', (a / 2, 0, d),
                         (0, math.pi / 2, 0), _LINK_MATERIAL[0])
    if forearm > 0:
        centre = X.translation + X.rotation[:, 2] * forearm / 2
        lines += _visual("cylinder", f'radius="{_fmt(0.8 * r)}" length="{_fmt(forearm)}"', centre,
                         pin.rpy.matrixToRpy(X.rotation), _LINK_MATERIAL[0])
    return lines


def dh_urdf(name: str, dh: Sequence[tuple[float, float, float]], inertias: Sequence[pin.Inertia],
            joint_names: Sequence[str], link_names: Sequence[str], armature: Sequence[float] | None,
            comment: Sequence[str], forearm: float = 0.0) -> str:
    """The model of :func:`build_dh_model` as URDF text (``comment`` lines go in the header).

    Each DH link frame {i} becomes URDF link ``link_names[i]``; joint i (axis z of its frame) sits at
    the previous link's frame with ``origin`` = the previous row's Tz(d) Tx(a) Rx(alpha), so URDF link
    frame i equals Pinocchio joint i's frame and the link's inertial block is the DH-frame inertia
    moved by Tz(d_i) Tx(a_i) Rx(alpha_i). Armature goes in this project's ``<vsc_ros_armature>``
    extension (read by :meth:`PinocchioArm.from_urdf`, ignored by other URDF tools). Effort ``0``
    means "no limit" (:class:`PinocchioArm` maps 0 to inf); position limits are +-2 pi placeholders.

    ``<visual>`` only (no ``<collision>``: nothing here may change what a physics engine computes): a
    pedestal under the base, per link a housing about its joint axis and cylinders along the DH offsets d
    (along z) and a (along x) to the next joint, and ``forearm`` metres along the last frame's z (the
    PUMA's d4, a link this model does not have) so the arm looks like one in RViz or Foxglove.
    """
    lines = ['<?xml version="1.0"?>', "<!-- " + "\n     ".join(comment) + " -->",
             f'<robot name="{name}">',
             *(f'  <material name="{m}"><color rgba="{rgba}"/></material>' for m, rgba in (_LINK_MATERIAL,
                                                                                        _JOINT_MATERIAL)),
             '  <link name="base_link">',
             *_visual("cylinder", f'radius="{_fmt(2 * _LINK_RADIUS)}" length="{_fmt(_PEDESTAL)}"',
                      (0.0, 0.0, -_PEDESTAL / 2), (0.0, 0.0, 0.0), _JOINT_MATERIAL[0]),
             '  </link>']
    parent, placement = "base_link", pin.SE3.Identity()
    for i, ((alpha, a, d), body) in enumerate(zip(dh, inertias)):
        X = dh_transform(alpha, a, d)
        inertia = X.act(body)  # in the joint frame
        com = inertia.lever
        Ij = inertia.inertia  # about the CoM, joint-frame axes
        rpy = pin.rpy.matrixToRpy(placement.rotation)
        xyz = placement.translation
        lines += [
            f'  <joint name="{joint_names[i]}" type="revolute">',
            f'    <parent link="{parent}"/>',
            f'    <child link="{link_names[i]}"/>',
            f'    <origin xyz="{" ".join(_fmt(v) for v in xyz)}" rpy="{" ".join(_fmt(v) for v in rpy)}"/>',
            '    <axis xyz="0 0 1"/>',
            f'    <limit lower="{_fmt(-_POSITION_LIMIT)}" upper="{_fmt(_POSITION_LIMIT)}" effort="0" velocity="10"/>',
            "  </joint>",
            f'  <link name="{link_names[i]}">',
            "    <inertial>",
            f'      <origin xyz="{" ".join(_fmt(v) for v in com)}" rpy="0 0 0"/>',
            f'      <mass value="{_fmt(body.mass)}"/>',
            f'      <inertia ixx="{_fmt(Ij[0, 0])}" ixy="{_fmt(Ij[0, 1])}" ixz="{_fmt(Ij[0, 2])}" '
            f'iyy="{_fmt(Ij[1, 1])}" iyz="{_fmt(Ij[1, 2])}" izz="{_fmt(Ij[2, 2])}"/>',
            "    </inertial>",
            *_link_visuals(X, forearm if i == len(dh) - 1 else 0.0),
            "  </link>",
        ]
        parent, placement = link_names[i], X
    arm = (0.0,) * len(dh) if armature is None else tuple(armature)
    for joint, value in zip(joint_names, arm):
        lines.append(f'  <{ARMATURE_TAG} joint="{joint}" value="{_fmt(value)}"/>')
    lines.append("</robot>")
    return "\n".join(lines) + "\n"
