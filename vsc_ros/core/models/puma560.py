"""First three links of the PUMA 560, from paper 003 (Chern & Wu 1992), Appendix Table 1.

Kinematics: standard (distal) Denavit-Hartenberg (:mod:`.dh_chain`),

    link | alpha     | a (m)    | d (m)  | theta
    1    | -90 deg   | 0        | 0      | q1
    2    |   0       | 0.4318   | 0      | q2
    3    | +90 deg   | -0.0191  | 0.1505 | q3

Base frame {0}: z up (joint-1 axis), gravity (0, 0, -9.81) m/s^2. q = 0 is the DH zero of this table
(upper arm horizontal along x_0, forearm up, offset per a3, d3). d4 = 0.4331 (wrist) is not part of the
model.

Inertia: Table 1 gives, per link, the mass m_i, the centre of mass c_i in frame {i} and squared radii
of gyration (k_xx^2, k_yy^2, k_zz^2) in frame {i}; it does not say about which point. Two readings,
``inertia_reference``:

- ``"link_frame"`` (default): moments about the origin of frame {i}, I_o = m diag(k^2), as a
  Lagrange-Euler derivation uses them. Paper 003 takes Table 1 from Tarn, Bejczy et al. (1985), a
  Lagrange-Euler model, whose links enter through the pseudo-inertia (Fu, Gonzalez & Lee, eqn 3.2-18)

      J_i = [[(-kxx^2 + kyy^2 + kzz^2)/2 m,  0,  0,  m x],
             [0,  (kxx^2 - kyy^2 + kzz^2)/2 m,  0,  m y],
             [0,  0,  (kxx^2 + kyy^2 - kzz^2)/2 m,  m z],
             [m x,  m y,  m z,  m]]                        (second moments about the frame origin)

  :func:`pseudo_inertia` builds exactly this and Pinocchio's ``Inertia.FromPseudoInertia`` turns it
  into the link's spatial inertia. This reading is NOT a physical rigid body for link 2: its inertia
  about the centre of mass has eigenvalues about -0.84, 0.97, 2.21 kg m^2 (J_2 is indefinite). The
  rigid-body part of M(q) is then indefinite over about 29 % of the (q2, q3) circle (smallest
  eigenvalue -0.41 kg m^2 at q2 = q3 = -90 deg); with Table 1's motor inertia added, M(q) is
  positive definite everywhere (smallest eigenvalue 0.65 kg m^2, nominal and loaded; measured on a
  5 deg grid, ``test_models.py``). :func:`make_puma560` checks this on a 10 deg grid and refuses a
  model whose M(q) is not positive definite (e.g. this reading without armature).
- ``"com"``: principal moments about the centre of mass, I_c = m diag(k^2), axes parallel to frame
  {i}. Physical for every link, but the radii are implausible for the body: link 2's k_yy = 0.44 m
  about its own centre would need a 1.5 m long bar, while the upper arm is 0.43 m between joints.

Why ``link_frame`` is the default (the question stays open; docs/results-paper003.md): it is the
form Table 1's data have in the paper's source, and it lands next to the consensus PUMA 560
(Armstrong, Khatib & Burdick 1986, :mod:`.puma560_armstrong`): M(0) diagonal 4.19 / 4.58 / 0.66
kg m^2 against 3.68 / 3.95 / 0.69, where ``com`` gives 7.56 / 7.00 / 0.66.

Reflected motor inertia I_a (Table 1, printed in "kg/m^2", meant kg m^2) is joint armature.

Load case (paper section 4): a load makes link 3's total mass m3 = 15.03 kg (3 x 5.01) and its squared
radii of gyration k3^2 = (0.0906, 0.093, 0.0126) m^2 (6 x Table 1's); the paper calls that "200 % in
mass and 500 % in gyration radius". Here ``load_mass_3`` replaces m3 and ``gyration_scale_3`` multiplies
link 3's k^2 values (squared radii, about the point the reading uses); the centre of mass is kept.
:data:`PAPER_LOAD` is that case.

Effort limits: the paper applies none, so the default is inf. Pass ``effort_limits`` for a saturated
plant (the often quoted PUMA 560 peak joint torques are not from this paper and not built in).

``configuration_joints = (1, 2)``: with joint 1 about the gravity axis, M, h and g do not depend on q1.
"""
from __future__ import annotations

