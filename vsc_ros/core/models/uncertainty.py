"""Plant uncertainty: per-link scale factors, joint friction and a payload, for the plant only.

The controller keeps its nominal model; this layer changes only the simulated plant. For link i,
with mass m, centre of mass c (in the link's own frame) and inertia I_c about the centre of mass:

    m' = s_m m,   c' = s_c c,   I_c' = s_m s_k I_c        (k^2 = I_c / m, scaled by s_k)
    armature' = s_a armature                              (reflected motor inertia)

plus a payload on the last link, a rigid body of mass m_p at p (last link's frame) with principal moments
I_p (about its centre, along the link frame's axes; 0: a point mass), and joint friction opposing the motion,

    tau_f = b q_dot + f_c sgn(q_dot)                      (viscous b, Coulomb f_c)

so the plant is M'(q) q_ddot + h'(q, q_dot) + g'(q) + tau_f = tau, applied on top of ``plant.load``.
For the PUMA 560 read with k^2 about the centre of mass (``puma560.inertia_reference: com``) that is
exactly scaling m_i, c_i and k_i^2 of paper 003 Table 1, and ``plant.load: paper`` is the point
m3 x 3, k3^2 x 6 (:data:`PAPER_LOAD_POINT`, tested). With the default reading (k^2 about the link
frame) the scales act on the inertia about the centre of mass, not on Table 1's k^2.

The printed two-link Appendix cannot be scaled per link (its coefficients are rounded products of
the link parameters), so a two-link plant with any uncertainty is :class:`TwoLinkArm`, the physical
arm the Appendix rounds (urdf/two_link.urdf); with none it stays the printed arm.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import pinocchio as pin

from vsc_ros.core.models.base import ArmModel
from vsc_ros.core.models.pinocchio_arm import PinocchioArm
from vsc_ros.core.models.two_link import PHYSICAL_GRAVITY, PHYSICAL_L1, PHYSICAL_LINKS, TwoLinkArm, TwoLinkPaperArm

#: per-link / per-joint fields (one value per joint) and the payload's
PER_JOINT = ("mass_scale", "gyration_scale", "com_scale", "armature_scale", "viscous_friction",
             "coulomb_friction")


@dataclass(frozen=True)
class PlantUncertainty:
    """One point of the plant's uncertainty space (defaults: the nominal plant)."""

    mass_scale: tuple = ()          # per link, > 0; () = 1 for every link
    gyration_scale: tuple = ()      # per link, > 0
    com_scale: tuple = ()           # per link
    armature_scale: tuple = ()      # per joint, >= 0
    viscous_friction: tuple = ()    # N m s/rad per joint, >= 0; () = 0
    coulomb_friction: tuple = ()    # N m per joint, >= 0
    payload_mass: float = 0.0       # kg, a point mass on the last link
    payload_position: tuple = (0.0, 0.0, 0.0)  # m, in the last link's frame
    payload_inertia: tuple = (0.0, 0.0, 0.0)   # kg m^2, principal moments about its centre (link-frame axes)

    def vector(self, name: str, n: int) -> np.ndarray:
        """Field ``name`` as n values (a single value is used for every joint)."""
        value = np.asarray(getattr(self, name), dtype=float).reshape(-1)
        if value.size == 0:
            value = np.full(n, 0.0 if name.endswith("friction") else 1.0)
        elif value.size == 1:
            value = np.full(n, value[0])
        if value.shape != (n,):
            raise ValueError(f"{name} needs {n} values (one per joint), got {value.size}")
        return value

    def check(self, n: int) -> None:
        """Refuse non-physical values, saying which and why."""
        rules = {"mass_scale": (lambda v: v > 0, "> 0 (a mass must be positive)"),
                 "gyration_scale": (lambda v: v > 0, "> 0 (k^2 <= 0 is a non-positive-definite inertia)"),
                 "com_scale": (np.isfinite, "finite"),
                 "armature_scale": (lambda v: v >= 0, ">= 0 (a motor inertia cannot be negative)"),
                 "viscous_friction": (lambda v: v >= 0, ">= 0 (friction opposes the motion)"),
                 "coulomb_friction": (lambda v: v >= 0, ">= 0 (friction opposes the motion)")}
        for name, (ok, rule) in rules.items():
            value = self.vector(name, n)
            bad = ~(np.isfinite(value) & ok(value))
            if np.any(bad):
                link = int(np.argmax(bad)) + 1
                raise ValueError(f"plant.{name}[{link}] = {value[link - 1]:g} is not physical: it must be {rule}")
        if not (np.isfinite(self.payload_mass) and self.payload_mass >= 0):
            raise ValueError(f"plant.payload_mass = {self.payload_mass:g} is not physical: it must be >= 0")
        if np.shape(self.payload_position) != (3,) or not np.all(np.isfinite(self.payload_position)):
            raise ValueError(f"plant.payload_position needs 3 finite values (x y z, m), got {self.payload_position}")
        self._check_payload_inertia()

    def _check_payload_inertia(self) -> None:
        """A rigid payload: 3 moments >= 0 obeying the triangle inequality, and a mass if it has inertia."""
        moments = np.asarray(self.payload_inertia, dtype=float).reshape(-1)
        if moments.shape != (3,) or not np.all(np.isfinite(moments)) or np.any(moments < 0):
            raise ValueError(f"plant.payload_inertia needs 3 finite moments >= 0 (kg m^2), got {self.payload_inertia}")
        a, b, c = np.sort(moments)
        if a + b < c * (1 - 1e-12):
            raise ValueError(f"plant.payload_inertia {list(moments)} is no rigid body: the two smaller moments must "
                             "add up to at least the largest (A + B >= C)")
        if np.any(moments > 0) and not self.payload_mass > 0:
            raise ValueError("plant.payload_inertia needs plant.payload_mass > 0 (a body with inertia has mass)")

    def is_nominal(self, n: int) -> bool:
        return (all(np.all(self.vector(name, n) == (0.0 if name.endswith("friction") else 1.0))
                    for name in PER_JOINT) and self.payload_mass == 0.0)

    @property
    def has_friction(self) -> bool:
        return any(np.any(np.asarray(getattr(self, name)) != 0) for name in ("viscous_friction", "coulomb_friction"))


