"""Arm models: the :class:`ArmModel` interface and the arms this project ships (imports numpy and pinocchio only).

``make_arm(name, **options)`` builds one by name (``ARM_NAMES``); ``urdf_path(name)`` finds a shipped
URDF in a repository checkout (``<repo>/urdf``) or a colcon install (``share/vsc_ros/urdf``).
"""
from __future__ import annotations

import os
from pathlib import Path

from vsc_ros.core.models.base import ArmModel

__all__ = ["ArmModel", "ARM_NAMES", "make_arm", "urdf_path"]

PACKAGE_NAME = "vsc_ros"

#: name -> (description, allowed options)
_ARMS = {
    "two_link": ("paper 000's closed-form two-link arm (TwoLinkPaperArm)", ("coriolis_sign",)),
    "two_link_urdf": ("the same arm from urdf/two_link.urdf via Pinocchio", ()),
    "urdf": ("your own arm: any fixed-base URDF with revolute joints, via Pinocchio",
             ("path", "locked_joints", "locked_positions")),
    "puma560": ("first three PUMA 560 links, paper 003 Table 1, via Pinocchio",
                ("load", "load_mass_3", "gyration_scale_3", "inertia_reference", "effort_limits")),
    "puma560_armstrong": ("first three PUMA 560 links, Armstrong, Khatib & Burdick 1986 (Corke's mdl_puma560)",
                          ("load", "load_mass_3", "gyration_scale_3", "effort_limits")),
}
ARM_NAMES = tuple(_ARMS)


def _urdf_dirs() -> list[Path]:
    """Candidate URDF directories, in search order."""
    dirs = [Path(__file__).resolve().parents[3] / "urdf"]  # <repo>/vsc_ros/core/models/__init__.py
    try:
        from ament_index_python.packages import get_package_share_directory
        dirs.append(Path(get_package_share_directory(PACKAGE_NAME)) / "urdf")
    except Exception:  # not installed, no AMENT_PREFIX_PATH, or no ament_index_python
        pass
    import sys
    dirs.append(Path(sys.prefix) / "share" / PACKAGE_NAME / "urdf")  # pip-installed data_files
    dirs.extend(example_robot_data_dirs())
    return dirs


def example_robot_data_dirs() -> list[Path]:
    """The ``robots/*/urdf`` directories of example-robot-data (Pinocchio's robot models, pinned in
    requirements.txt), where the shipped UR5 and Panda scenarios find ``ur5_robot.urdf`` and ``panda.urdf``."""
    import sysconfig

    robots = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
    return sorted(robots.glob("*/urdf")) if robots.is_dir() else []


def urdf_path(name: str) -> Path:
    """Path of a shipped URDF, ``name`` with or without ``.urdf``.

    Looks in ``<repo>/urdf`` (source checkout), then ament's ``share/vsc_ros/urdf`` and
    ``<sys.prefix>/share/vsc_ros/urdf``, then example-robot-data's ``robots/*/urdf``; raises
    ``FileNotFoundError`` listing where it looked.
    """
    fname = name if name.endswith(".urdf") else name + ".urdf"
    if os.sep in fname or (os.altsep and os.altsep in fname):
        raise ValueError(f"urdf_path takes a file name, not a path: {name!r}")
    tried = []
    for d in _urdf_dirs():
        p = d / fname
        if p.is_file():
            return p
        if d not in example_robot_data_dirs():
            tried.append(str(d))
    tried.append("example-robot-data's robots/*/urdf (pip install -r requirements.txt)")
    raise FileNotFoundError(f"URDF {fname!r} not found; looked in: {', '.join(tried)}")


def make_arm(name: str, **options) -> ArmModel:
    """A new arm model by name (see ``ARM_NAMES``).

    - ``two_link``: options ``coriolis_sign`` ('paper' or 'flipped', see two_link.py)
    - ``two_link_urdf``: no options
    - ``urdf``: ``path`` of a URDF (or the name of one in ``urdf/``), ``locked_joints`` (names) held at
      ``locked_positions`` (Pinocchio's reduced model, see locked_joints.py)
    - ``puma560``: ``load`` ('paper') or ``load_mass_3`` / ``gyration_scale_3``, ``inertia_reference``
      ('link_frame' or 'com', see puma560.py), ``effort_limits``
    - ``puma560_armstrong``: ``load`` ('paper': the same relative change) or ``load_mass_3`` /
      ``gyration_scale_3``, ``effort_limits``

    Raises ``ValueError`` for an unknown name or option.
    """
    if name not in _ARMS:
        raise ValueError(f"unknown arm {name!r}; valid names: {', '.join(ARM_NAMES)}")
    allowed = _ARMS[name][1]
    bad = sorted(set(options) - set(allowed))
    if bad:
        raise ValueError(f"unknown option(s) {bad} for arm {name!r}; valid options: "
                         + (", ".join(allowed) if allowed else "none"))
    if name == "two_link":
        from vsc_ros.core.models.two_link import TwoLinkPaperArm
        return TwoLinkPaperArm(**options)
    if name == "two_link_urdf":
        from vsc_ros.core.models.pinocchio_arm import PinocchioArm
        return PinocchioArm.from_urdf(urdf_path("two_link"))
    if name == "urdf":
        from vsc_ros.core.models.pinocchio_arm import PinocchioArm
        path = options.get("path")
        if not path:
            raise ValueError("arm 'urdf' needs a URDF file (parameter urdf_file)")
        if not os.path.isfile(path) and os.sep not in path:
            path = urdf_path(path)  # the name of a shipped file
        return PinocchioArm.from_urdf(path, locked_joints=options.get("locked_joints") or (),
                                      locked_positions=options.get("locked_positions"))
    if name == "puma560_armstrong":
        from vsc_ros.core.models.puma560_armstrong import make_puma560_armstrong
        return make_puma560_armstrong(**options)
    from vsc_ros.core.models.puma560 import make_puma560
    return make_puma560(**options)
