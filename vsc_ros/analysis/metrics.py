"""Per-joint metrics of a run, the same whether it comes from a simulation or a recorded bag.

* reaching time: first t with |sigma| <= boundary-layer width (0 when sigma starts inside it)
* settling time: end of the last interval with |e| > ``settle_tolerance`` (0 if there is none;
  ``None`` when |e| is still above the tolerance at the last sample: the joint never settled)
* final error: max |e| over the last ``final_window`` seconds
* effort total variation: sum_k |tau_k - tau_(k-1)|, a chattering measure
"""
from __future__ import annotations

import numpy as np

SETTLE_TOLERANCE_RAD = 0.01
FINAL_WINDOW_S = 0.5


def joint_metrics(joint_names, t, q, q_ref, effort, sliding_surface=None, boundary_layer=None,
                  settle_tolerance: float = SETTLE_TOLERANCE_RAD,
                  final_window: float = FINAL_WINDOW_S) -> list[dict]:
    """One dict per joint in the ``simulate --json`` schema. Arrays are (samples, joints)."""
    t = np.asarray(t, dtype=float)
    error = np.abs(np.asarray(q) - np.asarray(q_ref))
    effort = np.asarray(effort, dtype=float)
    if len(t) == 0:
        raise ValueError("no samples to compute metrics from")
    period = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    end_time = t[-1] + period
    final = t >= end_time - final_window - 1e-12
    rows = []
    for j, name in enumerate(joint_names):
        reaching = None
        if sliding_surface is not None and boundary_layer is not None:
            inside = np.nonzero(np.abs(sliding_surface[:, j]) <= boundary_layer[j])[0]
            reaching = float(t[inside[0]] - t[0]) if len(inside) else None
        outside = np.nonzero(error[:, j] > settle_tolerance)[0]
        if len(outside) == 0:
            settling = 0.0
        elif outside[-1] == len(t) - 1:
            settling = None  # still outside at the end: reporting the duration would read as "settled"
        else:
            last = outside[-1]
            settling = float(t[last + 1] - t[0])
        rows.append({
            "name": name,
            "reaching_time_s": reaching,
            "settling_time_s": settling,
            "final_abs_error_rad": float(error[final, j].max()),
            "rms_error_rad": float(np.sqrt(np.mean(error[:, j] ** 2))),
            "peak_abs_effort": float(np.abs(effort[:, j]).max()),
            "effort_total_variation": float(np.abs(np.diff(effort[:, j])).sum()),
        })
    return rows


def effort_step_at(t, effort, t_switch: float, window_s: float = 0.1) -> dict:
    """How bumpless a change at ``t_switch`` was: per joint, the step |tau_k - tau_(k-1)| at the first sample
    t_k >= ``t_switch`` against the largest period-to-period change |tau_i - tau_(i-1)| over the ``window_s``
    before it (t_switch - window_s <= t_i < t_k). Arrays are (samples, joints); N m."""
    t = np.asarray(t, dtype=float)
    effort = np.asarray(effort, dtype=float)
    k = int(np.searchsorted(t, t_switch - 1e-9))
    if not 0 < k < len(t):
        raise ValueError(f"no sample before and at t = {t_switch} s (the run spans {t[0]:.3f}-{t[-1]:.3f} s)")
    changes = np.abs(np.diff(effort, axis=0))   # changes[i - 1] = |tau_i - tau_(i-1)|
    before = [i for i in range(1, k) if t[i] >= t_switch - window_s - 1e-9]
    largest = changes[[i - 1 for i in before]].max(axis=0) if before else np.zeros(effort.shape[1])
    return {"t_s": float(t[k]), "effort_step_nm": changes[k - 1].tolist(), "largest_step_before_nm": largest.tolist(),
            "step_within_history": bool(np.all(changes[k - 1] <= largest + 1e-12))}


def result_metrics(result) -> list[dict]:
    """Metrics of a :class:`vsc_ros.core.simulation.SimulationResult`."""
    return joint_metrics(result.joint_names, result.t, result.q, result.q_ref, result.effort,
                         result.signals.get("sliding_surface"), result.boundary_layer)
