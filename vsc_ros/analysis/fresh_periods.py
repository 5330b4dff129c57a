"""Which periods of a recorded run had a fresh command, from the bag alone: THE rule, one function for the run's
``periods`` (:func:`vsc_ros.analysis.run_data.load_run`, ``vsc-ros run`` / ``vsc-ros analyze``) and its command
stream (:mod:`vsc_ros.analysis.command_stream`, ``vsc-ros bench faults``).

The run's periods: ``duration / control_period`` from ``run_info``, period k starting at t_0 + k Ts (t_0 its
``start_time_ns``). A period without a ``joint_states`` of its stamp was skipped. A period with one was fresh
when a command stamped like that state (the state it answers) is the effort the plant applied over it (within
the effort limits: the plant clips): the ``effort`` of the next state (the effort applied over the period
before it), for the last state the last ``applied_effort``. Otherwise it was stale (the plant applied an older
command or its timeout action). Bit-for-bit comparison (CDR doubles). Every command of the stamp counts (a
hot-standby pair's two controllers may both answer a state around a takeover). Where that cannot tell (the
command equals what a miss would have applied too: zero, the effort of the period before, or a command of the
previous state, as a controller's stale or saturated output can), the recorder's receive order decides: fresh
when it received the command before the next state. That order is the recorder's, not the plant's (composed,
one executor takes the recorder's copy of a command before the plant's), so such periods are flagged too
(``ambiguous``): the plant's own fresh count is within that many of this one, equal without them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsc_ros.analysis.recorded import Recorded, in_order
from vsc_ros.ros.health import period_counts


@dataclass
class FreshPeriods:
    """Per period k of a run (t_0 + k Ts): whether a state went out at its start, whether it had a fresh command,
    and whether that verdict took the recorder's receive order."""

    start_ns: int
    period_ns: int
    steps: int
    with_state: np.ndarray   # (steps,) bool: else skipped
    fresh: np.ndarray        # (steps,) bool
    ambiguous: np.ndarray    # (steps,) bool
    zero_fresh: int = 0      # fresh periods whose command and applied effort are both zero

    def counts(self) -> dict:
        """:func:`vsc_ros.ros.health.period_counts` with ``steps`` and ``ambiguous_periods``."""
        states, fresh = int(np.count_nonzero(self.with_state)), int(np.count_nonzero(self.fresh))
        return {"steps": self.steps, **period_counts(self.steps, fresh, states - fresh, self.steps - states),
                "ambiguous_periods": int(np.count_nonzero(self.ambiguous))}


def fresh_periods(recorded: Recorded, params: dict, joint_names) -> FreshPeriods | None:
    """The verdict of every period of the run ``recorded`` (its ``run_info`` parameters ``params``, joints
    ``joint_names``), or None where ``run_info`` lacks the period, the duration or t_0."""
    try:
        period_ns = int(round(float(params["control_period"]) * 1e9))
        steps = int(round(float(params["duration"]) / float(params["control_period"])))
        start = int(params["start_time_ns"])
    except (KeyError, TypeError, ValueError):
        return None
    n = len(joint_names)
    limits = np.asarray(params.get("plant.effort_limit") or [0.0] * n, dtype=float)
    limits = np.where(limits > 0, limits, np.inf) if limits.shape == (n,) else np.full(n, np.inf)

    def commanded(command) -> np.ndarray | None:
        """A command's effort as the plant applies it (clipped), None if it is not one per joint."""
        if len(command.effort) != n:
            return None
        return np.clip(in_order(command.name, command.effort, joint_names, "effort_command"), -limits, limits)

    end = start + steps * period_ns
    stamps = sorted(s for s in recorded.states if start <= s < end and (s - start) % period_ns == 0)
    last_applied = max(recorded.applied) if recorded.applied else None
    verdict = FreshPeriods(start, period_ns, steps, np.zeros(steps, bool), np.zeros(steps, bool),
                           np.zeros(steps, bool))
    for index, stamp in enumerate(stamps):
        k = (stamp - start) // period_ns
        verdict.with_state[k] = True
        commands = recorded.commands.get(stamp)
        if not commands:
            continue
        if index + 1 < len(stamps):
            after = recorded.states[stamps[index + 1]]
            applied, names = after.effort, after.name
        elif last_applied is not None and last_applied >= stamp:
            applied, names = recorded.applied[last_applied].effort, recorded.applied[last_applied].name
        else:
            continue
        if len(applied) != n:
            continue
        applied = in_order(names, applied, joint_names, "applied effort")
        matching = [(effort, received) for effort, received in ((commanded(c), t) for c, t in commands)
                    if effort is not None and np.array_equal(effort, applied)]
        if not matching:
            continue
        effort, received_ns = matching[0]   # the first received of the commands the plant applied
        state = recorded.states[stamp]
        misses = [commanded(c) for c, _ in recorded.commands.get(stamp - period_ns, ())]
        ambiguous = (not np.any(effort)
                     or (len(state.effort) == n
                         and np.array_equal(effort, in_order(state.name, state.effort, joint_names, "effort")))
                     or any(miss is not None and np.array_equal(effort, miss) for miss in misses))
        verdict.ambiguous[k] = ambiguous
        if ambiguous and index + 1 < len(stamps) and received_ns > recorded.state_log_ns[stamps[index + 1]]:
            continue
        verdict.fresh[k] = True
        verdict.zero_fresh += not np.any(effort)
    return verdict
