"""Which joints the TVSC tables span by default: those M(q) and h + g really depend on, found from the model.

paper 000 tabulates tau* = h(q, q_dot) + g(q) - M(q) C q_dot and mu* = M(q) (9) over the joint angles the
dynamics depend on. For a serial arm M(q) never depends on the first joint (turning the whole arm about
joint 1's axis leaves its kinetic energy unchanged) and g(q) does not when that axis is vertical; the wrist
joints usually change M by a little. Rather than read that off the axes, :func:`joint_influence` measures it
on the model: at ``samples`` random states (each joint uniform in its position limits, or the circle), one
joint is moved to another random angle and the largest change of any entry of mu* and tau* (at the tables'
mean velocity) is kept, relative to the largest entry seen. :func:`table_joints` keeps the joints whose
relative change reaches ``tolerance``; a joint below it is held at 0 deg in the tables, and the look-up error
that costs is what ``vsc-ros table --stats`` measures.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["EXACT", "joint_influence", "table_joints"]

#: a relative change below this is rounding, not a dependence
EXACT = 1e-9


def _ranges(model) -> tuple[np.ndarray, np.ndarray]:
    n = model.n_joints
    lower, upper = np.full(n, -math.pi), np.full(n, math.pi)
    pin_model = getattr(model, "model", None)
    if pin_model is not None:
        lo, hi = np.array(pin_model.lowerPositionLimit[:n]), np.array(pin_model.upperPositionLimit[:n])
        ok = (np.abs(lo) < 1e6) & (np.abs(hi) < 1e6) & (hi > lo)   # Pinocchio's unset limits are +/-DBL_MAX
        lower[ok], upper[ok] = lo[ok], np.minimum(hi[ok], lo[ok] + 2 * math.pi)
    return lower, upper


def joint_influence(model, c, mean_velocity, samples: int = 48, seed: int = 0) -> dict:
    """Per joint, the largest change of mu* and of tau* (9) when that joint alone moves, relative to the
    largest |entry| of each seen (``mu``, ``tau``: (n,) arrays), the absolute changes (``mu_abs`` kg m^2,
    ``tau_abs`` N m), and the largest row sum of |M^-1 (M(q') - M(q))| (``row_sum_11``: what that change does to
    paper 000's condition (11), where every row counts relative to its own joint's inertia)."""
    n = model.n_joints
    c = np.broadcast_to(np.asarray(c, dtype=float), (n,))
    velocity = np.broadcast_to(np.asarray(mean_velocity, dtype=float), (n,))
    lower, upper = _ranges(model)
    rng = np.random.default_rng(seed)

    def terms(q):
        inertia = model.mass_matrix(q)
        return inertia, model.bias(q, velocity) - inertia @ (c * velocity)

    mu_change, tau_change, row_sum = np.zeros(n), np.zeros(n), np.zeros(n)
    mu_scale = tau_scale = 0.0
    for _ in range(samples):
        q = rng.uniform(lower, upper)
        inertia, tau = terms(q)
        inverse = np.linalg.inv(inertia)
        mu_scale, tau_scale = max(mu_scale, np.abs(inertia).max()), max(tau_scale, np.abs(tau).max())
        for j in range(n):
            moved = q.copy()
            moved[j] = rng.uniform(lower[j], upper[j])
            other_inertia, other_tau = terms(moved)
            mu_change[j] = max(mu_change[j], np.abs(other_inertia - inertia).max())
            tau_change[j] = max(tau_change[j], np.abs(other_tau - tau).max())
            row_sum[j] = max(row_sum[j], np.abs(inverse @ (other_inertia - inertia)).sum(axis=1).max())
    return {"mu": mu_change / (mu_scale or 1.0), "tau": tau_change / (tau_scale or 1.0),
            "mu_abs": mu_change, "tau_abs": tau_change, "row_sum_11": row_sum}


def table_joints(model, c, mean_velocity, tolerance: float = 0.01) -> tuple[tuple[int, ...], dict]:
    """The joints whose relative influence on mu* or tau* reaches ``tolerance`` (at least one joint), and the
    influences (:func:`joint_influence`)."""
    influence = joint_influence(model, c, mean_velocity)
    strength = np.maximum(influence["mu"], influence["tau"])
    chosen = tuple(int(j) for j in np.flatnonzero(strength >= max(tolerance, EXACT)))
    return (chosen or (int(np.argmax(strength)),)), influence


#: the most cells the default representation takes (about 12 s to build at the ~35,000 cells/s measured for the
#: UR5 on this 2-core machine under load, 180 MB for a 7-joint arm's 56 floats a cell)
DEFAULT_CELLS_BUDGET = 400_000


def _axis_grid(lo_deg: float, hi_deg: float, step_deg: float) -> np.ndarray:
    points = max(2, int(math.ceil((hi_deg - lo_deg) / step_deg - 1e-9)) + 1)
    return np.radians(lo_deg + step_deg * np.arange(points))


def default_grids(model, c, mean_velocity, step_deg: float, range_deg, tolerance: float = 0.01,
                  budget: int = DEFAULT_CELLS_BUDGET) -> tuple[tuple[int, ...], list[np.ndarray], dict]:
    """The default representation: the axes (:func:`table_joints`), each over ``range_deg`` cut to the joint's
    position limits, every ``step_deg``; while the grid has more than ``budget`` cells the step of the axis whose
    estimated look-up error (its joint's influence on (11) x step) grows least is doubled. Returns the axes, their grids
    (rad) and what was chosen and why (``influence``, ``steps_deg``, ``left_out``)."""
    axes, influence = table_joints(model, c, mean_velocity, tolerance)
    lower, upper = _ranges(model)
    lo, hi = (float(v) for v in range_deg)
    spans = []
    for a in axes:
        if upper[a] - lower[a] >= 2 * math.pi - 1e-9:   # a joint that turns all the way round: the circle
            spans.append((lo, hi))
        else:   # inside the joint's limits, on multiples of the step (outside them the edge answers)
            spans.append((max(lo, step_deg * math.floor(math.degrees(lower[a]) / step_deg)),
                          min(hi, step_deg * math.ceil(math.degrees(upper[a]) / step_deg))))
    steps = [float(step_deg)] * len(axes)
    strength = np.maximum(influence["mu"], influence["tau"])

    def cells():
        return math.prod(len(_axis_grid(s[0], s[1], st)) for s, st in zip(spans, steps))

    # the look-up error an axis adds grows with its step and with what its joint does to (11): coarsen the axis
    # whose (11) influence x doubled step is least (a wrist joint changes a small inertia by a large share)
    weight = influence["row_sum_11"]
    while cells() > budget:
        growable = [i for i, (s, st) in enumerate(zip(spans, steps)) if 2 * st <= s[1] - s[0]]
        if not growable:
            break
        i = min(growable, key=lambda i: (weight[axes[i]] * 2 * steps[i], -i))
        steps[i] *= 2
    grids = [_axis_grid(s[0], s[1], st) for s, st in zip(spans, steps)]
    left_out = [j for j in range(model.n_joints) if j not in axes]
    return axes, grids, {"influence": strength.tolist(), "steps_deg": steps, "left_out": left_out,
                         "tolerance": tolerance}


def lookup_accuracy(tables, model, interpolation: str = "nearest", samples: int = 2000, seed: int = 1,
                    states=None) -> dict:
    """How well the tables stand for the nominal ``model`` at ``samples`` random states (every joint uniform in
    its position limits, or the circle; the velocity the tables assume): the worst |mu^ - M(q)| entry (kg m^2)
    and relative to the largest |M| entry, the worst |tau~ - tau*| (N m), and eps = 1 - max_i sum_j
    |[(mu*)^-1 (mu^ - mu*)]_ij| of paper 000's condition (11) (eps > 0: the condition holds at every state
    drawn; :func:`vsc_ros.core.control.conditions.tvsc_terms`). ``states``: these joint angles (S, n) instead."""
    from vsc_ros.core.control.conditions import tvsc_terms

    lower, upper = _ranges(model)
    q = (np.random.default_rng(seed).uniform(lower, upper, (samples, model.n_joints)) if states is None
         else np.asarray(states, dtype=float))
    samples = len(q)
    velocity = np.broadcast_to(tables.mean_velocity, q.shape)
    tau_hat, mu_hat = zip(*(tables.lookup(row, interpolation) for row in q))
    tau_hat, mu_hat = np.array(tau_hat), np.array(mu_hat)
    inertia = np.array([model.mass_matrix(row) for row in q])
    tau_star = np.array([model.bias(row, v) - m @ (tables.c * v) for row, v, m in zip(q, velocity, inertia)])
    terms = tvsc_terms(model, tau_hat, mu_hat, q, velocity, tables.c, np.zeros_like(q))
    mu_error = np.abs(mu_hat - inertia).max()
    return {"samples": samples, "interpolation": interpolation, "mu_error_max": float(mu_error),
            "mu_error_relative": float(mu_error / np.abs(inertia).max()),
            "tau_error_max": float(np.abs(tau_hat - tau_star).max()),
            "epsilon_11": float(1.0 - terms["row_sum"].max())}
