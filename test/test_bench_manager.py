"""``vsc-ros bench ros --manager``: the medians of repeated runs (by hand), and one short real bench whose
entries say what ran (loop process or thread, the priority applied) and whose counts add up."""
import json
import os

import pytest

from test_isolation import vsc
from vsc_ros.bench.manager import median_entry


def test_median_entry_takes_medians_of_numbers_nested_and_keeps_the_runs():
    runs = [{"fresh": 0.9, "late": {"p99_us": 300.0}, "loop": "process", "ok": True},
            {"fresh": 1.0, "late": {"p99_us": 100.0}, "loop": "process", "ok": False},
            {"fresh": 0.5, "late": {"p99_us": 200.0}, "loop": "process", "ok": True}]
    merged = median_entry(runs)
    assert merged["fresh"] == 0.9 and merged["late"] == {"p99_us": 200.0}
    assert merged["loop"] == "process" and merged["ok"] is False   # a flag holds only if it held in every run
    assert merged["runs"] == runs
    assert "runs" not in median_entry(runs[:1])


def _fifo_permitted() -> bool:
    """Whether this machine lets a process take SCHED_FIFO (probed here, not by the code under test)."""
    pid = os.fork()
    if pid == 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
            os._exit(0)
        except OSError:
            os._exit(1)
    return os.waitpid(pid, 0)[1] == 0


@pytest.mark.ros
def test_short_bench_entries_say_what_ran_and_add_up():
    result = vsc("bench", "ros", "--manager", "--duration", "1", "--json", timeout=600)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    fifo = 50 if _fifo_permitted() else 0
    expected = {"manager": ("process", fifo), "manager_normal_scheduling": ("process", 0),
                "manager_thread": ("thread", 0), "manager_composed": ("process", fifo),
                "manager_late_subscriber": ("process", fifo), "manager_thread_late_subscriber": ("thread", 0)}
    for key, (loop, priority) in expected.items():
        entry = report[key]
        assert (entry["loop"], entry["thread_priority"]) == (loop, priority), key
        assert entry["steps"] == 1000 == entry["updated_periods"] + entry["skipped_periods"], key
        assert entry["fresh_command_ratio"] == pytest.approx(entry["updated_periods"] / 1000), key
        assert entry["every_message_recorded"], key
    assert report["bare_loop_fifo"]["priority"] == fifo and report["bare_loop"]["priority"] == 0
    # the loop body alone: every period of the second, updated or skipped, its CPU per period from its own marks
    alone = report["loop_alone"]
    assert alone["priority"] == fifo
    assert alone["steps"] == 1000 == alone["updated_periods"] + alone["skipped_periods"]
    assert alone["cpu_us_per_period"] == pytest.approx(alone["loop_thread_cores"] * 1e3, rel=0.05)


def test_repeat_below_one_is_refused_in_one_line():
    result = vsc("bench", "ros", "--manager", "--repeat", "0")
    assert result.returncode == 2 and "--repeat must be >= 1" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
