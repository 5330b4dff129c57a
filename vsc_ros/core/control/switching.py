"""Switching functions that turn a sliding variable into a bounded correction.

All act element-wise on numpy arrays.
"""
from __future__ import annotations

import numpy as np

from vsc_ros.core.models.base import clamp


def sign(sliding_surface: np.ndarray) -> np.ndarray:
    """sgn(sigma): the discontinuous switch of paper 000 (12) and paper 003 (17)."""
    return np.sign(sliding_surface)


def saturation(sliding_surface: np.ndarray, boundary_layer: np.ndarray) -> np.ndarray:
    """sat(sigma / Phi) of paper 000 (17)-(18): linear inside the boundary layer |sigma| <= Phi.

    Arrays or one joint's floats (the per-joint form of TVSC's law on one state)."""
    # minimum/maximum rather than np.clip: a third of the cost on per-step arrays of 2-3 joints
    return clamp(sliding_surface / boundary_layer, -1.0, 1.0)


def continuous(sliding_surface: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """P(sigma) = sigma / (|sigma| + delta) of paper 003 (18), delta > 0 from (19)."""
    return sliding_surface / (np.abs(sliding_surface) + delta)
