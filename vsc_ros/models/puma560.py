"""First three links of the PUMA 560, from paper 003 (Chern & Wu 1992), Appendix Table 1.

Kinematics: standard (distal) Denavit-Hartenberg, link i's frame {i} at the distal end of link i,

    0T_i = prod_k  Rz(theta_k) Tz(d_k) Tx(a_k) Rx(alpha_k),

    link | alpha     | a (m)    | d (m)  | theta
    1    | -90 deg   | 0        | 0      | q1
    2    |   0       | 0.4318   | 0      | q2
    3    | +90 deg   | -0.0191  | 0.1505 | q3

Base frame {0}: z up (joint-1 axis), gravity (0, 0, -9.81) m/s^2. Joint i rotates about z_{i-1}. In the
Pinocchio model joint i's frame is {i-1} turned by q_i about z_{i-1}; link i's body frame {i} sits at
the constant placement Tz(d_i) Tx(a_i) Rx(alpha_i) in it. q = 0 is the DH zero of this table (upper
arm horizontal along x_0, forearm offset per a3, d3). d4 = 0.4331 (wrist) is not part of the model.

Inertia: Table 1 gives, per link, the mass m_i, the centre of mass c_i in frame {i} and squared radii
of gyration (k_xx^2, k_yy^2, k_zz^2) in frame {i}; it does not say about which point. This module's
default (``inertia_reference="com"``) reads them as the principal inertia about the centre of mass,
I_c = m diag(k^2), axes parallel to frame {i}. The alternative ``"origin"`` reads them about the
frame-{i} origin, I_o = m diag(k^2), converted for Pinocchio's ``Inertia(m, c, I_c)`` by the parallel
axis theorem I_c = I_o - m (|c|^2 1 - c c^T). Measured here: with ``"origin"`` link 2's I_c is NOT
positive definite (eigenvalues about -0.84, 0.97, 2.21 kg m^2; its diagonal I_o cannot hold its
off-axis centre of mass x = -0.3289, z = 0.2038), so that reading describes no physical body; M(q) of
the three-joint chain is still positive definite and the model still integrates, which is why it is
kept as an option (a ``UserWarning`` is issued). Links 1 and 3 are valid either way, and link 3's
centre of mass is so close to the joint-3 axis that the joint-3 inertia hardly depends on the choice.

Reflected motor inertia I_a (Table 1, printed in "kg/m^2", meant kg m^2) is joint armature: it adds
diag(I_a) to M(q) and nothing to the Coriolis or gravity terms.

Load case (paper section 4): a load makes link 3's total mass m3 = 15.03 kg (3 x 5.01) and its squared
radii of gyration k3^2 = (0.0906, 0.093, 0.0126) m^2 (6 x Table 1's); the paper calls that "200 % in
mass and 500 % in gyration radius". Here ``load_mass_3`` replaces m3 and ``gyration_scale_3`` multiplies
link 3's k^2 values (squared radii); the centre of mass is kept. :data:`PAPER_LOAD` is that case.

Effort limits: the paper applies none, so the default is inf. Pass ``effort_limits`` for a saturated
plant (the often quoted PUMA 560 peak joint torques are not from this paper and not built in).

``configuration_joints = (1, 2)``: with joint 1 about the gravity axis, M, h and g do not depend on q1.
"""
from __future__ import annotations

import math
import warnings
from types import MappingProxyType
from typing import Sequence

import numpy as np
import pinocchio as pin

from .pinocchio_arm import ARMATURE_TAG, PinocchioArm

JOINT_NAMES = ("puma_joint1", "puma_joint2", "puma_joint3")
LINK_NAMES = ("puma_link1", "puma_link2", "puma_link3")
GRAVITY = 9.81

#: standard DH rows (alpha rad, a m, d m), theta = q_i
DH = (
    (-math.pi / 2, 0.0, 0.0),
    (0.0, 0.4318, 0.0),
    (math.pi / 2, -0.0191, 0.1505),
)
#: Table 1: masses (kg)
MASSES = (12.96, 22.37, 5.01)
#: Table 1: centres of mass in the link frames (m)
COMS = (
    (0.0000, 0.3088, 0.0389),
    (-0.3289, 0.0050, 0.2038),
    (0.0204, 0.0137, 0.0037),
)
#: Table 1: squared radii of gyration k_xx^2, k_yy^2, k_zz^2 (m^2)
GYRATION_SQ = (
    (0.1816, 0.0152, 0.1811),
    (0.0596, 0.1930, 0.1514),
    (0.0151, 0.0155, 0.0021),
)
#: Table 1: reflected motor inertia (kg m^2), used as joint armature
ARMATURE = (0.7766, 2.3616, 0.5827)

