"""Joint references with analytic velocity and acceleration.

Each reference maps a time t (s) to (q_d, q_d_dot, q_d_ddot), arrays in rad, rad/s, rad/s^2.
"""
from __future__ import annotations

import math

import numpy as np

from vsc_ros.core.control.base import per_joint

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
        # per joint (offset, amplitude, omega, phase, -A omega, -A omega^2) as floats: a time is one number, so
        # the reference costs no numpy call per term; -A w sin and -A w^2 cos evaluate left to right as
        # ((-A) w) sin and ((-A) w^2) cos, so the factors computed once give the same bits as inline
        self._joint_terms = list(zip(self.offset.tolist(), self.amplitude.tolist(),
                                     self.angular_frequency.tolist(), self.phase.tolist(),
                                     (-self.amplitude * self.angular_frequency).tolist(),
                                     (-self.amplitude * self.angular_frequency ** 2).tolist()))

    def __call__(self, t: float):
        position, rate, acceleration = [], [], []
        for offset, amplitude, omega, phase, rate_factor, acceleration_factor in self._joint_terms:
            angle = omega * t + phase
            cos = math.cos(angle)
            position.append(offset + amplitude * cos)
            rate.append(rate_factor * math.sin(angle))
            acceleration.append(acceleration_factor * cos)
        return np.array(position), np.array(rate), np.array(acceleration)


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


#: the reference kinds (a scenario's ``reference.type``)
REFERENCE_KINDS = ("sinusoid", "step", "hold")


def make_reference(kind: str, n: int, **options):
    """Build a reference by name (:data:`REFERENCE_KINDS`); options in SI units."""
    builders = dict(zip(REFERENCE_KINDS, (Sinusoid, Step, Hold)))
    if kind not in builders:
        raise ValueError(f"reference type must be one of {REFERENCE_TYPES}, got {kind!r}")
    try:
        return builders[kind](n=n, **options)
    except TypeError as error:
        raise ValueError(f"bad options for a {kind} reference: {error}") from None


