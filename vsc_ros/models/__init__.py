"""Arm models: the :class:`ArmModel` interface and the arms this project ships."""
from .base import ArmModel

__all__ = ["ArmModel"]