#: paper 003's load case as a point of the space: m3 = 5.01 x 3 = 15.03 kg, k3^2 x 6
PAPER_LOAD_POINT = PlantUncertainty(mass_scale=(1.0, 1.0, 3.0), gyration_scale=(1.0, 1.0, 6.0))

FIELD_NAMES = tuple(f.name for f in fields(PlantUncertainty))


def scale_inertia(inertia: pin.Inertia, mass_scale: float, com_scale: float, gyration_scale: float) -> pin.Inertia:
    """m' = s_m m, c' = s_c c, I_c' = s_m s_k I_c, all in the frame ``inertia`` is expressed in."""
    return pin.Inertia(mass_scale * inertia.mass, com_scale * inertia.lever,
                       (mass_scale * gyration_scale) * inertia.inertia)


def _scaled_links(links, uncertainty: PlantUncertainty):
    """Scaled link inertias (each in its own link frame), the payload added to the last one."""
    n = len(links)
    mass, com, gyration = (uncertainty.vector(name, n) for name in ("mass_scale", "com_scale", "gyration_scale"))
    scaled = [scale_inertia(link, mass[i], com[i], gyration[i]) for i, link in enumerate(links)]
    if uncertainty.payload_mass > 0:
        scaled[-1] = scaled[-1] + pin.Inertia(float(uncertainty.payload_mass),
                                              np.asarray(uncertainty.payload_position, dtype=float),
                                              np.diag(np.asarray(uncertainty.payload_inertia, dtype=float)))
    return scaled


def _link_frames(model: pin.Model) -> list[pin.SE3]:
    """Per joint, the placement of its body's own frame (the link frame) in the joint frame."""
    frames = []
    for joint in range(1, model.njoints):
        bodies = [f.placement for f in model.frames if f.type == pin.FrameType.BODY and f.parentJoint == joint]
        frames.append(bodies[0] if bodies else pin.SE3.Identity())
    return frames


def uncertain_pinocchio_arm(arm: PinocchioArm, uncertainty: PlantUncertainty) -> PinocchioArm:
    """A new :class:`PinocchioArm` with the uncertainty applied to a copy of ``arm``'s model."""
    n = arm.n_joints
    uncertainty.check(n)
    model = pin.Model(arm.model)
    frames = _link_frames(model)
    links = [frame.actInv(model.inertias[j + 1]) for j, frame in enumerate(frames)]
    for j, (frame, link) in enumerate(zip(frames, _scaled_links(links, uncertainty))):
        model.inertias[j + 1] = frame.act(link)
    model.armature = np.asarray(model.armature, dtype=float) * uncertainty.vector("armature_scale", n)
    return PinocchioArm(model, arm.joint_names, effort_limits=arm.effort_limits,
                        configuration_joints=arm.configuration_joints)


def _two_link_parameters(uncertainty: PlantUncertainty):
    """(mass, com_x, com_y, inertia_zz) per link of the physical two-link arm with the (checked) uncertainty."""
    if np.any(uncertainty.vector("armature_scale", 2) != 1.0):
        raise ValueError("plant.armature_scale: paper 000's two-link arm has no motor inertia to scale")
    if np.any(np.asarray(uncertainty.payload_inertia) != 0):
        raise ValueError("plant.payload_inertia: the closed-form two-link arm takes a point payload only; "
                         "use arm two_link_urdf for a payload body")
    nominal = [pin.Inertia(m, np.array(c), np.diag([0.0, 0.0, izz])) for m, c, izz in PHYSICAL_LINKS]
    links = _scaled_links(nominal, uncertainty)
    return ([y.mass for y in links], [y.lever[0] for y in links], [y.lever[1] for y in links],
            [y.inertia[2, 2] for y in links])