# --------------------------------------------------------------------------------------------------
# Sampled trajectories: the reference as ros2_control's JointTrajectoryController takes it
# --------------------------------------------------------------------------------------------------
class SampledTrajectory:
    """A reference given as points (t_i, q_i, q_dot_i, q_ddot_i), sampled at any time inside their span.

    Times are integer nanoseconds on the plant's time base (``header.stamp + time_from_start`` of a
    ``trajectory_msgs/JointTrajectory``). Sampling at a point's own time returns that point exactly,
    so a controller fed the points at its control samples computes what ``vsc-ros simulate`` computes.
    Between points t_i <= t < t_(i+1), with h = t_(i+1) - t_i and tau = t - t_i, the segment is
    the Hermite interpolant of the derivatives given, as JointTrajectoryController does:

    * positions, velocities and accelerations: quintic,
      q(tau) = c0 + c1 tau + ... + c5 tau^5 with c0 = q_i, c1 = q_dot_i, c2 = q_ddot_i / 2,
      c3 = (20 dq - (8 v_(i+1) + 12 v_i) h - (3 a_i - a_(i+1)) h^2) / (2 h^3),
      c4 = (-30 dq + (14 v_(i+1) + 16 v_i) h + (3 a_i - 2 a_(i+1)) h^2) / (2 h^4),
      c5 = (12 dq - 6 (v_(i+1) + v_i) h - (a_i - a_(i+1)) h^2) / (2 h^5), dq = q_(i+1) - q_i;
    * positions and velocities: cubic Hermite; positions only: linear.

    Outside [t_first, t_last] :meth:`sample` returns ``None``: what to do there (hold, zero effort, wait)
    is the caller's policy, not the trajectory's.
    """

    def __init__(self, times_ns, positions, velocities=None, accelerations=None):
        times = np.asarray(times_ns, dtype=np.int64).reshape(-1)
        positions = np.asarray(positions, dtype=float)
        if positions.ndim != 2 or positions.shape[0] != times.size or times.size == 0:
            raise ValueError(f"positions must be (points, joints) for {times.size} time(s), "
                             f"got shape {positions.shape}")
        if np.any(np.diff(times) <= 0):
            bad = int(np.nonzero(np.diff(times) <= 0)[0][0])
            raise ValueError(f"point times must increase strictly: point {bad + 1} at {times[bad + 1]} ns "
                             f"is not after point {bad} at {times[bad]} ns")
        shape = positions.shape

        def optional(values, what):
            if values is None:
                return None
            array = np.asarray(values, dtype=float)
            if array.shape != shape:
                raise ValueError(f"{what} must have the shape of positions {shape}, got {array.shape}")
            return array

        velocities = optional(velocities, "velocities")
        accelerations = optional(accelerations, "accelerations")
        if accelerations is not None and velocities is None:
            raise ValueError("accelerations given without velocities")
        for what, array in (("positions", positions), ("velocities", velocities),
                            ("accelerations", accelerations)):
            if array is not None and not np.all(np.isfinite(array)):
                point = int(np.nonzero(~np.all(np.isfinite(array), axis=1))[0][0])
                raise ValueError(f"{what} of point {point} contain NaN or Inf: {array[point].tolist()}")
        self.times_ns = times
        self.positions = positions
        self.velocities = velocities
        self.accelerations = accelerations
        self._zeros = np.zeros(shape[1])
        self._index_of = None   # point time -> index, built at the first exact look-up

    @classmethod
    def _checked(cls, times_ns, positions, velocities, accelerations) -> "SampledTrajectory":
        """From arrays already checked (pieces of checked trajectories): no second pass over the points."""
        trajectory = cls.__new__(cls)
        trajectory.times_ns, trajectory.positions = times_ns, positions
        trajectory.velocities, trajectory.accelerations = velocities, accelerations
        trajectory._zeros = np.zeros(positions.shape[1])
        trajectory._index_of = None
        return trajectory

    @property
    def start_ns(self) -> int:
        return int(self.times_ns[0])

    @property
    def end_ns(self) -> int:
        return int(self.times_ns[-1])

    def __len__(self) -> int:
        return int(self.times_ns.size)

    def covers(self, t_ns: int) -> bool:
        return self.start_ns <= t_ns <= self.end_ns

    def spliced(self, newer: "SampledTrajectory") -> "SampledTrajectory":
        """This trajectory up to (not including) ``newer``'s first point, then ``newer``.

        Trajectory replacement as ROS's JointTrajectoryController does it: what comes later replaces
        everything from its own start on. Derivatives missing on either side are dropped for both.
        """
        keep = int(np.searchsorted(self.times_ns, newer.start_ns, side="left"))
        if keep == 0:
            return newer
        if self.positions.shape[1] != newer.positions.shape[1]:
            raise ValueError(f"a trajectory of {newer.positions.shape[1]} joints cannot continue one of "
                             f"{self.positions.shape[1]}")

        def join(old, new):
            return None if old is None or new is None else np.concatenate([old[:keep], new])

        # both sides are checked, and the kept points all come before newer's first one
        return SampledTrajectory._checked(np.concatenate([self.times_ns[:keep], newer.times_ns]),
                                          np.concatenate([self.positions[:keep], newer.positions]),
                                          join(self.velocities, newer.velocities),
                                          join(self.accelerations, newer.accelerations))

    def dropped_before(self, t_ns: int) -> "SampledTrajectory":
        """Without the points no sample at or after ``t_ns`` can need (keeps the one just before)."""
        first = max(int(np.searchsorted(self.times_ns, t_ns, side="right")) - 1, 0)
        if first == 0:
            return self

        def cut(array):
            return None if array is None else array[first:]

        return SampledTrajectory._checked(self.times_ns[first:], self.positions[first:], cut(self.velocities),
                                          cut(self.accelerations))

    def point(self, index: int):
        """Point ``index`` as (q, q_dot, q_ddot); missing derivatives are zero."""
        velocity = self._zeros if self.velocities is None else self.velocities[index]
        acceleration = self._zeros if self.accelerations is None else self.accelerations[index]
        return self.positions[index], velocity, acceleration

    def sample(self, t_ns: int):
        """(q_d, q_d_dot, q_d_ddot) at ``t_ns``; the point itself at a point's time; ``None`` outside."""
        if self._index_of is None:   # a controller samples at its points: a dict beats a binary search
            self._index_of = {t: i for i, t in enumerate(self.times_ns.tolist())}
        exact = self._index_of.get(t_ns)
        if exact is not None:
            return self.point(exact)
        times = self.times_ns
        index = int(np.searchsorted(times, t_ns, side="right")) - 1
        if index < 0 or t_ns > times[-1]:
            return None
        if times[index] == t_ns:
            return self.point(index)
        h = (times[index + 1] - times[index]) * 1e-9
        tau = (t_ns - times[index]) * 1e-9
        q0, q1 = self.positions[index], self.positions[index + 1]
        if self.velocities is None:
            slope = (q1 - q0) / h
            return q0 + slope * tau, slope, self._zeros.copy()
        v0, v1 = self.velocities[index], self.velocities[index + 1]
        dq = q1 - q0
        if self.accelerations is None:   # cubic Hermite
            c2 = (3 * dq - (2 * v0 + v1) * h) / h ** 2
            c3 = (-2 * dq + (v0 + v1) * h) / h ** 3
            coefficients = (q0, v0, c2, c3, self._zeros, self._zeros)
        else:
            a0, a1 = self.accelerations[index], self.accelerations[index + 1]
            coefficients = (q0, v0, a0 / 2,
                            (20 * dq - (8 * v1 + 12 * v0) * h - (3 * a0 - a1) * h ** 2) / (2 * h ** 3),
                            (-30 * dq + (14 * v1 + 16 * v0) * h + (3 * a0 - 2 * a1) * h ** 2) / (2 * h ** 4),
                            (12 * dq - 6 * (v1 + v0) * h - (a0 - a1) * h ** 2) / (2 * h ** 5))
        c0, c1, c2, c3, c4, c5 = coefficients
        position = c0 + tau * (c1 + tau * (c2 + tau * (c3 + tau * (c4 + tau * c5))))
        velocity = c1 + tau * (2 * c2 + tau * (3 * c3 + tau * (4 * c4 + tau * 5 * c5)))
        acceleration = 2 * c2 + tau * (6 * c3 + tau * (12 * c4 + tau * 20 * c5))
        return position, velocity, acceleration


def reference_points(reference, first_sample: int, count: int, control_period: float):
    """The analytic ``reference`` at control samples k = first_sample ... first_sample + count - 1.

    t_k = k Ts as :func:`vsc_ros.core.simulation.simulate` computes it, so the points are the values the
    ROS-free simulation uses. Returns (sample indices, q, q_dot, q_ddot) as arrays.
    """
    samples = np.arange(first_sample, first_sample + count)
    t = samples * float(control_period)
    values = [reference(float(tk)) for tk in t]
    return (samples, np.array([v[0] for v in values]), np.array([v[1] for v in values]),
            np.array([v[2] for v in values]))
