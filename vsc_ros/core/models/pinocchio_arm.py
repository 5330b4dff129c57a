"""An :class:`ArmModel` backed by a Pinocchio rigid-body model.

Pinocchio writes the dynamics as

    M(q) q_ddot + nle(q, q_dot) = tau,        nle = C(q, q_dot) q_dot + g(q)

so ``mass_matrix`` = CRBA, ``bias`` = nonLinearEffects, ``gravity`` = computeGeneralizedGravity,
``forward_dynamics`` = ABA, ``potential_energy`` = computePotentialEnergy. Reflected motor (rotor)
inertia is ``model.armature``: CRBA and ABA add it to the diagonal of M, i.e. the model is
(M(q) + diag(armature)) q_ddot + nle = tau.

Only models whose every joint is revolute (one angle, with limits: not URDF ``continuous``, which
Pinocchio stores as cos/sin) are accepted, so ``q`` and ``q_dot`` are plain joint-angle vectors in
``joint_names`` order. Prismatic joints are refused unless locked (``from_urdf(locked_joints=...)``): the
rest of the project takes every joint as an angle (degrees in scenario files, 2 pi table wrap, radian
metrics), which would be wrong in metres.

Speed: every method makes one Pinocchio call on the model's own ``Data`` and returns the array
Pinocchio's binding returns, which is already a fresh copy (the caller may keep it; it does not alias
``Data``). Inputs are only converted when they are not already float64 arrays. The instance is
therefore not thread-safe (one ``Data``); use one instance per thread.

Batches: a (B, n) state is computed row by row (Pinocchio has no batched algorithm over different
models; its ``abaInParallel`` runs one model). :meth:`PinocchioArm.stack` makes one arm of B
models, row b computed with model b: B plants with their own parameters advanced at once.
"""
from __future__ import annotations

import copy
import os
import xml.etree.ElementTree as ET
from itertools import repeat
from typing import Sequence

import numpy as np
import pinocchio as pin

from vsc_ros.core.models.base import ArmModel
from vsc_ros.core.models.locked_joints import reduce_model
from vsc_ros.core.models.urdf_check import check_inertials

#: Pinocchio's one-angle revolute joints (about x, y, z, or any unit axis)
_REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")
_PRISMATIC = ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")

#: effort limits at or above this are treated as "no limit" (Pinocchio's default is DBL_MAX)
_UNSET_EFFORT = 1e300

#: non-standard URDF extension this project uses to carry joint armature (reflected motor inertia):
#: ``<vsc_ros_armature joint="name" value="kg m^2"/>`` elements directly under ``<robot>``.
#: URDF parsers (urdfdom, Pinocchio) ignore unknown top-level elements.
ARMATURE_TAG = "vsc_ros_armature"


def _as_vec(x) -> np.ndarray:
    if type(x) is np.ndarray and x.dtype == np.float64:
        return x
    return np.asarray(x, dtype=np.float64)


#: a URDF larger than this is refused before it is read (the PUMA 560's is 9 kB)
MAX_URDF_BYTES = 16 * 2**20


def check_urdf_text(text: str, source: str) -> str:
    """``text`` unless it declares a document type or an entity (``<!DOCTYPE``, ``<!ENTITY``): ValueError, before
    any XML parser reads it. urdfdom (TinyXML2) does not expand entities while Python's expat does, so the two
    parsers would read different arms (or an entity expansion bomb); a URDF needs neither."""
    lowered = text.lower()
    for declaration in ("<!doctype", "<!entity"):
        if declaration in lowered:
            raise ValueError(f"{source}: a URDF with a {declaration[2:].upper()} declaration is refused (entities are "
                             "expanded by one XML parser and not by another); remove it")
    return text


def read_urdf_text(path: str | os.PathLike) -> str:
    """The text of the URDF file ``path``, checked (:func:`check_urdf_text`; a regular file of at most
    :data:`MAX_URDF_BYTES`, UTF-8): ValueError or FileNotFoundError naming the file."""
    from vsc_ros.core.output_files import input_problem

    path = os.fspath(path)
    if input_problem(path):
        raise ValueError(f"URDF file {path} {input_problem(path)}")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"URDF file not found: {path}")
    if os.path.getsize(path) > MAX_URDF_BYTES:
        raise ValueError(f"{path}: a URDF of {os.path.getsize(path)} bytes, more than {MAX_URDF_BYTES}")
    try:
        with open(path, "rb") as handle:
            text = handle.read(MAX_URDF_BYTES + 1).decode("utf-8")
    except UnicodeDecodeError as error:
        raise ValueError(f"{path}: not UTF-8 text ({error.reason} at byte {error.start})") from None
    return check_urdf_text(text, path)