class JointFriction(ArmModel):
    """``arm`` with joint friction tau_f = b q_dot + f_c sgn(q_dot) opposing the motion (plant side)."""

    def __init__(self, arm: ArmModel, viscous, coulomb):
        self.arm = arm
        self.joint_names = arm.joint_names
        self.effort_limits = arm.effort_limits
        self.configuration_joints = arm.configuration_joints
        self.viscous = np.asarray(viscous, dtype=float)
        self.coulomb = np.asarray(coulomb, dtype=float)
        self.batch_shape = np.broadcast_shapes(arm.batch_shape, self.viscous.shape[:-1], self.coulomb.shape[:-1])

    def friction(self, q_dot):
        return self.viscous * q_dot + self.coulomb * np.sign(q_dot)

    def mass_matrix(self, q):
        return self.arm.mass_matrix(q)

    def gravity(self, q):
        return self.arm.gravity(q)

    def bias(self, q, q_dot):
        return self.arm.bias(q, q_dot) + self.friction(q_dot)

    def forward_dynamics(self, q, q_dot, tau):
        return self.arm.forward_dynamics(q, q_dot, tau - self.friction(q_dot))


def balanced_inertia(inertia: pin.Inertia) -> pin.Inertia:
    """``inertia`` with principal central moments A <= B <= C raised to obey A + B >= C, or itself when it does.

    MuJoCo's ``balanceinertia`` rule: when A + B < C, A and B are both raised by (C - A - B) / 2 + 1e-9 C
    (same principal axes, mass and centre of mass; the 1e-9 C margin keeps A + B >= C through MuJoCo's own
    eigendecomposition and through the uncertainty layer's scaling). A rigid body has A + B >= C; Corke's PUMA 560 link
    3 (0.066 + 0.0125 < 0.086 kg m^2) and link 1 (0 + 0 < 0.35) do not.
    """
    moments, axes = np.linalg.eigh(np.array(inertia.inertia))
    deficit = moments[2] - moments[0] - moments[1]
    if deficit <= 0:
        return inertia
    moments[:2] += 0.5 * deficit + 1e-9 * moments[2]
    return pin.Inertia(inertia.mass, np.array(inertia.lever), axes @ np.diag(moments) @ axes.T)


def balanced_plant(arm: PinocchioArm) -> PinocchioArm:
    """``arm`` with every link's inertia :func:`balanced_inertia` (``plant.balance_inertia``, plant only)."""
    model = pin.Model(arm.model)
    for j in range(1, model.njoints):
        model.inertias[j] = balanced_inertia(model.inertias[j])
    return PinocchioArm(model, arm.joint_names, effort_limits=arm.effort_limits,
                        configuration_joints=arm.configuration_joints)


def uncertain_plant(nominal: ArmModel, uncertainties) -> ArmModel:
    """The plant for one uncertainty point, or a batch (``batch_shape`` (B,)) for a list of B points.

    ``nominal`` is the nominal plant (:class:`TwoLinkPaperArm` or a :class:`PinocchioArm`). Returns
    ``nominal`` itself when every point is nominal. Raises ``ValueError`` for non-physical values.
    """
    batch = isinstance(uncertainties, (list, tuple))
    points = list(uncertainties) if batch else [uncertainties]
    n = nominal.n_joints
    for point in points:
        point.check(n)
    if all(point.is_nominal(n) for point in points):
        return nominal
    if isinstance(nominal, TwoLinkPaperArm):
        if nominal.coriolis_sign != "paper":
            raise ValueError("plant.coriolis_sign: flipped exists for the printed Appendix only; the uncertain "
                             "two-link plant is the physical arm")
        columns = [np.array(v) for v in zip(*(_two_link_parameters(p) for p in points))]  # each (B, 2)
        arm = TwoLinkArm(*(c if batch else c[0] for c in columns), l1=PHYSICAL_L1, gravity=PHYSICAL_GRAVITY,
                         effort_limits=nominal.effort_limits)
    elif isinstance(nominal, PinocchioArm):
        arms = [uncertain_pinocchio_arm(nominal, p) for p in points]
        arm = PinocchioArm.stack(arms) if batch else arms[0]
    else:
        raise ValueError(f"plant uncertainty is not defined for {type(nominal).__name__}")
    if any(p.has_friction for p in points):
        viscous = np.array([p.vector("viscous_friction", n) for p in points])
        coulomb = np.array([p.vector("coulomb_friction", n) for p in points])
        arm = JointFriction(arm, viscous if batch else viscous[0], coulomb if batch else coulomb[0])
    return arm
