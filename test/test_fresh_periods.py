"""The one fresh-period rule (:mod:`vsc_ros.analysis.fresh_periods`) on a run worked by hand: five 1 ms periods
from t_0 = 10 ms, effort limit 5 N m on joint1, each period's verdict given here from the rule's own words."""
from __future__ import annotations

from types import SimpleNamespace

from vsc_ros.analysis.fresh_periods import fresh_periods
from vsc_ros.analysis.recorded import Recorded

MS = 1_000_000
T0 = 10 * MS
JOINTS = ("joint1", "joint2")
PARAMS = {"control_period": 0.001, "duration": 0.005, "start_time_ns": T0, "plant.effort_limit": [5.0, 0.0]}


def msg(effort, names=JOINTS):
    return SimpleNamespace(name=list(names), effort=[float(e) for e in effort])


def run() -> Recorded:
    """States at periods 0, 1, 2 and 4 (3 skipped); each state's effort is what the plant applied over the period
    before. Receive times (ns) are the recorder's."""
    recorded = Recorded()
    applied_before = {0: [0, 0], 1: [5, 1], 2: [5, 1], 4: [2, 2]}
    for k, effort in applied_before.items():
        recorded.states[T0 + k * MS] = msg(effort)
        recorded.state_log_ns[T0 + k * MS] = T0 + k * MS + 100
    recorded.applied[T0 + 4 * MS] = msg([0, 0])   # the last period's applied effort (~/applied_effort)
    recorded.commands = {
        # period 0: the command 7 N m was clipped to the limit 5 and applied (the next state says 5): fresh
        T0: [(msg([7, 1]), T0 + 50)],
        # period 1: two commands of its stamp (a pair around a takeover); the second equals what was applied over
        # it (the state at 2 says 5, 1), but so would a miss have applied (period 0's effort, in the state at 1):
        # ambiguous, and the recorder got it after the state at 2: stale
        T0 + MS: [(msg([3, 3]), T0 + MS + 10), (msg([5, 1]), T0 + 2 * MS + 200)],
        # period 2: applied over it is the skipped period 3's state-less stretch, i.e. the state at 4 says 2, 2:
        # the command 2, 2 equals it and nothing a miss would apply: fresh, whatever the receive order
        T0 + 2 * MS: [(msg([2, 2], names=("joint2", "joint1")), T0 + 9 * MS)],
        # period 4 (the last): its applied effort is ~/applied_effort's 0, 0; a zero command is ambiguous and was
        # received before any next state (there is none): fresh, and a zero one
        T0 + 4 * MS: [(msg([0, 0]), T0 + 4 * MS + 50)],
    }
    return recorded


def test_each_period_gets_the_verdict_of_the_rule():
    verdict = fresh_periods(run(), PARAMS, JOINTS)
    assert verdict.steps == 5 and verdict.start_ns == T0 and verdict.period_ns == MS
    assert verdict.with_state.tolist() == [True, True, True, False, True]
    assert verdict.fresh.tolist() == [True, False, True, False, True]
    assert verdict.ambiguous.tolist() == [False, True, False, False, True]
    assert verdict.zero_fresh == 1
    assert verdict.counts() == {"steps": 5, "fresh_periods": 3, "stale_periods": 1, "skipped_periods": 1,
                                "fresh_command_ratio": 0.6, "deadline_miss_ratio": 0.2, "skipped_ratio": 0.2,
                                "ambiguous_periods": 2}


def test_an_ambiguous_command_received_before_the_next_state_is_fresh_and_a_missing_t0_gives_none():
    recorded = run()
    (older, _), (newer, _) = recorded.commands[T0 + MS]
    recorded.commands[T0 + MS] = [(older, T0 + MS + 10), (newer, T0 + MS + 20)]   # before the state at 2
    assert fresh_periods(recorded, PARAMS, JOINTS).fresh.tolist() == [True, True, True, False, True]
    assert fresh_periods(recorded, {**PARAMS, "start_time_ns": None}, JOINTS) is None