def read_urdf_armature(source: str | os.PathLike, text: str | None = None) -> dict[str, float]:
    """Joint armature from this project's ``<vsc_ros_armature joint=... value=.../>`` URDF extension (of the file
    ``source``, or of its checked ``text``)."""
    text = read_urdf_text(source) if text is None else text
    try:
        root = ET.fromstring(text)
    except ET.ParseError as error:
        raise ValueError(f"{os.fspath(source)}: not well-formed XML ({error})") from None
    return {el.attrib["joint"]: float(el.attrib["value"]) for el in root.iter(ARMATURE_TAG)}


class PinocchioArm(ArmModel):
    """Serial arm computed by Pinocchio.

    Parameters
    ----------
    model:
        the ``pin.Model``; it is used as is (not copied) and must not be modified afterwards.
    joint_names:
        optional; if given it must equal the model's joint names in the model's order (a check, not a
        reordering).
    effort_limits:
        per-joint limits (N m); default ``model.effortLimit`` with 0 and unset (DBL_MAX) replaced by inf.
    configuration_joints:
        indices of the joints M and h + g depend on (default: all joints).
    """

    def __init__(self, model: pin.Model, joint_names: Sequence[str] | None = None,
                 effort_limits=None, configuration_joints: Sequence[int] | None = None):
        names = tuple(model.names[j] for j in range(1, model.njoints))
        for j, name in enumerate(names, start=1):
            kind = model.joints[j].shortname()
            if kind not in _REVOLUTE:
                what = ("prismatic (it moves in metres; hold it with urdf.locked_joints)" if kind in _PRISMATIC
                        else "continuous (Pinocchio stores it as cos/sin; give it limits and type revolute)"
                        if kind.startswith("JointModelRUB") or "Unbounded" in kind else f"a {kind} joint")
                raise ValueError(f"model {model.name!r}: joint {name!r} is {what}; vsc_ros drives revolute "
                                 f"joints only (angles throughout: degrees in scenario files, 2 pi table wrap)")
        if joint_names is not None and tuple(joint_names) != names:
            raise ValueError(f"joint_names {list(joint_names)} do not match the model's joints "
                             f"{list(names)} (same names, same order required)")
        self.model = model
        self.data = model.createData()
        self.joint_names = names
        n = model.nv
        if effort_limits is None:
            lim = np.array(model.effortLimit, dtype=float).reshape(n)
            lim[(lim <= 0.0) | (lim >= _UNSET_EFFORT)] = np.inf
        else:
            lim = np.asarray(effort_limits, dtype=float).reshape(n).copy()
            if np.any(lim <= 0.0):
                raise ValueError(f"effort limits must be positive (use inf for none), got {lim}")
        self.effort_limits = lim
        cj = tuple(range(n)) if configuration_joints is None else tuple(int(i) for i in configuration_joints)
        if any(i < 0 or i >= n for i in cj):
            raise ValueError(f"configuration_joints {cj} out of range for {n} joints")
        self.configuration_joints = cj
        self._il = np.tril_indices(n, -1)  # lower-triangle indices, for symmetrising CRBA's output
        # Pinocchio's C++ CRBA fills only the upper triangle; recent Python bindings (4.1 here) mirror
        # it already. Probe once at a random configuration and mirror ourselves only if needed.
        q_probe = np.random.default_rng(12345).uniform(-1.0, 1.0, model.nq)  # nq == nv: any vector
        M_probe = pin.crba(model, self.data, q_probe)
        self._mirror = not np.array_equal(M_probe, M_probe.T)
        self._pairs = None  # (model, data) per batch row, see stack()

    @classmethod
    def stack(cls, arms: Sequence["PinocchioArm"]) -> "PinocchioArm":
        """One arm whose batch row b is ``arms[b]`` (same joints, own inertial parameters)."""
        arms = list(arms)
        if not arms or any(arm.joint_names != arms[0].joint_names for arm in arms):
            raise ValueError("stack needs one or more arms with the same joints")
        stacked = copy.copy(arms[0])
        stacked._pairs = [(arm.model, arm.data) for arm in arms]
        stacked.batch_shape = (len(arms),)
        return stacked

    def _rows(self, algorithm, *vectors):
        """``algorithm(model, data, *vectors)`` for one state; for a batch, row by row (model b for row b)."""
        vectors = [_as_vec(v) for v in vectors]
        if vectors[0].ndim == 1 and self._pairs is None:
            return algorithm(self.model, self.data, *vectors)
        vectors = np.broadcast_arrays(*vectors)
        pairs = repeat((self.model, self.data)) if self._pairs is None else self._pairs
        return np.array([algorithm(model, data, *row) for (model, data), *row in zip(pairs, *vectors)])

    @classmethod
    def from_urdf(cls, path: str | os.PathLike, armature: Sequence[float] | None = None,
                  gravity: Sequence[float] | None = None, locked_joints: Sequence[str] = (),
                  locked_positions: Sequence[float] | None = None, **kwargs) -> "PinocchioArm":
        """Build from a URDF file (fixed base).

        ``locked_joints`` (names) are held at ``locked_positions`` (one per locked joint or one for all,
        default 0; rad or m) and removed from the model (:func:`vsc_ros.core.models.locked_joints.reduce_model`).

        ``armature`` (kg m^2 per joint) overrides the file; by default it is read from this project's
        ``<vsc_ros_armature>`` extension elements (zero for joints without one; plain URDF has no
        armature). ``gravity`` overrides Pinocchio's default (0, 0, -9.81) m/s^2. Other keyword
        arguments go to the constructor.
        """
        path = os.fspath(path)
        text = read_urdf_text(path)   # no DOCTYPE/ENTITY: checked before urdfdom or expat parse it
        from_file = read_urdf_armature(path, text)   # also: not well-formed XML is one line, before urdfdom
        check_inertials(ET.fromstring(text), path)   # urdfdom drops an inertial it cannot read, silently
        model = reduce_model(pin.buildModelFromXML(text), list(locked_joints), locked_positions)
        names = [model.names[j] for j in range(1, model.njoints)]
        if armature is None:
            unknown = sorted(set(from_file) - set(names) - set(locked_joints))
            if unknown:
                raise ValueError(f"{path}: armature given for unknown joints {unknown}")
            if from_file:
                arm = np.array(model.armature, dtype=float)
                for j, name in enumerate(names):  # one-dof joints: joint j+1 <-> velocity index j
                    arm[model.joints[j + 1].idx_v] = from_file.get(name, 0.0)
                model.armature = arm
        else:
            model.armature = np.asarray(armature, dtype=float).reshape(model.nv)
        if gravity is not None:
            model.gravity.linear = np.asarray(gravity, dtype=float).reshape(3)
        return cls(model, **kwargs)

    # --- ArmModel -----------------------------------------------------------------------------
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) + diag(armature) by the composite-rigid-body algorithm, symmetric (both triangles)."""
        M = self._rows(pin.crba, q)  # a fresh array, not a view of data.M
        if self._mirror:
            il = (Ellipsis,) + self._il
            M[il] = M.swapaxes(-1, -2)[il]  # (a view; the fancy-indexed read copies before the write)
        return M

    def bias(self, q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
        """h + g = C(q, q_dot) q_dot + g(q) = Pinocchio's nonLinearEffects (RNEA with q_ddot = 0)."""
        return self._rows(pin.nonLinearEffects, q, q_dot)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q) = RNEA(q, 0, 0)."""
        return self._rows(pin.computeGeneralizedGravity, q)

    def forward_dynamics(self, q: np.ndarray, q_dot: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q_ddot = (M + diag(armature))^-1 (tau - h - g) by the articulated-body algorithm."""
        return self._rows(pin.aba, q, q_dot, tau)

    def potential_energy(self, q: np.ndarray) -> float:
        """V(q) = -sum_i m_i g0 . c_i(q) (J), so dV/dq = g(q)."""
        return float(pin.computePotentialEnergy(self.model, self.data, _as_vec(q)))

    def kinetic_energy(self, q: np.ndarray, q_dot: np.ndarray) -> float:
        """0.5 q_dot^T (M(q) + diag(armature)) q_dot (J)."""
        q_dot = _as_vec(q_dot)
        return 0.5 * float(q_dot @ self.mass_matrix(q) @ q_dot)

    def __repr__(self) -> str:
        return f"PinocchioArm({self.model.name!r}, joints={list(self.joint_names)})"
