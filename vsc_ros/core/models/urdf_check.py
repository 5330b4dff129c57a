"""The numbers of a URDF's ``<inertial>`` blocks, checked before a parser sees them.

urdfdom (under Pinocchio's ``buildModelFromUrdf``) reads ``iyy="nan"`` without a word and then drops the link's
whole inertial (mass and inertia), so an arm with a typo ran without that link's dynamics (peak torques 130 / 33
against 171 / 74 N m on the two-link arm). Every number of every ``<inertial>`` (``mass value``, ``origin xyz`` /
``rpy``, the six ``inertia`` entries) must parse as a finite number, the mass not be negative; else one
ValueError naming the link, the attribute and its text.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET

_INERTIA = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def _numbers(text: str) -> list[float] | None:
    try:
        values = [float(part) for part in text.split()]
    except ValueError:
        return None
    return values if values and all(math.isfinite(v) for v in values) else None


def check_inertials(root: ET.Element, source: str) -> None:
    """ValueError for the first non-finite or unreadable number of an ``<inertial>`` under ``root`` (``<robot>``);
    ``source`` names the file in the message."""
    for link in root.iter("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        name = link.get("name", "?")
        fields = []
        mass = inertial.find("mass")
        if mass is not None:
            fields.append(("mass value", mass.get("value", ""), 1))
        origin = inertial.find("origin")
        if origin is not None:
            fields += [(f"origin {key}", origin.get(key), 3) for key in ("xyz", "rpy") if origin.get(key) is not None]
        inertia = inertial.find("inertia")
        if inertia is not None:
            fields += [(f"inertia {key}", inertia.get(key, ""), 1) for key in _INERTIA]
        for what, text, count in fields:
            values = _numbers(text or "")
            if values is None or len(values) != count:
                raise ValueError(f"{source}: link {name!r}: inertial {what}={text!r} is not "
                                 f"{'a finite number' if count == 1 else f'{count} finite numbers'} (urdfdom would "
                                 f"drop the link's inertial and the arm would run without it)")
            if what == "mass value" and values[0] < 0:
                raise ValueError(f"{source}: link {name!r}: inertial mass {text!r} is negative")
