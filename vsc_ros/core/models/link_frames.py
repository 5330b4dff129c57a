"""The arm's link frames from its joint angles: what robot_state_publisher computes for ``/tf``.

From URDF text (Pinocchio's parser, the same as the plant's): for every URDF joint, the transform of its
child link's frame in its parent link's frame at the joint angles ``q``, as a ``TransformStamped`` carries
it (``header.frame_id`` = parent link, ``child_frame_id`` = child link, translation in m, rotation as a unit
quaternion x, y, z, w). RViz's RobotModel and Foxglove's 3D panel place each link's ``<visual>`` of
``/robot_description`` by these frames. Fixed joints are included (robot_state_publisher sends them once on
``/tf_static``; here every message holds the whole tree, so a bag read from any instant is complete).

:func:`description_file` says which URDF draws a scenario's arm: the closed-form ``two_link`` (the paper's
Appendix arm, no URDF of its own) is drawn with ``urdf/two_link.urdf``, the physical arm it rounds.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

__all__ = ["LinkFrames", "Visual", "description_file"]

#: arm name -> the shipped URDF that draws it (``urdf`` arms: their own ``urdf_file``)
_DRAWN_WITH = {"two_link": "two_link", "two_link_urdf": "two_link", "puma560": "puma560",
               "puma560_armstrong": "puma560_armstrong"}


def description_file(arm: str, urdf_file: str = "") -> Path:
    """The URDF file of ``/robot_description`` for arm ``arm`` (``urdf``: ``urdf_file``, a path or a shipped name)."""
    from vsc_ros.core.models import urdf_path

    if arm == "urdf":
        if not urdf_file:
            raise ValueError("arm 'urdf' needs a URDF file (parameter urdf_file)")
        return Path(urdf_file) if os.path.isfile(urdf_file) or os.sep in urdf_file else urdf_path(urdf_file)
    if arm not in _DRAWN_WITH:
        raise ValueError(f"no URDF draws arm {arm!r}")
    return urdf_path(_DRAWN_WITH[arm])


@dataclass(frozen=True)
class Visual:
    """One ``<visual>`` of a URDF link: a primitive (``box``, ``cylinder``, ``sphere``; meshes are left out), its
    full extent along x, y, z in m (a cylinder's axis is z), its pose in the link frame and its colour."""
    link: str
    shape: str
    scale: tuple[float, float, float]
    origin: pin.SE3
    rgba: tuple[float, float, float, float]


def _origin(element) -> pin.SE3:
    origin = element.find("origin") if element is not None else None
    xyz = [float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()]
    rpy = [float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()]
    return pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.array(xyz))


def _visuals(root) -> list[Visual]:
    colours = {m.get("name"): m.find("color").get("rgba") for m in root.findall("material")
               if m.find("color") is not None}
    out = []
    for link in root.iter("link"):
        for visual in link.findall("visual"):
            geometry = visual.find("geometry")
            shape = next(iter(geometry), None) if geometry is not None else None
            if shape is None or shape.tag not in ("box", "cylinder", "sphere"):
                continue
            if shape.tag == "box":
                scale = tuple(float(v) for v in shape.get("size").split())
            elif shape.tag == "cylinder":
                r = float(shape.get("radius"))
                scale = (2 * r, 2 * r, float(shape.get("length")))
            else:
                scale = (2 * float(shape.get("radius")),) * 3
            material = visual.find("material")
            rgba = "0.7 0.7 0.7 1"
            if material is not None:
                colour = material.find("color")
                rgba = colour.get("rgba") if colour is not None else colours.get(material.get("name"), rgba)
            out.append(Visual(link.get("name"), shape.tag, scale, _origin(visual),
                              tuple(float(v) for v in rgba.split())))
    return out


class LinkFrames:
    """Parent-to-child link transforms of a URDF at given joint angles (by joint name)."""

    def __init__(self, urdf_text: str):
        import xml.etree.ElementTree as ET

        from vsc_ros.core.models.pinocchio_arm import check_urdf_text

        check_urdf_text(urdf_text, "robot_description")   # ValueError: a DOCTYPE or an ENTITY
        self.model = pin.buildModelFromXML(urdf_text)
        self.data = self.model.createData()
        root = ET.fromstring(urdf_text)
        #: (parent link, child link) per URDF joint, in file order
        self.edges = [(j.find("parent").get("link"), j.find("child").get("link")) for j in root.iter("joint")]
        self._frame = {}
        for parent, child in self.edges:
            for link in (parent, child):
                if link not in self._frame:
                    self._frame[link] = self.model.getFrameId(link, pin.FrameType.BODY)
        #: the links' primitive ``<visual>`` geometry (what a live marker view draws)
        self.visuals = _visuals(root)
        #: joint name -> index into Pinocchio's q (one-angle joints)
        self.q_index = {self.model.names[j]: self.model.joints[j].idx_q for j in range(1, self.model.njoints)}

    def q_of(self, names, positions) -> np.ndarray:
        """Pinocchio's q from a JointState's ``name`` / ``position``; joints it does not name stay at 0."""
        q = pin.neutral(self.model)
        for name, value in zip(names, positions):
            index = self.q_index.get(name)
            if index is not None:
                q[index] = value
        return q

    def transforms(self, q) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
        """(parent, child, translation xyz, quaternion xyzw) for every joint of the URDF at ``q``."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        out = []
        for parent, child in self.edges:
            relative = self.data.oMf[self._frame[parent]].actInv(self.data.oMf[self._frame[child]])
            out.append((parent, child, np.array(relative.translation),
                        np.array(pin.Quaternion(relative.rotation).coeffs())))   # coeffs(): x, y, z, w
        return out

    def visual_poses(self, q) -> list[tuple[Visual, pin.SE3]]:
        """Every visual with its pose in the root link's frame at ``q``."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return [(v, self.data.oMf[self.model.getFrameId(v.link, pin.FrameType.BODY)] * v.origin)
                for v in self.visuals]
