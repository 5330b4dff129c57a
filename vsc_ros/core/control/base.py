"""What every controller returns per sample, and the velocity sources they share.

Every law takes one state (q of shape (n,)) or a batch of B states ((B, n)): the same numpy code,
broadcasting over the leading axis, advances B controllers at once (each row keeps its own memory).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

VELOCITY_SOURCES = ("difference", "measured")


@dataclass
class ControlStep:
    """One sample of a controller: the effort to apply and the internal signals behind it.

    ``signals`` maps a name (``sliding_surface``, ``error``, ``error_rate``, ``table_torque``, ...)
    to a per-joint array; these are what the papers' figures plot.
    """

    effort: np.ndarray
    signals: dict[str, np.ndarray] = field(default_factory=dict)


class VelocityEstimate:
    """Joint velocity for a controller: measured, or from backward differences of sampled angles.

    ``difference`` (paper 000: "joint angular velocities are not necessary to measure"):
    q_dot(k) = (q(k) - q(k-1)) / Ts, and 0 at the first sample. ``elapsed`` replaces Ts when the
    previous sample is not one period back (a real-time loop that skipped states).
    """

    def __init__(self, source: str, control_period: float):
        if source not in VELOCITY_SOURCES:
            raise ValueError(f"velocity_source must be one of {VELOCITY_SOURCES}, got {source!r}")
        if not control_period > 0:
            raise ValueError(f"control_period must be > 0, got {control_period}")
        self.source = source
        self.control_period = float(control_period)
        self.reset()

    def reset(self) -> None:
        self._previous = None

    def __call__(self, q: np.ndarray, measured: np.ndarray | None, elapsed: float | None = None) -> np.ndarray:
        if self.source == "measured":
            if measured is None:
                raise ValueError("velocity_source 'measured' needs a measured joint velocity")
            return measured
        if self._previous is None:
            velocity = np.zeros(np.shape(q))
        else:
            velocity = (q - self._previous) / (self.control_period if elapsed is None else elapsed)
        self._previous = np.array(q, dtype=float)
        return velocity


def per_joint(value, n: int, name: str, positive: bool = False) -> np.ndarray:
    """Broadcast a scalar or check a length-n sequence; reject NaN/Inf and (optionally) <= 0."""
    array = np.asarray(value, dtype=float).reshape(-1)
    if array.size == 1:
        array = np.full(n, array[0])
    if array.size != n:
        raise ValueError(f"{name} needs {n} values (one per joint) or one, got {array.size}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {array.tolist()}")
    if positive and not np.all(array > 0):
        raise ValueError(f"{name} must be > 0, got {array.tolist()}")
    return array


#: attributes that hold a controller's memory between samples (everything else is configuration)
_STATE_ATTRIBUTES = ("integral_state", "_previous_error", "_previous_table_torque")


def transfer_state(old, new) -> None:
    """Carry the sample-to-sample memory of ``old`` into a rebuilt ``new`` controller.

    Lets a parameter change (new gains, new tables) take effect at the next sample without a
    restart: the integral state, velocity history and averaging buffer continue.
    """
    for name in _STATE_ATTRIBUTES:
        if hasattr(old, name) and hasattr(new, name):
            value = getattr(old, name)
            setattr(new, name, None if value is None else np.array(value, copy=True))
    if hasattr(old, "velocity") and hasattr(new, "velocity") and old.velocity.source == new.velocity.source:
        new.velocity._previous = old.velocity._previous
