"""Where missed periods went (vsc_ros.analysis.miss_causes): a hand-made run with one period of each cause."""
from __future__ import annotations

import numpy as np

from vsc_ros.analysis.fresh_periods import FreshPeriods
from vsc_ros.analysis.miss_causes import CAUSES, miss_causes, miss_causes_text
from vsc_ros.analysis.recorded import Recorded

T0, TS, STEPS = 1_700_000_000_000_000_000, 1_000_000, 20
US = 1_000


def run_with_one_of_each():
    """20 periods of 1 ms; the usual legs: the state at the recorder 100 us after its tick, the answer 150 us
    after that. Period 3: the answer took 1,200 us (the controller); 5: the state came 1,100 us late (the
    plant); 7: no answer at all; 9: both legs usual (in time by the recorder's clock) and still stale; 15: no
    state (skipped)."""
    legs = {k: (100 * US, 150 * US) for k in range(STEPS)}
    legs[3], legs[5], legs[9] = (100 * US, 1_200 * US), (1_100 * US, 150 * US), (100 * US, 150 * US)
    recorded = Recorded()
    with_state, fresh = np.ones(STEPS, bool), np.ones(STEPS, bool)
    for k, (out, answer) in legs.items():
        stamp = T0 + k * TS
        if k == 15:
            with_state[k] = fresh[k] = False
            continue
        recorded.state_log_ns[stamp] = stamp + out
        if k != 7:
            recorded.commands[stamp] = [(None, stamp + out + answer), (None, stamp + out + answer + 5 * US)]
    for k in (3, 5, 7, 9):
        fresh[k] = False
    return recorded, FreshPeriods(T0, TS, STEPS, with_state, fresh, np.zeros(STEPS, bool))


def test_each_stale_period_is_put_in_its_cause_and_the_legs_are_the_hand_made_ones():
    causes = miss_causes(*run_with_one_of_each())
    assert {name: causes[name] for name in CAUSES} == {
        "controller_late": 1, "plant_or_state_late": 1, "unanswered": 1, "in_time_for_the_recorder": 1}
    assert causes["stale"] == 4 and causes["skipped"] == 1
    assert causes["out_leg_p50_us"]["fresh"] == 100 and causes["answer_leg_p50_us"]["fresh"] == 150
    # the stale periods with an answer: 3, 5, 9 -> out 100 / 1100 / 100, answer 1200 / 150 / 150 (the first command)
    assert causes["out_leg_p50_us"]["stale"] == 100 and causes["answer_leg_p50_us"]["stale"] == 150
    assert [w["period"] for w in causes["worst"]] == [3, 5, 9]
    assert causes["worst"][0] == {"period": 3, "out_us": 100.0, "answer_us": 1200.0}


def test_the_line_names_each_cause_with_its_count():
    line = miss_causes_text(miss_causes(*run_with_one_of_each()))
    assert line.startswith("missed periods: 4 stale (1 controller late, 1 plant or state late, 1 unanswered, "
                           "1 in time for the recorder), 1 skipped"), line
    assert "state out 100 / 100 us, answer 150 / 150 us" in line, line


def test_a_run_without_misses_says_none():
    recorded, verdict = run_with_one_of_each()
    verdict.fresh[:] = verdict.with_state[:] = True
    recorded.commands[T0 + 7 * TS] = [(None, T0 + 7 * TS + 250 * US)]
    recorded.state_log_ns[T0 + 15 * TS] = T0 + 15 * TS + 100 * US
    recorded.commands[T0 + 15 * TS] = [(None, T0 + 15 * TS + 250 * US)]
    causes = miss_causes(recorded, verdict)
    assert causes["stale"] == causes["skipped"] == 0 and causes["worst"] == []
    assert "0 stale (none), 0 skipped" in miss_causes_text(causes)
