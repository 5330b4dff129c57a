"""Where a realtime run's missed periods went, from the bag alone: per stale period, which leg was late.

The plant stamps state k with its tick's wall time t_k = t_0 + k Ts (``plant_sim``'s report says how well:
``t0_offset_us``) and applies over period k the command stamped t_k if it came before the next tick, t_k + Ts
(:mod:`vsc_ros.analysis.fresh_periods` tells which periods had it). The recorder subscribes to both topics beside
the controller and the plant, so its receive times (a bag's log times are the middleware's reception timestamps)
stand for theirs: a state's log time for when the controller could take it, a command's for when the plant could.
Two legs per period k:

- out, a_k = (state k's log time) - t_k: the plant's tick lateness, its step, and the state's delivery;
- answer, b_k = (the first command of stamp t_k's log time) - (state k's log time): the controller's wake-up,
  its callback and the command's delivery.

A stale period (a state went out, no fresh command) is one of:

- ``unanswered``: no command of its stamp in the bag (the controller answered a newer state first, or the answer
  was lost);
- ``plant_or_state_late`` / ``controller_late``: the command came after t_k + Ts by the recorder's clock, and the
  leg named was the one longer than its median over the fresh periods by more;
- ``in_time_for_the_recorder``: the command reached the recorder before t_k + Ts, yet not the plant in time (its
  delivery to the plant, or the plant's own take of it, was the late part; the recorder cannot see which).

Skipped periods (no state: the plant's loop overran) are counted apart, as ``skipped``. Ambiguous verdicts
(:class:`~vsc_ros.analysis.fresh_periods.FreshPeriods`) are taken as they were decided.
"""
from __future__ import annotations

import numpy as np

from vsc_ros.analysis.fresh_periods import FreshPeriods
from vsc_ros.analysis.recorded import Recorded

#: the classes of a stale period, in the order they are reported
CAUSES = ("controller_late", "plant_or_state_late", "unanswered", "in_time_for_the_recorder")


def _median_us(values) -> float | None:
    return float(np.median(values)) / 1e3 if len(values) else None


def miss_causes(recorded: Recorded, verdict: FreshPeriods) -> dict:
    """Counts of the stale periods by cause (:data:`CAUSES`), ``skipped``, the legs' medians (us) over the fresh
    and over the stale periods, and the ``worst`` five stale periods by answer time (k, a_k, b_k in us)."""
    counts = dict.fromkeys(CAUSES, 0)
    legs = {"fresh": ([], []), "stale": ([], [])}
    stale_periods = []
    for k in np.flatnonzero(verdict.with_state):
        stamp = verdict.start_ns + int(k) * verdict.period_ns
        state_log = recorded.state_log_ns.get(stamp)
        commands = recorded.commands.get(stamp)
        if state_log is None:
            continue
        if not commands:
            if not verdict.fresh[k]:
                counts["unanswered"] += 1
            continue
        out, answer = state_log - stamp, min(log for _msg, log in commands) - state_log
        kind = "fresh" if verdict.fresh[k] else "stale"
        legs[kind][0].append(out)
        legs[kind][1].append(answer)
        if kind == "stale":
            stale_periods.append((int(k), out, answer))
    usual_out, usual_answer = (float(np.median(v)) if v else 0.0 for v in legs["fresh"])
    for _k, out, answer in stale_periods:
        if out + answer <= verdict.period_ns:
            counts["in_time_for_the_recorder"] += 1
        elif answer - usual_answer >= out - usual_out:
            counts["controller_late"] += 1
        else:
            counts["plant_or_state_late"] += 1
    worst = sorted(stale_periods, key=lambda p: p[1] + p[2], reverse=True)[:5]
    return {"stale": int(np.count_nonzero(verdict.with_state & ~verdict.fresh)), **counts,
            "skipped": int(np.count_nonzero(~verdict.with_state)),
            "out_leg_p50_us": {kind: _median_us(v[0]) for kind, v in legs.items()},
            "answer_leg_p50_us": {kind: _median_us(v[1]) for kind, v in legs.items()},
            "worst": [{"period": k, "out_us": out / 1e3, "answer_us": answer / 1e3} for k, out, answer in worst]}


def miss_causes_text(causes: dict) -> str:
    """One line: the stale periods by cause, the skipped ones, and the legs' medians (counts may be a bench's
    medians over runs, so not whole)."""
    named = ", ".join(f"{causes[name]:g} {name.replace('_', ' ')}" for name in CAUSES if causes[name])

    def us(value):
        return "-" if value is None else f"{value:.0f}"

    out, answer = causes["out_leg_p50_us"], causes["answer_leg_p50_us"]
    return (f"missed periods: {causes['stale']:g} stale ({named or 'none'}), {causes['skipped']:g} skipped (plant "
            f"overruns); legs p50 fresh / stale: state out {us(out['fresh'])} / {us(out['stale'])} us, "
            f"answer {us(answer['fresh'])} / {us(answer['stale'])} us")
