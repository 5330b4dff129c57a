"""SampledTrajectory: the reference as the controller holds it (points, sampled between them).

Independent numbers: a Hermite interpolant of degree d reproduces any polynomial of degree <= d
exactly from its values and derivatives at the two ends, so polynomials written out here (not by the
code under test) check the quintic, cubic and linear segments; the points of a paper reference must
equal the ROS-free simulation's reference values bit for bit.
"""
import numpy as np
import pytest

from vsc_ros import scenarios
from vsc_ros.core.reference import SampledTrajectory, reference_points

MS = 1_000_000


def polynomial(coefficients, t):
    """(p, p', p'') of sum c_i t^i, written out."""
    c = np.asarray(coefficients, dtype=float)
    powers = np.arange(len(c))
    p = sum(c[i] * t ** i for i in powers)
    v = sum(i * c[i] * t ** (i - 1) for i in powers if i >= 1)
    a = sum(i * (i - 1) * c[i] * t ** (i - 2) for i in powers if i >= 2)
    return p, v, a


def from_polynomials(polys, times_s, derivatives=2):
    values = [[polynomial(c, t) for c in polys] for t in times_s]
    positions = [[v[0] for v in row] for row in values]
    velocities = [[v[1] for v in row] for row in values] if derivatives >= 1 else None
    accelerations = [[v[2] for v in row] for row in values] if derivatives >= 2 else None
    times_ns = [int(round(t * 1e9)) for t in times_s]
    return SampledTrajectory(times_ns, positions, velocities, accelerations)


QUINTIC = [[0.3, -1.0, 2.0, 0.5, -4.0, 1.5], [1.0, 0.2, -0.7, 3.0, 0.1, -2.0]]


@pytest.mark.parametrize("degree,derivatives", [(5, 2), (3, 1), (1, 0)])
def test_segments_reproduce_polynomials_of_their_degree(degree, derivatives):
    polys = [c[: degree + 1] for c in QUINTIC]
    trajectory = from_polynomials(polys, [0.1, 0.35, 0.5], derivatives)
    for t in np.linspace(0.1, 0.5, 17):
        q, q_dot, q_ddot = trajectory.sample(int(round(t * 1e9)))
        t_exact = round(t * 1e9) / 1e9
        expected = [polynomial(c, t_exact) for c in polys]
        np.testing.assert_allclose(q, [e[0] for e in expected], rtol=1e-9, atol=1e-9)
        if derivatives >= 1:
            np.testing.assert_allclose(q_dot, [e[1] for e in expected], rtol=1e-7, atol=1e-7)
        if derivatives >= 2:
            np.testing.assert_allclose(q_ddot, [e[2] for e in expected], rtol=1e-6, atol=1e-6)


def test_a_quintic_is_not_reproduced_by_a_cubic():
    """The check above can fail: the cubic segment misses a quintic by far more than its tolerance."""
    trajectory = from_polynomials(QUINTIC, [0.1, 0.5], derivatives=1)
    q, _, _ = trajectory.sample(300 * MS)
    expected = [polynomial(c, 0.3)[0] for c in QUINTIC]
    assert np.max(np.abs(q - expected)) > 1e-3


# one segment of arbitrary end values (no polynomial behind them), h = 0.7 s, sampled at its midpoint
H = 0.7
Q0, V0, A0, Q1, V1, A1 = 0.3, -1.2, 2.5, 1.1, 0.4, -3.0