import math
from types import MappingProxyType
from typing import Sequence

import numpy as np
import pinocchio as pin

from vsc_ros.core.models.dh_chain import build_dh_model, dh_urdf
from vsc_ros.core.models.pinocchio_arm import PinocchioArm

JOINT_NAMES = ("puma_joint1", "puma_joint2", "puma_joint3")
LINK_NAMES = ("puma_link1", "puma_link2", "puma_link3")
GRAVITY = 9.81

#: standard DH rows (alpha rad, a m, d m), theta = q_i
DH = (
    (-math.pi / 2, 0.0, 0.0),
    (0.0, 0.4318, 0.0),
    (math.pi / 2, -0.0191, 0.1505),
)
#: the forearm's length to the wrist (m, DH d4; drawn only: the model ends at link 3)
FOREARM = 0.4318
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

INERTIA_REFERENCES = ("link_frame", "com")
#: load variations of the plant (``plant.load``): none, or paper 003's load case (:data:`PAPER_LOAD`)
LOADS = ("none", "paper")
DEFAULT_INERTIA_REFERENCE = "link_frame"


def pseudo_inertia(mass: float, com, gyration_sq) -> np.ndarray:
    """Lagrange-Euler pseudo-inertia J = integral of [r; 1][r; 1]^T dm about the link-frame origin.

    From a mass, a centre of mass and squared radii of gyration about the frame axes through the
    frame origin (no products of inertia, as in Table 1): the diagonal second moments are
    integral x^2 dm = m (-kxx^2 + kyy^2 + kzz^2) / 2 and cyclically (Fu, Gonzalez & Lee, eqn 3.2-18).
    """
    kxx, kyy, kzz = (float(v) for v in gyration_sq)
    m = float(mass)
    J = np.zeros((4, 4))
    J[:3, :3] = np.diag([(-kxx + kyy + kzz) / 2, (kxx - kyy + kzz) / 2, (kxx + kyy - kzz) / 2]) * m
    J[:3, 3] = J[3, :3] = m * np.asarray(com, dtype=float)
    J[3, 3] = m
    return J


def resolve_load(load: str | None, load_mass_3: float | None, gyration_scale_3: float,
                 paper_load) -> tuple[float | None, float]:
    """(load_mass_3, gyration_scale_3) from the ``load`` name or the explicit values, checked."""
    if load is not None:
        if load != "paper":
            raise ValueError(f"unknown PUMA 560 load {load!r}; valid: 'paper' (or None)")
        if load_mass_3 is not None or gyration_scale_3 != 1.0:
            raise ValueError("load='paper' cannot be combined with load_mass_3 / gyration_scale_3")
        return paper_load["load_mass_3"], paper_load["gyration_scale_3"]
    if load_mass_3 is not None and not load_mass_3 > 0.0:
        raise ValueError(f"load_mass_3 must be positive, got {load_mass_3}")
    if not gyration_scale_3 > 0.0:
        raise ValueError(f"gyration_scale_3 must be positive, got {gyration_scale_3}")
    return load_mass_3, float(gyration_scale_3)


def link_inertias(load_mass_3: float | None = None, gyration_scale_3: float = 1.0,
                  inertia_reference: str = DEFAULT_INERTIA_REFERENCE) -> list[pin.Inertia]:
    """Per-link spatial inertia (``pin.Inertia``: mass, centre of mass, inertia about it) in the DH frames."""
    if inertia_reference not in INERTIA_REFERENCES:
        raise ValueError(f"inertia_reference must be one of {INERTIA_REFERENCES}, got {inertia_reference!r}")
    load_mass_3, gyration_scale_3 = resolve_load(None, load_mass_3, gyration_scale_3, PAPER_LOAD)
    masses = list(MASSES)
    ksq = [np.array(k, dtype=float) for k in GYRATION_SQ]
    if load_mass_3 is not None:
        masses[2] = float(load_mass_3)
    ksq[2] = ksq[2] * gyration_scale_3
    out = []
    for m, c, k2 in zip(masses, COMS, ksq):
        if inertia_reference == "link_frame":
            J = pseudo_inertia(m, c, k2)
            out.append(pin.Inertia.FromPseudoInertia(pin.PseudoInertia.FromMatrix(J)))
        else:
            out.append(pin.Inertia(m, np.array(c, dtype=float), m * np.diag(k2)))
    return out


