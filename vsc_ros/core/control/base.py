"""What every controller returns per sample, and the velocity sources they share.

Every law takes one state (q of shape (n,)) or a batch of B states ((B, n)): the same numpy code,
broadcasting over the leading axis, advances B controllers at once (each row keeps its own memory).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from vsc_ros.core.parameters import MAX_ACCELERATION, MAX_RATE, MAX_VELOCITY, ParameterSpec

VELOCITY_SOURCES = ("difference", "measured")


def velocity_source_spec(group: str, default: str) -> ParameterSpec:
    """The ``<group>.velocity_source`` parameter of a law (:class:`VelocityEstimate`)."""
    return ParameterSpec(f"{group}.velocity_source", "string", "joint velocity: backward difference of the sampled "
                         "angles or the measured velocity", choices=VELOCITY_SOURCES, default=default)


#: the sliding surface sigma = c e + e_dot and its switching term beta sat(sigma / Phi) (paper 000 (21), (23)),
#: shared by TVSC and the full-model SMC (one spec each: both laws list these objects)
SLIDING_MODE_PARAMETERS = (
    ParameterSpec("sliding_mode.c", "double_array", "sliding-surface slopes c_i, sigma = c e + e_dot (21)",
                  minimum=0.0, maximum=MAX_RATE, exclusive_minimum=True, unit="1/s"),
    ParameterSpec("sliding_mode.beta", "double_array", "switching gain beta of (23)", minimum=0.0,
                  maximum=MAX_ACCELERATION, exclusive_minimum=True, default=[45.0], unit="rad/s^2"),
    ParameterSpec("sliding_mode.boundary_layer", "double_array", "boundary-layer width Phi of sat(sigma/Phi)",
                  minimum=0.0, maximum=MAX_VELOCITY, exclusive_minimum=True, default=[0.05], unit="rad/s"),
    velocity_source_spec("sliding_mode", "difference"),
)
#: the signals of a paper-000 sliding-mode law (TVSC, the full-model SMC) but its torque estimate
SLIDING_MODE_SIGNALS = {"sliding_surface": "sigma: c e + e_dot (21) (rad/s)", "error": "e: q - q_d (rad)",
                        "error_rate": "e_dot: q_dot - q_d_dot (rad/s)", "switching": "sat: sat(sigma / Phi) (1)"}


class ControlStep:
    """One sample of a controller: the effort to apply and the internal signals behind it.

    ``signals`` maps a name (``sliding_surface``, ``error``, ``error_rate``, ``table_torque``, ...)
    to a per-joint array; these are what the papers' figures plot. A law may give them as a function that
    builds that mapping: it runs on the first read of ``signals`` only, so a caller that reads ``effort`` alone
    (the controller node between its ``signals_every``-th samples) does not pay for them.
    """

    __slots__ = ("effort", "_signals")

    def __init__(self, effort: np.ndarray, signals: dict[str, np.ndarray] | Callable[[], dict] | None = None):
        self.effort = effort
        self._signals = {} if signals is None else signals

    @property
    def signals(self) -> dict[str, np.ndarray]:
        if callable(self._signals):
            self._signals = self._signals()
        return self._signals

    def __repr__(self) -> str:
        return f"ControlStep(effort={self.effort!r}, signals={self.signals!r})"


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

    def state(self) -> dict:
        """The sample-to-sample memory (the previous sampled angles), copied."""
        return {"previous_q": None if self._previous is None else np.array(self._previous, copy=True)}

    def restore(self, state: dict) -> None:
        previous = state.get("previous_q")
        self._previous = None if previous is None else np.array(previous, dtype=float, copy=True)

    def __call__(self, q: np.ndarray, measured: np.ndarray | None, elapsed: float | None = None) -> np.ndarray:
        if self.source == "measured":
            if measured is None:
                raise ValueError("velocity_source 'measured' needs a measured joint velocity")
            return measured
        previous, self._previous = self._previous, np.array(q, dtype=float)
        if previous is None:
            return np.zeros(np.shape(q))
        interval = self.control_period if elapsed is None else elapsed
        if previous.ndim == 1:   # one state: floats (numpy's per-call cost exceeds the arithmetic on 2-6 numbers)
            return np.array([(now - before) / interval for now, before in zip(self._previous.tolist(),
                                                                              previous.tolist())])
        return (self._previous - previous) / interval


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


class ControllerMemory:
    """``state()`` / ``restore(state)``: a controller's sample-to-sample memory, apart from its configuration.

    A controller lists the attributes that hold its memory in ``MEMORY`` (the integral state of IVSC,
    the previous table torque of TVSC's averaging (22), ...); its velocity estimate's memory comes along.
    ``restore`` of a state taken from a controller of the same class continues exactly where that one
    was (a rebuilt controller after a parameter change, a standby taking over); keys another class
    does not hold are ignored, so a switch between laws carries what both share (the velocity history).
    """

    MEMORY: tuple[str, ...] = ()

    def state(self) -> dict:
        memory = {name: _copied(getattr(self, name)) for name in self.MEMORY}
        velocity = getattr(self, "velocity", None)
        if velocity is not None:
            memory["velocity"] = {"source": velocity.source, **velocity.state()}
        return {"controller": type(self).__name__, **memory}

    def restore(self, state: dict) -> None:
        for name in self.MEMORY:
            if name in state:
                setattr(self, name, _copied(state[name]))
        velocity = getattr(self, "velocity", None)
        saved = state.get("velocity")
        if velocity is not None and saved is not None and saved["source"] == velocity.source:
            velocity.restore(saved)


def _copied(value):
    return None if value is None else np.array(value, dtype=float, copy=True)
