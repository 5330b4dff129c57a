"""``vsc-ros bench ros --manager``: the one-thread ``vsc_manager`` loop at 1 kHz, next to its baseline.

Measured in one invocation, one after the other, with the load average printed next to them (the
machine may be shared):

* ``bare_loop``: a Python thread in this process sleeping to absolute 1 kHz deadlines, nothing else (the
  floor a Python loop has here now); ``bare_loop_fifo``: the same thread under SCHED_FIFO 50;
* ``loop_alone``: the manager's loop body (arm, TVSC law, reference: :class:`LoopRunner`) to the same
  deadlines under SCHED_FIFO 50 in a thread, without ROS: the floor of the manager's loop CPU;
* ``manager``: ``vsc-ros run tvsc_two_link --manager --mode realtime``, the recorder in its own process
  (defaults: the loop in a process of its own under SCHED_FIFO 50);
* ``manager_normal_scheduling``: the same with ``thread_priority: 0`` (the loop under the normal scheduler);
* ``manager_thread``: the loop in a thread of the node's process, normal scheduling (``loop_process:
  false``, ``thread_priority: 0``: the manager as it was before the loop process);
* ``manager_composed``: the same with the recorder composed in the manager's process (``vsc_container``);
* ``manager_late_subscriber``: ``manager`` with a subscriber to ``joint_states`` started in its own
  process a third into the run (DDS discovery mid-run): the worst tick lateness of the run and of the
  second the subscriber joined in; ``manager_thread_late_subscriber``: the same with the loop in a thread
  (what a publish that holds the GIL inside DDS does to a loop that shares the process).

Each manager entry: fresh-command ratio (periods the loop updated / all periods), tick lateness
p50/p99/max (:func:`vsc_ros.core.statistics.summary`), the loop thread's CPU (cores), queue drops, and
whether every published message was recorded. ``repeat`` > 1: every entry run that many times (the
entries interleaved, so a load that comes and goes hits them alike), each figure the median of the runs,
with the runs' own values under ``runs``.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from vsc_ros.core.statistics import summary
from vsc_ros.runtime.scheduling import apply_scheduling

_SUBSCRIBER = """
import sys, time, rclpy
from sensor_msgs.msg import JointState
from vsc_ros.ros.interface import sample_qos
rclpy.init()
node = rclpy.create_node("late_subscriber")
got = []
node.create_subscription(JointState, "joint_states", lambda m: got.append(1), sample_qos())
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
print(len(got), flush=True)
"""


#: the manager's default loop-thread priority (ros2_control's controller_manager uses 50 as well)
FIFO_PRIORITY = 50


def _run_in_thread(body, priority: int) -> int:
    """``body()`` in a thread of its own, under SCHED_FIFO ``priority`` if > 0 and permitted; the priority
    it ran at (0 when none or refused)."""
    applied = {"thread_priority": 0}

    def run():
        applied.update(apply_scheduling({"thread_priority": priority})[0])
        body()

    thread = threading.Thread(target=run)
    thread.start()
    thread.join()
    return applied["thread_priority"]


def bare_loop(duration: float, period: float = 1e-3, priority: int = 0) -> dict:
    """Tick lateness (us) of a thread that only sleeps to absolute deadlines (``priority`` > 0: SCHED_FIFO)."""
    lateness = []

    def run():
        start = time.monotonic() + 0.01
        for k in range(int(duration / period)):
            deadline = start + k * period
            remaining = deadline - time.monotonic()
            if remaining > 0:
                time.sleep(remaining)
            lateness.append(max(0.0, time.monotonic() - deadline) * 1e6)

    applied = _run_in_thread(run, priority)
    return {"tick_lateness_us": summary(lateness, (50, 99), suffix="_us"), "priority": applied,
            "late_over_0.5ms_ratio": sum(v > 500 for v in lateness) / len(lateness)}


def loop_alone(duration: float, scenario: str = "tvsc_two_link", priority: int = 0) -> dict:
    """The manager's loop body without ROS: :class:`~vsc_ros.core.control_loop.LoopRunner` on the scenario's
    :class:`~vsc_ros.core.control_loop.ControlLoop` (arm, law, reference) to absolute 1 kHz deadlines in a
    thread of this process, every period handed to nothing. Its thread CPU is the floor of the manager's loop
    CPU: what the laws and the arm cost in Python here, sleeping between periods (caches cold at each wake)."""
    from vsc_ros import scenarios
    from vsc_ros.core.control_loop import LoopRunner
    from vsc_ros.scenarios.factories import build_control_loop

    params = scenarios.load(scenario)
    period = float(params["control_period"])
    runner = LoopRunner(build_control_loop(params), int(round(duration / period)), period, realtime=True)

    def run():
        runner.first_tick = time.monotonic() + 0.01
        runner.run(lambda period, wait: True, stop=lambda: False)

    applied = _run_in_thread(run, priority)
    (cpu0, wall0, _), (cpu1, wall1, _) = runner.marks["start"], runner.marks["end"]
    report = runner.report()
    return {"tick_lateness_us": summary(report["lateness_us"].tolist(), (50, 99), suffix="_us"),
            "priority": applied, "loop_thread_cores": (cpu1 - cpu0) / (wall1 - wall0),
            "cpu_us_per_period": (cpu1 - cpu0) / max(1, report["counts"]["periods"]) * 1e6,
            "updated_periods": report["counts"]["updated"], "skipped_periods": report["counts"]["skipped"],
            "steps": report["counts"]["periods"]}


def _late_subscriber(duration: float, join_at: float):
    """A bring-up ``monitor`` that starts the subscriber process once the loop ran ``join_at`` s."""
    state = {}

    def monitor(graph):
        marks = graph.loop_marks()
        if "process" in state or "start" not in marks:
            return
        if time.monotonic() - marks["start"][1] >= join_at:
            state["joined_s"] = time.monotonic() - marks["start"][1]
            state["process"] = subprocess.Popen([sys.executable, "-c", _SUBSCRIBER, str(duration)], env=graph.env,
                                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)

    return monitor, state


def manager_run(duration: float, domain_id: int, compose: bool = False, late_subscriber: bool = False,
                options: dict | None = None) -> dict:
    from vsc_ros.orchestration import bringup

    monitor, state = _late_subscriber(duration / 3, duration / 3) if late_subscriber else (None, {})
    with tempfile.TemporaryDirectory() as tmp:
        outcome = bringup.run(bringup.RunOptions("tvsc_two_link", duration=duration, mode="realtime",
                                                 out=f"{tmp}/bag", domain_id=domain_id, compose=compose,
                                                 manager=dict(options or {}), monitor=monitor))
        counts = bringup.count_check(outcome.reports)
    timing = outcome.timing
    entry = {"layout": "composed" if compose else "separate", "steps": timing.get("steps"),
             "loop": timing.get("loop"), "thread_priority": timing.get("thread_priority"),
             "updated_periods": timing.get("updated"), "skipped_periods": timing.get("skipped"),
             "fresh_command_ratio": timing.get("fresh_command_ratio"),
             "tick_lateness_us": timing.get("tick_lateness_us"), "late_over_0.5ms": timing.get("late_over_0.5ms"),
             "loop_thread_cores": timing.get("loop_thread_cores"), "queue_drops": timing.get("dropped"),
             "queue_high_water": (timing.get("queue") or {}).get("high_water"), "cpu_cores": outcome.cpu_cores,
             "longest_period_publish_ms": (timing.get("queue") or {}).get("longest_period_publish_ms"),
             "worst_tick_during_longest_publish": timing.get("worst_tick_during_longest_publish"),
             "every_message_recorded": all(c["published"] == c["recorded"] for c in counts.values())}
    if late_subscriber and "process" in state:
        received = state["process"].communicate(timeout=60)[0].strip()
        per_second = timing.get("tick_lateness_max_per_s_us") or []
        second = int(state["joined_s"])
        entry.update(subscriber_joined_s=state["joined_s"], subscriber_received=int(received or 0),
                     worst_lateness_in_join_second_us=max(per_second[second:second + 2], default=None))
    return entry


#: entry -> how it runs (bench_manager runs them in this order, ``repeat`` times interleaved)
ENTRIES = {
    "bare_loop": lambda d, domain: bare_loop(d),
    "bare_loop_fifo": lambda d, domain: bare_loop(d, priority=FIFO_PRIORITY),
    "loop_alone": lambda d, domain: loop_alone(d, priority=FIFO_PRIORITY),
    "manager": lambda d, domain: manager_run(d, domain),
    "manager_normal_scheduling": lambda d, domain: manager_run(d, domain, options={"thread_priority": 0}),
    "manager_thread": lambda d, domain: manager_run(d, domain, options={"loop_process": False, "thread_priority": 0}),
    "manager_composed": lambda d, domain: manager_run(d, domain, compose=True),
    "manager_late_subscriber": lambda d, domain: manager_run(d, domain, late_subscriber=True),
    "manager_thread_late_subscriber": lambda d, domain: manager_run(
        d, domain, late_subscriber=True, options={"loop_process": False, "thread_priority": 0}),
}


def median_entry(runs: list[dict]) -> dict:
    """One entry from ``runs`` of it: every number the median over the runs (nested dicts alike), every
    other value the first run's; the runs themselves under ``runs`` when there are several."""
    def merge(values):
        first = values[0]
        if isinstance(first, dict):
            return {key: merge([v.get(key) for v in values if isinstance(v, dict)]) for key in first}
        numbers = [v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
        if numbers and len(numbers) == len(values):
            return float(np.median(numbers))
        if all(isinstance(v, bool) for v in values):
            return all(values)
        return first

    merged = merge(runs)
    if len(runs) > 1:
        merged["runs"] = runs
    return merged


def bench_manager(duration: float, domain_id: int, progress=None, repeat: int = 1) -> dict:
    if repeat < 1:
        raise ValueError(f"repeat must be >= 1, got {repeat}")

    def say(text):
        if progress is not None:
            progress(text)

    report = {"duration_s": duration, "repeat": repeat, "load_average": os.getloadavg()}
    runs = {name: [] for name in ENTRIES}
    for round_index in range(repeat):
        for name, run in ENTRIES.items():
            say(f"{name} (run {round_index + 1} of {repeat})")
            runs[name].append(run(duration, domain_id))
    for name, entries in runs.items():
        report[name] = median_entry(entries)
    report["load_average_after"] = os.getloadavg()
    return report


def format_bench_manager(report: dict) -> str:
    def us(stats, key):
        value = (stats or {}).get(key)
        return f"{value:9.0f}" if isinstance(value, (int, float)) else f"{'-':>9}"

    repeat = report.get("repeat", 1)
    lines = [f"vsc_manager at 1 kHz, {report['duration_s']:g} s per run"
             + (f", medians of {repeat} runs" if repeat > 1 else "") + "; load average before "
             f"{', '.join(f'{v:.2f}' for v in report['load_average'])}, after "
             f"{', '.join(f'{v:.2f}' for v in report['load_average_after'])} "
             "(2 cores; a shared machine is no quiet one)",
             f"{'':<36}{'late p50':>9}{'p99':>9}{'max us':>9}{'fresh':>9}{'loop cpu':>9}{'drops':>7}  recorded"]
    for key, label in (("bare_loop", "bare deadline loop (baseline)"), ("bare_loop_fifo", "bare loop, SCHED_FIFO 50")):
        bare = report[key]
        lines.append(f"{label:<36}{us(bare['tick_lateness_us'], 'p50_us')}"
                     f"{us(bare['tick_lateness_us'], 'p99_us')}{us(bare['tick_lateness_us'], 'max_us')}"
                     f"{'':>9}{'':>9}{'':>7}  late > 0.5 ms in {bare['late_over_0.5ms_ratio']:.2%}")
    alone = report.get("loop_alone")
    if alone:
        lines.append(f"{'loop body alone, no ROS, FIFO 50':<36}{us(alone['tick_lateness_us'], 'p50_us')}"
                     f"{us(alone['tick_lateness_us'], 'p99_us')}{us(alone['tick_lateness_us'], 'max_us')}"
                     f"{'':>9}{alone['loop_thread_cores']:>9.2f}{'':>7}  {alone['cpu_us_per_period']:.0f} us CPU "
                     f"per period (the floor of the manager's loop CPU)")
    for key in ("manager", "manager_normal_scheduling", "manager_thread", "manager_composed", "manager_late_subscriber",
                "manager_thread_late_subscriber"):
        e = report[key]
        lines.append(f"{key:<36}{us(e['tick_lateness_us'], 'p50_us')}{us(e['tick_lateness_us'], 'p99_us')}"
                     f"{us(e['tick_lateness_us'], 'max_us')}{(e['fresh_command_ratio'] or 0):>9.2%}"
                     f"{(e['loop_thread_cores'] or 0):>9.2f}{e['queue_drops'] or 0:>7}  {e['every_message_recorded']}")
    for key in ("manager_late_subscriber", "manager_thread_late_subscriber"):
        late = report[key]
        if "subscriber_joined_s" in late:
            lines.append(f"{key}: subscriber joined at {late['subscriber_joined_s']:.2f} s, received "
                         f"{late['subscriber_received']:.0f} states; worst tick lateness in that second and the next: "
                         f"{late['worst_lateness_in_join_second_us'] or 0:.0f} us; longest publishing of one period "
                         f"{late.get('longest_period_publish_ms') or 0:.1f} ms (publisher thread)")
    return "\n".join(lines)
