"""Joint references with analytic velocity and acceleration.

Each reference maps a time t (s) to (q_d, q_d_dot, q_d_ddot), arrays in rad, rad/s, rad/s^2.
"""
from __future__ import annotations

import math

import numpy as np

from vsc_ros.control.base import per_joint

REFERENCE_TYPES = ("sinusoid", "step", "hold")


class Sinusoid:
    """q_d = offset + amplitude cos(omega t + phase), per joint.

    Paper 000's path q1 = 60 + 20 cos(pi t), q2 = 10 + 40 sin(pi t) deg is
    offset (60, 10) deg, amplitude (20, 40) deg, omega pi rad/s, phase (0, -90) deg.
    """

    def __init__(self, offset, amplitude, angular_frequency, phase, n: int):
        self.offset = per_joint(offset, n, "offset")
        self.amplitude = per_joint(amplitude, n, "amplitude")
        self.angular_frequency = per_joint(angular_frequency, n, "angular_frequency")
        self.phase = per_joint(phase, n, "phase")

    def __call__(self, t: float):
        angle = self.angular_frequency * t + self.phase
        cos, sin = np.cos(angle), np.sin(angle)
        return (self.offset + self.amplitude * cos,
                -self.amplitude * self.angular_frequency * sin,
                -self.amplitude * self.angular_frequency ** 2 * cos)


class Step:
    """q_d = initial before ``step_time``, final from then on (paper 003: [1 1 1] rad at t = 0)."""

    def __init__(self, initial, final, step_time: float, n: int):
        self.initial = per_joint(initial, n, "initial")
        self.final = per_joint(final, n, "final")
        if not math.isfinite(step_time) or step_time < 0:
            raise ValueError(f"step_time must be >= 0, got {step_time}")
        self.step_time = float(step_time)
        self._zero = np.zeros(n)

    def __call__(self, t: float):
        position = self.final if t >= self.step_time else self.initial
        return position.copy(), self._zero.copy(), self._zero.copy()


class Hold(Step):
    """q_d constant."""

    def __init__(self, position, n: int):
        super().__init__(position, position, 0.0, n)


def make_reference(kind: str, n: int, **options):
    """Build a reference by name (``sinusoid``, ``step``, ``hold``); options in SI units."""
    builders = {"sinusoid": Sinusoid, "step": Step, "hold": Hold}
    if kind not in builders:
        raise ValueError(f"reference type must be one of {REFERENCE_TYPES}, got {kind!r}")
    try:
        return builders[kind](n=n, **options)
    except TypeError as error:
        raise ValueError(f"bad options for a {kind} reference: {error}") from None
