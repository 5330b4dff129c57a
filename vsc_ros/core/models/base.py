"""The arm interface every controller and the simulator talk to.

An arm obeys the rigid-body equation

    M(q) q_ddot + h(q, q_dot) + g(q) = tau                                   (1)

with ``mass_matrix`` = M, ``bias`` = h + g (Coriolis/centrifugal plus gravity), ``gravity`` = g.
Everything is SI: rad, rad/s, N m (or N), kg m^2.

Batch axis: every method takes one state, ``q`` of shape (n,), or a batch of B states, (B, n), and
returns the same leading shape ((n,) -> (n, n) for M; (B, n) -> (B, n, n)). An arm whose
``batch_shape`` is (B,) holds B parameter sets (B plants advanced at once, one per row); an arm with
``batch_shape`` () applies its one parameter set to every row.
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Sequence

import numpy as np


def matvec(matrix: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """M v for one (n, n) and (n,) or a stack (B, n, n) and (B, n); bit for bit ``M @ v`` per row."""
    return np.matvec(matrix, vector)


def joint_columns(x) -> list:
    """The joint components of a state: Python floats for (n,), (B,) arrays for (B, n).

    Lets one closed-form formula serve one state and a batch (floats keep the single state fast).
    """
    x = np.asarray(x, dtype=float)
    return x.tolist() if x.ndim == 1 else list(x.T)


def matrix_entries(matrix) -> list:
    """The entries m_ij of one (n, n) matrix as nested lists of Python floats, or of a stack (B, n, n) as
    nested lists of (B,) arrays: with :func:`joint_columns`, a formula written per entry serves both."""
    matrix = np.asarray(matrix, dtype=float)
    if matrix.ndim == 2:
        return matrix.tolist()
    return [[matrix[:, i, j] for j in range(matrix.shape[-1])] for i in range(matrix.shape[-2])]


def clamp(x, lower, upper):
    """x limited to [lower, upper] (NaN stays NaN): builtins on a float (fast on one state), numpy on an array."""
    if isinstance(x, float):
        return lower if x < lower else upper if x > upper else x
    return np.minimum(np.maximum(x, lower), upper)


def cos(x):
    """cos of a float (math: fast on one state) or an array (numpy); the two agree bit for bit."""
    return math.cos(x) if isinstance(x, float) else np.cos(x)


def sin(x):
    """sin of a float or an array, as :func:`cos`."""
    return math.sin(x) if isinstance(x, float) else np.sin(x)


def joint_stack(components) -> np.ndarray:
    """Components (floats or (B,) arrays; a list of rows for a matrix) back to (n,) / (n, n) or (B, n) / (B, n, n)."""
    matrix = isinstance(components[0], (list, tuple))
    flat = [c for row in components for c in row] if matrix else components
    if not any(isinstance(c, np.ndarray) for c in flat):
        return np.array(components, dtype=float)
    stacked = np.stack(np.broadcast_arrays(*flat), axis=-1)
    return stacked.reshape(stacked.shape[:-1] + (len(components), -1)) if matrix else stacked


class ArmModel(ABC):
    """Abstract serial arm with ``n`` actuated revolute joints."""

    #: joint names, in the order of every vector this model takes or returns
    joint_names: tuple[str, ...]
    #: per-joint effort limits (N m); ``inf`` where the model sets none
    effort_limits: np.ndarray
    #: indices of the joints that M and h + g actually depend on (the look-up table axes)
    configuration_joints: tuple[int, ...]
    #: () for one parameter set; (B,) for B plants with their own parameters, one per state row
    batch_shape: tuple[int, ...] = ()

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @abstractmethod
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia matrix M(q), (n, n), symmetric positive definite."""

    @abstractmethod
    def bias(self, q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
        """Coriolis, centrifugal and gravity torques h(q, q_dot) + g(q), (n,)."""

    @abstractmethod
    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Gravity torques g(q), (n,)."""

    def forward_dynamics(self, q: np.ndarray, q_dot: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Joint accelerations q_ddot = M^-1 (tau - h - g) from (1)."""
        return np.linalg.solve(self.mass_matrix(q), (tau - self.bias(q, q_dot))[..., None])[..., 0]

    def potential_energy(self, q: np.ndarray) -> float:
        """Gravitational potential energy (J), with dV/dq = g(q). Optional."""
        raise NotImplementedError(f"{type(self).__name__} has no potential energy")

    def kinetic_energy(self, q: np.ndarray, q_dot: np.ndarray) -> float:
        """Kinetic energy 0.5 q_dot^T M(q) q_dot (J)."""
        return 0.5 * float(q_dot @ self.mass_matrix(q) @ q_dot)

    def joint_index(self, names: Sequence[str]) -> np.ndarray:
        """Indices that reorder a message's joints into this model's order (see :func:`joint_index`)."""
        return joint_index(self.joint_names, names)


def joint_index(expected: Sequence[str], names: Sequence[str]) -> np.ndarray:
    """Indices that reorder values given for ``names`` into the order ``expected``.

    Raises ``ValueError`` naming the unknown or missing joints.
    """
    names, expected = list(names), list(expected)
    unknown = [n for n in names if n not in expected]
    missing = [n for n in expected if n not in names]
    if unknown or missing or len(set(names)) != len(names):
        parts = []
        if unknown:
            parts.append(f"unknown joints {unknown}")
        if missing:
            parts.append(f"missing joints {missing}")
        if len(set(names)) != len(names):
            parts.append("duplicate joint names")
        raise ValueError(f"joint names {names} do not match {expected}: " + ", ".join(parts))
    return np.array([names.index(n) for n in expected], dtype=int)
