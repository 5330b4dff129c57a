"""Whether a run was controlled: the one verdict "degraded" for ``vsc-ros run`` and ``vsc-ros analyze``.

A run ends "degraded" (exit status :data:`DEGRADED_EXIT`, one line naming the reasons) when it was not
controlled for part of it although it ran to its end: states the controller had no reference for (it
gave them its stale action), samples at zero effort on every joint after the first command (a fail-safe:
the controller's on stale state, the plant's after its command timeout; before the first command the arm
rests at the start), or a share of periods with a fresh command far below normal
(:data:`FRESH_SHARE_FLOOR`; realtime only, lockstep waits for every command). ``vsc-ros analyze`` and a
recorded ``vsc-ros run`` take the counts from the bag (:meth:`vsc_ros.analysis.run_data.RunData.health`),
so both judge a run alike; a run without a bag from the nodes' shutdown reports (:func:`from_reports`).
rclpy-free.
"""
from __future__ import annotations

from dataclasses import dataclass

def period_counts(steps: int, fresh: int, stale: int, skipped: int) -> dict:
    """THE timing figures of a realtime loop, one definition for the plant's report, ``vsc-ros run``,
    ``bench ros``, ``bench soak`` and ``vsc-ros analyze`` (from the bag:
    :func:`vsc_ros.analysis.fresh_periods.fresh_periods`).

    Every control period is one of three: **fresh** (the effort applied over it was computed from the state
    published at its start), **stale** (a state went out, its command was not there by the next tick: a
    deadline miss; the plant applied an older command, or its timeout action) or **skipped** (the loop overran:
    no state at its start, the arm went on under the effort it had). ``fresh_command_ratio`` = fresh / steps;
    skipped periods count as not fresh.
    """
    def ratio(count):
        return count / steps if steps else 0.0

    return {"fresh_periods": fresh, "stale_periods": stale, "skipped_periods": skipped,
            "fresh_command_ratio": ratio(fresh), "deadline_miss_ratio": ratio(stale),
            "skipped_ratio": ratio(skipped)}


#: exit status of a run (or an analysed bag) that ran to its end but was degraded
DEGRADED_EXIT = 3
#: below this share of periods with a fresh command, a realtime run is degraded (normal here: 65-100 %
#: on a loaded 2-core machine, measured with vsc-ros run --mode realtime; a graph whose controller is
#: gone or starved is far below)
FRESH_SHARE_FLOOR = 0.5


@dataclass
class RunHealth:
    steps: int                        # control periods of the run
    uncovered_states: int = 0         # states without a reference, beyond the start
    zeroed_after_start: int = 0       # zero-effort samples after the first command
    fresh_commands: int | None = None  # fresh periods (:func:`period_counts`); None: not known
    ended_early: str | None = None     # the bag stops before the run's last period (analysis.run_length)

    def reasons(self) -> list[str]:
        """Why the run was degraded, one phrase each; empty: it was controlled throughout."""
        found = [self.ended_early] if self.ended_early else []
        if self.uncovered_states:
            found.append(f"{self.uncovered_states} state(s) had no reference (the controller's stale action)")
        if self.zeroed_after_start:
            found.append(f"{self.zeroed_after_start} sample(s) at zero effort on every joint after the first command "
                         f"(a fail-safe: stale state, or no command for the command timeout)")
        if self.steps and self.fresh_commands is not None and self.fresh_commands / self.steps < FRESH_SHARE_FLOOR:
            found.append(f"only {self.fresh_commands / self.steps:.0%} of the periods had a fresh command "
                         f"(below {FRESH_SHARE_FLOOR:.0%})")
        return found


def degraded_line(source: str, health: RunHealth) -> str | None:
    """The one line saying a run was degraded and why, or None when it was not."""
    reasons = health.reasons()
    if not reasons:
        return None
    return f"{source}: degraded run: {'; '.join(reasons)} (exit status {DEGRADED_EXIT}; --allow-degraded accepts it)"


def from_reports(reports: dict, plant: str = "plant_sim") -> RunHealth:
    """The counts of the nodes' shutdown reports (node -> report, :mod:`vsc_ros.ros.protocol`)."""
    plant_report = reports.get(plant, {})
    timing = plant_report.get("timing", {})
    steps = int(timing.get("steps", 0))
    uncovered = 0
    for report in reports.values():
        missed = report.get("reference_not_covering") or {}
        uncovered += int(missed.get("before_start", 0)) + int(missed.get("after_end", 0))
    zeroed = (int(plant_report.get("zero_effort_samples", 0))
              - int(plant_report.get("zero_effort_before_first_command", 0)))
    fresh = None
    if timing.get("mode") == "realtime" and steps and "fresh_periods" in timing:
        fresh = int(timing["fresh_periods"])
    return RunHealth(steps, uncovered, zeroed, fresh)