@pytest.mark.parametrize("derivatives,expected", [
    # quintic Hermite basis at s = 1/2 (H0 = 1 - 10 s^3 + 15 s^4 - 6 s^5 = 1/2, h H1 = h (s - 6 s^3 + 8 s^4
    # - 3 s^5) = 5 h / 32, h^2 H2 = h^2 (s^2 - 3 s^3 + 3 s^4 - s^5) / 2 = h^2 / 64, and their mirror images):
    # q = (q0 + q1) / 2 + 5 h (v0 - v1) / 32 + h^2 (a0 + a1) / 64,
    # q' = 15 (q1 - q0) / (8 h) - 7 (v0 + v1) / 16 + h (a1 - a0) / 32, q'' = 3 (v1 - v0) / (2 h) - (a0 + a1) / 4
    (2, ((Q0 + Q1) / 2 + 5 * H * (V0 - V1) / 32 + H ** 2 * (A0 + A1) / 64,
         15 * (Q1 - Q0) / (8 * H) - 7 * (V0 + V1) / 16 + H * (A1 - A0) / 32,
         3 * (V1 - V0) / (2 * H) - (A0 + A1) / 4)),
    # cubic Hermite at s = 1/2: q = (q0 + q1) / 2 + h (v0 - v1) / 8, q' = 3 (q1 - q0) / (2 h) - (v0 + v1) / 4,
    # q'' = (v1 - v0) / h
    (1, ((Q0 + Q1) / 2 + H * (V0 - V1) / 8, 3 * (Q1 - Q0) / (2 * H) - (V0 + V1) / 4, (V1 - V0) / H)),
    # linear: the mean, the chord's slope, no acceleration
    (0, ((Q0 + Q1) / 2, (Q1 - Q0) / H, 0.0)),
])
def test_midpoint_of_a_segment_by_the_hermite_basis(derivatives, expected):
    velocities = [[V0], [V1]] if derivatives >= 1 else None
    accelerations = [[A0], [A1]] if derivatives >= 2 else None
    trajectory = SampledTrajectory([0, int(H * 1e9)], [[Q0], [Q1]], velocities, accelerations)
    sampled = trajectory.sample(int(H * 1e9) // 2)
    np.testing.assert_allclose([float(v[0]) for v in sampled], expected, rtol=1e-12, atol=1e-12)


def test_exact_at_points_and_none_outside():
    positions = [[0.1, 0.2], [0.3, 0.4], [0.5, 0.7]]
    velocities = [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]
    accelerations = [[-1.0, 0.0], [0.0, 1.0], [2.0, 2.0]]
    trajectory = SampledTrajectory([0, MS, 2 * MS], positions, velocities, accelerations)
    for i, t in enumerate((0, MS, 2 * MS)):
        q, q_dot, q_ddot = trajectory.sample(t)
        assert q.tolist() == positions[i] and q_dot.tolist() == velocities[i]
        assert q_ddot.tolist() == accelerations[i]
    assert trajectory.sample(-1) is None and trajectory.sample(2 * MS + 1) is None
    assert trajectory.covers(0) and trajectory.covers(2 * MS) and not trajectory.covers(2 * MS + 1)


@pytest.mark.parametrize("scenario", ["tvsc_two_link", "ivsc_puma560"])
def test_points_equal_the_simulation_reference_bit_for_bit(scenario):
    scenario_ = scenarios.build(scenarios.load(scenario))
    period = scenario_.params["control_period"]
    samples, q, q_dot, q_ddot = reference_points(scenario_.reference, 990, 20, period)
    result = scenarios.run_simulation(scenario_, 1.01)
    np.testing.assert_array_equal(q, result.q_ref[990:1010])
    np.testing.assert_array_equal(q_dot, result.q_ref_dot[990:1010])
    trajectory = SampledTrajectory(samples * int(round(period * 1e9)), q, q_dot, q_ddot)
    for k in range(990, 1010):
        np.testing.assert_array_equal(trajectory.sample(k * 1_000_000)[0], result.q_ref[k])


def test_splice_replaces_from_the_newer_first_point_on():
    old = SampledTrajectory([0, MS, 2 * MS, 3 * MS], [[0.0], [1.0], [2.0], [3.0]], [[0.0]] * 4, [[0.0]] * 4)
    new = SampledTrajectory([2 * MS, 4 * MS], [[20.0], [40.0]], [[0.0]] * 2, [[0.0]] * 2)
    spliced = old.spliced(new)
    assert spliced.times_ns.tolist() == [0, MS, 2 * MS, 4 * MS]
    assert spliced.positions[:, 0].tolist() == [0.0, 1.0, 20.0, 40.0]
    assert spliced.sample(3 * MS) is not None and spliced.sample(3 * MS)[0][0] != 3.0
    earlier = SampledTrajectory([-MS], [[9.0]])
    assert old.spliced(earlier) is earlier   # starts before everything: replaces it all
    trimmed = spliced.dropped_before(int(1.5 * MS))
    assert trimmed.times_ns.tolist() == [MS, 2 * MS, 4 * MS]   # keeps the point just before


@pytest.mark.parametrize("times,positions,velocities,message", [
    ([0, 2, 1], [[0.0]] * 3, None, "increase strictly"),
    ([0, 1, 1], [[0.0]] * 3, None, "increase strictly"),
    ([0, 1], [[0.0], [float("nan")]], None, "positions of point 1 contain NaN"),
    ([0, 1], [[0.0], [1.0]], [[0.0], [float("inf")]], "velocities of point 1 contain NaN or Inf"),
    ([0, 1], [[0.0], [1.0]], [[0.0, 1.0], [0.0, 1.0]], "velocities must have the shape"),
    ([0, 1, 2], [[0.0], [1.0]], None, "positions must be"),
    ([], [], None, "positions must be"),
])
def test_invalid_points_are_refused_with_the_reason(times, positions, velocities, message):
    with pytest.raises(ValueError, match=message):
        SampledTrajectory(times, positions, velocities)
