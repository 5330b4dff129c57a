"""``vsc-ros bench faults`` (issue 21): one short run, its figures held to what the plant itself counted.

A real realtime run (``--standby --respawn``), the commanding controller stopped with SIGSTOP for 0.2 s then
SIGCONT (real signals). The bench reads the bag (:mod:`vsc_ros.analysis.command_stream`); the plant counts in
its own process. The two must add up: the periods without a fresh command in the bag are the plant's deadline
misses plus its skipped periods, and the takeover's count is the run of such periods in the bag that ends
where the plant says the new term's first fresh command came. The strict targets (5 periods, 0.01 rad) are
measured by the bench, not asserted here.
"""
import pytest

from helpers import vsc
from vsc_ros.analysis.command_stream import read_command_stream
from vsc_ros.bench.faults import bench_faults, format_bench_faults


@pytest.mark.ros
def test_bench_faults_figures_add_up_with_the_plants_own_counts(tmp_path):
    report = bench_faults(repeat=1, duration=3.0, faults=("controller_stop",), modes=("standby",), seed=7,
                          keep=str(tmp_path))
    print("\n" + format_bench_faults(report))
    (run,) = report["runs"]
    (summary,) = report["summary"]
    assert run["target"] in ("tvsc_controller", "tvsc_controller_standby") and 1.0 <= run["fault_t_s"] <= 2.3
    (bag,) = [path for path in tmp_path.iterdir() if path.name.startswith("controller_stop-standby")]
    stream = read_command_stream(bag)
    assert run["periods_without_fresh_command"] == stream.without_fresh
    plant_count = run["plant_deadline_misses"] + run["skipped_periods"]
    # +-1: the run's last period (its applied effort is in ~/applied_effort, stamped with the last applied period,
    # which may be a skipped one); zero_fresh: late zero commands to braked periods look fresh in the bag
    assert stream.without_fresh - 1 <= plant_count <= stream.without_fresh + stream.zero_fresh + 1, \
        (plant_count, stream)
    # the stop's takeover, as the plant logged it, is a run of periods without a fresh command in the bag
    takeover = run["takeover"]   # the first one away from the stopped controller
    assert takeover is not None and "fresh_t_s" in takeover, run
    fresh_index = round(takeover["fresh_t_s"] * 1e9 / stream.period_ns)
    assert stream.fresh[fresh_index], takeover
    ending_there = [length for start, length in stream.streaks() if start + length == fresh_index]
    assert ending_there == [takeover["periods_without_fresh_command"]] or (
        takeover["periods_without_fresh_command"] == 0 and not ending_there), (ending_there, takeover)
    assert summary["takeover_runs"] == 1 and summary["runs"] == 1
    assert run["final_error_rad"] is not None and run["max_error_during_rad"] is not None
    # the longest stretch without a state after the fault: whole periods on the plant's grid, and the periods in
    # it but one were skipped ones (the plant's own count bounds it)
    gap = run["longest_state_gap_ms"]
    assert gap == pytest.approx(round(gap), abs=1e-3) and 1 <= round(gap) <= run["skipped_periods"] + 1, run
    assert summary["longest_state_gap_ms"] == gap


def test_bench_faults_refuses_unknown_faults_in_one_line():
    result = vsc("bench", "faults", "--faults", "controller_kil", timeout=60)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1].endswith(
        "--faults 'controller_kil': controller_kil (one or more of: none, controller_kill, controller_stop, "
        "trajectory_kill)")


def test_the_summary_counts_the_targets_as_the_issue_states_them():
    """Hand-made runs: a takeover with 0 periods without a fresh command is within the 5 (it was counted a miss),
    6 is not, a missing count is not; final |e| 0.01 is within its target, braked motion 0.01 is not (< 0.01)."""
    from vsc_ros.bench.faults import summarize

    def run(final, braked, takeover):
        return {"fault": "controller_kill", "mode": "standby", "outage_periods": 1, "max_error_during_rad": 0.0,
                "max_error_after_rad": 0.0, "final_error_rad": final, "braked_motion_rad": braked,
                "takeover": takeover, "states_without_reference": 0, "deadline_miss_ratio": 0.0,
                "longest_state_gap_ms": 1.0}

    runs = [run(0.01, None, {"periods_without_fresh_command": 0, "step_within_history": True}),
            run(0.0101, 0.0099, {"periods_without_fresh_command": 5, "step_within_history": False}),
            run(0.002, 0.01, {"periods_without_fresh_command": 6, "step_within_history": True}),
            run(0.002, None, {"step_within_history": False}), run(0.002, None, None)]
    (row,) = summarize(runs, ["controller_kill"], ["standby"])
    assert (row["runs"], row["takeover_runs"], row["takeover_within_periods"]) == (5, 4, 2)
    assert row["takeover_periods_without_fresh"] == 5   # median of 0, 5, 6
    assert (row["final_within_target"], row["braked_runs"], row["braked_still"]) == (4, 2, 1)
    assert row["takeover_step_within_history"] == 2