def build_puma560_model(load_mass_3: float | None = None, gyration_scale_3: float = 1.0,
                        inertia_reference: str = DEFAULT_INERTIA_REFERENCE,
                        armature: Sequence[float] | None = ARMATURE, gravity: float = GRAVITY) -> pin.Model:
    """The ``pin.Model`` of the first three PUMA 560 links (see the module docstring)."""
    return build_dh_model("puma560_3link", DH, link_inertias(load_mass_3, gyration_scale_3, inertia_reference),
                          JOINT_NAMES, LINK_NAMES, armature, gravity)


def make_puma560(load_mass_3: float | None = None, gyration_scale_3: float = 1.0, *,
                 load: str | None = None, inertia_reference: str = DEFAULT_INERTIA_REFERENCE,
                 armature: Sequence[float] | None = ARMATURE, effort_limits=None) -> PinocchioArm:
    """A fresh :class:`PinocchioArm` of the three-link PUMA 560 (nominal unless a load is given).

    ``load="paper"`` is :data:`PAPER_LOAD` (m3 = 15.03 kg, k3^2 x 6) and cannot be combined with
    ``load_mass_3`` / ``gyration_scale_3``. Every call builds a new model: loading never mutates
    another instance. ``effort_limits`` default inf (the paper applies none).
    """
    load_mass_3, gyration_scale_3 = resolve_load(load, load_mass_3, gyration_scale_3, PAPER_LOAD)
    model = build_puma560_model(load_mass_3, gyration_scale_3, inertia_reference, armature)
    arm = PinocchioArm(model, JOINT_NAMES,
                       effort_limits=np.full(3, np.inf) if effort_limits is None else effort_limits,
                       configuration_joints=(1, 2))
    check_positive_definite(arm, f"PUMA 560 with inertia_reference={inertia_reference!r}")
    return arm


def check_positive_definite(arm: PinocchioArm, what: str, step_deg: float = 10.0) -> None:
    """Raise ``ValueError`` unless M(q) is positive definite on a grid over the configuration joints.

    A grid, not a proof: a cheap guard (a few ms) against models that do not describe a body.
    """
    axis = np.radians(np.arange(-180.0, 180.0, step_deg))
    cells = np.stack(np.meshgrid(*([axis] * len(arm.configuration_joints))), -1).reshape(
        -1, len(arm.configuration_joints))
    configurations = np.zeros((len(cells), arm.n_joints))
    configurations[:, list(arm.configuration_joints)] = cells
    smallest = np.linalg.eigvalsh(np.array([arm.mass_matrix(q) for q in configurations]))[:, 0]
    worst, worst_q = smallest.min(), configurations[smallest.argmin()]
    if not worst > 0.0:
        raise ValueError(f"{what}: M(q) is not positive definite (smallest eigenvalue {worst:.3f} kg m^2 at "
                         f"q = {np.round(np.degrees(worst_q), 1).tolist()} deg)")


def puma560_urdf(load_mass_3: float | None = None, gyration_scale_3: float = 1.0,
                 inertia_reference: str = DEFAULT_INERTIA_REFERENCE,
                 armature: Sequence[float] | None = ARMATURE) -> str:
    """The same model as URDF text (:func:`.dh_chain.dh_urdf`)."""
    comment = [
        "Generated by vsc_ros.core.models.puma560.puma560_urdf(): do not edit by hand;",
        "test/test_models.py checks it against a hand-derived Lagrangian. First three links of the",
        "PUMA 560, paper 003 Table 1; standard DH, base z up; inertia_reference="
        f"{inertia_reference}, load_mass_3={load_mass_3}, gyration_scale_3={gyration_scale_3}.",
    ]
    if inertia_reference == "link_frame":
        comment += ["Table 1's k^2 read about the link frames (Lagrange-Euler): link 2's inertia about its",
                    "centre of mass is NOT positive definite (no physical body; physics engines that check",
                    "inertias will refuse it). urdf/puma560_armstrong.urdf is a physical PUMA 560."]
    comment.append("effort=\"0\" means no limit; position limits are placeholders.")
    return dh_urdf("puma560_3link", DH, link_inertias(load_mass_3, gyration_scale_3, inertia_reference),
                   JOINT_NAMES, LINK_NAMES, armature, comment, forearm=FOREARM)
