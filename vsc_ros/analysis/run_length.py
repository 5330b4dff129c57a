"""Whether a bag holds its run to the end: the recorded states against the periods its ``run_info`` announced.

A run of duration D and control period Ts has N = D / Ts periods, k = 0 .. N - 1, period k's state stamped
t_0 + k Ts (``run_info``'s ``start_time_ns``; 0 in lockstep, whose stamps are simulated time). A bag whose last
state is period K - 1 < N - 1 ended early (a loop, plant or recorder that died, a run stopped by hand): its
metrics describe K periods, not the run. ``vsc-ros analyze`` says so in one warning and counts it as degraded
(:class:`vsc_ros.ros.health.RunHealth`, exit status 3 unless ``--allow-degraded``). Realtime may lose the last
periods to an overrun of the loop (skipped: no state) as it lost others before, so there the periods missing at
the end make an early end only beyond :data:`REALTIME_END_SLACK` and twice the longest run of periods missing
inside the bag (a loaded machine's overruns: 48 periods at the end of a 1.5 s run at load 11 here, with longer
gaps before; a dead loop's end is thousands).
"""
from __future__ import annotations

import math

import numpy as np

#: realtime: periods missing at the end of a bag that are still a run to its end (a late last tick skips them)
REALTIME_END_SLACK = 10
_DAY_NS = 86_400 * 1_000_000_000


def short_bag(stamps_ns, params: dict) -> dict | None:
    """``{"recorded": K, "periods": N, "end_s", "duration_s"}`` when the bag's states stop before the run's
    last period, else None (also when ``run_info`` lacks the duration or period, or no state was recorded).

    ``stamps_ns``: the header stamps of every recorded state (any order)."""
    try:
        duration, period = float(params["duration"]), float(params["control_period"])
    except (KeyError, TypeError, ValueError):
        return None
    if not stamps_ns or not (math.isfinite(duration) and math.isfinite(period) and period > 0):
        return None
    periods = int(round(duration / period))
    first = min(stamps_ns)
    start = params.get("start_time_ns")
    if start is None:
        start = 0 if first < _DAY_NS else first
    k = np.unique(np.rint((np.asarray(list(stamps_ns), dtype=np.float64) - int(start)) / (period * 1e9)))
    recorded = int(k[-1]) + 1   # periods up to the last state
    slack = 0
    if params.get("mode") == "realtime":
        inside = int((np.diff(k) - 1).max()) if k.size > 1 else 0
        slack = max(REALTIME_END_SLACK, 2 * inside)
    if recorded >= periods - slack:
        return None
    return {"recorded": recorded, "periods": periods, "end_s": (recorded - 1) * period, "duration_s": duration}


def short_bag_text(short: dict) -> str:
    """The warning (and the degraded reason) for :func:`short_bag`'s answer."""
    return (f"the bag ends early: its states stop at period {short['recorded']} of the run's {short['periods']} "
            f"(t = {short['end_s']:.3f} s of {short['duration_s']:g} s, run_info's duration / control_period)")
