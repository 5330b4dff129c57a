"""Whether a bag holds its run to the end (``vsc_ros.analysis.run_length``), on stamps computed by hand:
N = duration / control_period periods, period k stamped t_0 + k Ts."""
from vsc_ros.analysis.run_length import REALTIME_END_SLACK, short_bag, short_bag_text

MS = 1_000_000
LOCKSTEP = {"duration": 1.0, "control_period": 0.001, "mode": "lockstep", "start_time_ns": 0}


def test_a_whole_lockstep_bag_is_not_short_and_one_period_less_is():
    assert short_bag([k * MS for k in range(1000)], LOCKSTEP) is None
    short = short_bag([k * MS for k in range(999)], LOCKSTEP)
    assert short == {"recorded": 999, "periods": 1000, "end_s": 0.998, "duration_s": 1.0}
    assert "period 999 of the run's 1000" in short_bag_text(short)


def test_wall_time_stamps_count_from_run_infos_t0():
    t0 = 1_798_000_000 * 10**9
    params = dict(LOCKSTEP, mode="realtime", start_time_ns=t0)
    assert short_bag([t0 + k * MS for k in range(1000)], params) is None
    # a realtime loop that skipped the last periods as it skipped 30 in a row before: no early end up to 60 missing
    gap = [t0 + k * MS for k in range(1000) if not 400 <= k < 430]
    assert short_bag([s for s in gap if s <= t0 + 939 * MS], params) is None           # 60 missing at the end
    assert short_bag([s for s in gap if s <= t0 + 938 * MS], params)["recorded"] == 939   # 61 missing
    # without gaps inside, the slack is REALTIME_END_SLACK
    whole = [t0 + k * MS for k in range(1000)]
    assert short_bag(whole[:1000 - REALTIME_END_SLACK], params) is None
    assert short_bag(whole[:999 - REALTIME_END_SLACK], params) is not None


def test_no_duration_or_no_states_is_no_verdict():
    assert short_bag([], LOCKSTEP) is None
    assert short_bag([0, MS], {"control_period": 0.001}) is None