#: the paper's load case: m3 = 15.03 kg, k3^2 x 6 -> (0.0906, 0.093, 0.0126) m^2
PAPER_LOAD = MappingProxyType({"load_mass_3": 15.03, "gyration_scale_3": 6.0})

INERTIA_REFERENCES = ("com", "origin")

#: placeholder position limits written to the URDF (the dynamics ignore them; the paper gives none)
_POSITION_LIMIT = 2.0 * math.pi


def dh_transform(alpha: float, a: float, d: float) -> pin.SE3:
    """Constant part Tz(d) Tx(a) Rx(alpha) of a standard DH link transform."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    R = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    return pin.SE3(R, np.array([a, 0.0, d]))


def link_parameters(load_mass_3: float | None = None, gyration_scale_3: float = 1.0,
                    inertia_reference: str = "com"):
    """Per-link (mass, centre of mass c, inertia about the CoM I_c), all in the DH link frames.

    Warns (``UserWarning``) for each link whose I_c is not positive definite.
    """
    if inertia_reference not in INERTIA_REFERENCES:
        raise ValueError(f"inertia_reference must be one of {INERTIA_REFERENCES}, got {inertia_reference!r}")
    masses = list(MASSES)
    ksq = [np.array(k, dtype=float) for k in GYRATION_SQ]
    if load_mass_3 is not None:
        if not load_mass_3 > 0.0:
            raise ValueError(f"load_mass_3 must be positive, got {load_mass_3}")
        masses[2] = float(load_mass_3)
    if not gyration_scale_3 > 0.0:
        raise ValueError(f"gyration_scale_3 must be positive, got {gyration_scale_3}")
    ksq[2] = ksq[2] * float(gyration_scale_3)
    out = []
    for i, (m, c, k2) in enumerate(zip(masses, COMS, ksq)):
        c = np.array(c, dtype=float)
        I = m * np.diag(k2)
        if inertia_reference == "origin":
            I = I - m * (float(c @ c) * np.eye(3) - np.outer(c, c))
        lam = np.linalg.eigvalsh(I)
        if lam[0] <= 0.0:
            warnings.warn(f"PUMA 560 link {i + 1}: inertia about the centre of mass is not positive "
                          f"definite with inertia_reference={inertia_reference!r} (eigenvalues "
                          f"{np.round(lam, 4).tolist()} kg m^2): not a physical body", UserWarning,
                          stacklevel=3)
        out.append((m, c, I))
    return out


def build_puma560_model(load_mass_3: float | None = None, gyration_scale_3: float = 1.0,
                        inertia_reference: str = "com", armature: Sequence[float] | None = ARMATURE,
                        gravity: float = GRAVITY) -> pin.Model:
    """The ``pin.Model`` of the first three PUMA 560 links (see the module docstring)."""
    links = link_parameters(load_mass_3, gyration_scale_3, inertia_reference)
    model = pin.Model()
    model.name = "puma560_3link"
    parent = 0
    placement = pin.SE3.Identity()  # joint 1 at the base origin, axis z_0
    for i, ((alpha, a, d), (m, c, Ic)) in enumerate(zip(DH, links)):
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, JOINT_NAMES[i])
        X = dh_transform(alpha, a, d)  # link frame {i} in joint i's frame
        model.appendBodyToJoint(jid, X.act(pin.Inertia(m, c, Ic)), pin.SE3.Identity())
        model.addBodyFrame(LINK_NAMES[i], jid, X, model.addJointFrame(jid))
        parent, placement = jid, X
    model.effortLimit = np.full(model.nv, np.inf)
    model.armature = np.zeros(model.nv) if armature is None else np.asarray(armature, dtype=float).reshape(3)
    model.gravity = pin.Motion(np.array([0.0, 0.0, -float(gravity)]), np.zeros(3))
    return model


def make_puma560(load_mass_3: float | None = None, gyration_scale_3: float = 1.0, *,
                 load: str | None = None, inertia_reference: str = "com",
                 armature: Sequence[float] | None = ARMATURE, effort_limits=None) -> PinocchioArm:
    """A fresh :class:`PinocchioArm` of the three-link PUMA 560 (nominal unless a load is given).

    ``load="paper"`` is :data:`PAPER_LOAD` (m3 = 15.03 kg, k3^2 x 6) and cannot be combined with
    ``load_mass_3`` / ``gyration_scale_3``. Every call builds a new model: loading never mutates
    another instance. ``effort_limits`` default inf (the paper applies none).
    """
    if load is not None:
        if load != "paper":
            raise ValueError(f"unknown PUMA 560 load {load!r}; valid: 'paper' (or None)")
        if load_mass_3 is not None or gyration_scale_3 != 1.0:
            raise ValueError("load='paper' cannot be combined with load_mass_3 / gyration_scale_3")
        load_mass_3, gyration_scale_3 = PAPER_LOAD["load_mass_3"], PAPER_LOAD["gyration_scale_3"]
    model = build_puma560_model(load_mass_3, gyration_scale_3, inertia_reference, armature)
    return PinocchioArm(model, JOINT_NAMES,
                        effort_limits=np.full(3, np.inf) if effort_limits is None else effort_limits,
                        configuration_joints=(1, 2))


def _fmt(x: float) -> str:
    """15 significant digits (error < 1e-15 relative); round-off below 1e-12 (-0.0, 1e-16 products) is 0."""
    x = float(x)
    return "0" if abs(x) < 1e-12 else f"{x:.15g}"


def puma560_urdf(load_mass_3: float | None = None, gyration_scale_3: float = 1.0,
                 inertia_reference: str = "com", armature: Sequence[float] | None = ARMATURE) -> str:
    """The same model as URDF text.

    Each DH link frame {i} becomes URDF link ``puma_link<i>``; joint i (axis z of its frame) sits at the
    previous link's frame with ``origin`` = the previous row's Tz(d) Tx(a) Rx(alpha), so URDF link
    frame i equals Pinocchio joint i's frame and the link's inertial block is the DH-frame inertia
    moved by Tz(d_i) Tx(a_i) Rx(alpha_i). Armature goes in this project's ``<vsc_ros_armature>``
    extension (read by :meth:`PinocchioArm.from_urdf`, ignored by other URDF tools). Effort ``0``
    means "no limit" (the paper applies none; :class:`PinocchioArm` maps 0 to inf); position limits
    are +-2 pi placeholders.
    """
    links = link_parameters(load_mass_3, gyration_scale_3, inertia_reference)
    lines = [
        '<?xml version="1.0"?>',
        "<!-- Generated by vsc_ros.models.puma560.puma560_urdf(): do not edit by hand;",
        "     test/test_models.py checks it against the DH-built model. First three links of the",
        "     PUMA 560, paper 003 Table 1; standard DH, base z up; inertia_reference="
        f"{inertia_reference}, load_mass_3={load_mass_3}, gyration_scale_3={gyration_scale_3}.",
        "     effort=\"0\" means no limit; position limits are placeholders. -->",
        '<robot name="puma560_3link">',
        '  <link name="base_link"/>',
    ]
    parent, placement = "base_link", pin.SE3.Identity()
    for i, ((alpha, a, d), (m, c, Ic)) in enumerate(zip(DH, links)):
        X = dh_transform(alpha, a, d)
        inertia = X.act(pin.Inertia(m, c, Ic))  # in the joint frame
        com = inertia.lever
        Ij = inertia.inertia  # about the CoM, joint-frame axes
        rpy = pin.rpy.matrixToRpy(placement.rotation)
        xyz = placement.translation
        lines += [
            f'  <joint name="{JOINT_NAMES[i]}" type="revolute">',
            f'    <parent link="{parent}"/>',
            f'    <child link="{LINK_NAMES[i]}"/>',
            f'    <origin xyz="{" ".join(_fmt(v) for v in xyz)}" rpy="{" ".join(_fmt(v) for v in rpy)}"/>',
            '    <axis xyz="0 0 1"/>',
            f'    <limit lower="{_fmt(-_POSITION_LIMIT)}" upper="{_fmt(_POSITION_LIMIT)}" effort="0" velocity="10"/>',
            "  </joint>",
            f'  <link name="{LINK_NAMES[i]}">',
            "    <inertial>",
            f'      <origin xyz="{" ".join(_fmt(v) for v in com)}" rpy="0 0 0"/>',
            f'      <mass value="{_fmt(m)}"/>',
            f'      <inertia ixx="{_fmt(Ij[0, 0])}" ixy="{_fmt(Ij[0, 1])}" ixz="{_fmt(Ij[0, 2])}" '
            f'iyy="{_fmt(Ij[1, 1])}" iyz="{_fmt(Ij[1, 2])}" izz="{_fmt(Ij[2, 2])}"/>',
            "    </inertial>",
            "  </link>",
        ]
        parent, placement = LINK_NAMES[i], X
    arm = (0.0, 0.0, 0.0) if armature is None else tuple(armature)
    for name, value in zip(JOINT_NAMES, arm):
        lines.append(f'  <{ARMATURE_TAG} joint="{name}" value="{_fmt(value)}"/>')
    lines.append("</robot>")
    return "\n".join(lines) + "\n"
