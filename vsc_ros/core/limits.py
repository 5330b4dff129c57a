"""Joint limits as a real drive has them, and what a run did against them.

A URDF's ``<limit effort= velocity= lower= upper=>`` (Pinocchio's ``effortLimit``, ``velocityLimit``,
``lowerPositionLimit``, ``upperPositionLimit``) are what a ``JointGroupEffortController`` behind a real driver
would enforce on effort (the driver saturates: |tau_i| <= effort_i) and what a safety controller watches on
velocity and position. :class:`JointLimits` holds them per joint, ``inf`` (or -inf/inf) where there is none;
:func:`limit_report` says, from a run's sampled q, q_dot and applied effort, which share of the periods each
joint spent at its effort limit and whether (when first, how many periods) its velocity or position limits
were crossed. The same function reads a simulation and a recorded bag, so ``simulate`` and ``analyze`` agree.

ROS-free: numpy only.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: a limit at or above this is "no limit" (Pinocchio's unset value is DBL_MAX)
UNSET = 1e300
#: |tau| within this relative distance of the limit counts as saturated (the clip returns the limit itself)
AT_LIMIT_RTOL = 1e-12


def _finite_or_inf(values, n: int, fill: float) -> np.ndarray:
    array = np.broadcast_to(np.asarray(values, dtype=float), (n,)).copy()
    array[~np.isfinite(array) | (np.abs(array) >= UNSET)] = fill
    return array


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits; ``inf`` effort/velocity or infinite position bounds where the joint has none.

    ``source`` says where they come from (a URDF, ``plant.effort_limit``), for the summary line.
    """

    effort: np.ndarray
    velocity: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    source: str = ""

    @classmethod
    def none(cls, n: int, source: str = "") -> "JointLimits":
        inf = np.full(n, np.inf)
        return cls(inf, inf.copy(), -inf, inf.copy(), source)

    @classmethod
    def of_model(cls, model, source: str = "") -> "JointLimits":
        """A Pinocchio model's limits (one-coordinate joints); 0 or unset effort/velocity = none; lower >= upper
        (URDF ``continuous``, or placeholders written as 0 0) = no position limit."""
        n = model.nv
        effort = _finite_or_inf(model.effortLimit, n, np.inf)
        effort[effort <= 0] = np.inf
        velocity = _finite_or_inf(model.velocityLimit, n, np.inf)
        velocity[velocity <= 0] = np.inf
        lower = _finite_or_inf(model.lowerPositionLimit[:n], n, -np.inf)
        upper = _finite_or_inf(model.upperPositionLimit[:n], n, np.inf)
        none = lower >= upper
        lower[none], upper[none] = -np.inf, np.inf
        return cls(effort, velocity, lower, upper, source)

    def with_effort(self, effort) -> "JointLimits":
        return JointLimits(np.asarray(effort, dtype=float), self.velocity, self.lower, self.upper, self.source)

    @property
    def any(self) -> bool:
        return bool(np.isfinite(self.effort).any() or np.isfinite(self.velocity).any()
                    or np.isfinite(self.lower).any() or np.isfinite(self.upper).any())


def _crossings(beyond: np.ndarray, t: np.ndarray) -> tuple[int, float | None]:
    count = int(np.count_nonzero(beyond))
    return count, (float(t[np.argmax(beyond)]) if count else None)


def limit_report(joint_names, t, q, q_dot, effort, limits: JointLimits) -> dict:
    """What a run (arrays (N, n)) did against ``limits``.

    Per joint: ``effort_limit`` (N m, None: none), ``saturated_share`` (the share of periods whose applied
    effort is at the limit, |tau_i| >= effort_i (1 - 1e-12); None without a limit), and for velocity and
    position the periods beyond the limit and the first such sample time (NaN velocities, a bag's states
    without one, are not counted). ``any_limits``: whether the arm has any limit at all.
    """
    t = np.asarray(t, dtype=float)
    q, effort = np.asarray(q, dtype=float), np.abs(np.asarray(effort, dtype=float))
    speed = np.abs(np.asarray(q_dot, dtype=float))
    rows = []
    with np.errstate(invalid="ignore"):
        for j, name in enumerate(joint_names):
            e_lim, v_lim = float(limits.effort[j]), float(limits.velocity[j])
            saturated = effort[:, j] >= e_lim * (1 - AT_LIMIT_RTOL) if np.isfinite(e_lim) else None
            v_count, v_first = _crossings(speed[:, j] > v_lim, t)
            p_count, p_first = _crossings((q[:, j] < limits.lower[j]) | (q[:, j] > limits.upper[j]), t)
            rows.append({
                "name": name,
                "effort_limit": e_lim if np.isfinite(e_lim) else None,
                "saturated_share": None if saturated is None else float(np.mean(saturated)) if len(t) else 0.0,
                "peak_over_limit": (float(effort[:, j].max() / e_lim) if np.isfinite(e_lim) and len(t) else None),
                "velocity_limit": v_lim if np.isfinite(v_lim) else None,
                "velocity_exceeded_periods": v_count, "velocity_first_exceeded_s": v_first,
                "position_limits": [float(limits.lower[j]) if np.isfinite(limits.lower[j]) else None,
                                    float(limits.upper[j]) if np.isfinite(limits.upper[j]) else None],
                "position_exceeded_periods": p_count, "position_first_exceeded_s": p_first,
            })
    return {"source": limits.source, "any_limits": limits.any, "joints": rows}


def limit_lines(report: dict) -> list[str]:
    """The summary's lines for :func:`limit_report`: one when there is nothing to say."""
    if not report["any_limits"]:
        return [f"limits: none ({report['source'] or 'the arm has no effort, velocity or position limits'})"]
    rows = report["joints"]
    effort = [r for r in rows if r["effort_limit"] is not None]
    saturated = [r for r in effort if r["saturated_share"]]
    if not effort:
        said = "no effort limits"
    elif saturated:
        said = "effort saturated " + ", ".join(f"{r['name']} {100 * r['saturated_share']:.2f}%"
                                               for r in saturated) + " of the periods"
    else:
        said = "effort limits never reached"
    lines = [f"limits ({report['source']}): {said}"]
    for kind in ("velocity", "position"):
        crossed = [r for r in rows if r[f"{kind}_exceeded_periods"]]
        if crossed:
            lines.append(f"limits: {kind} limit crossed: " + "; ".join(
                f"{r['name']} in {r[f'{kind}_exceeded_periods']} periods from t = "
                f"{r[f'{kind}_first_exceeded_s']:.3f} s" for r in crossed))
    return lines
