"""``vsc-ros bench ros --manager``: the one-thread ``vsc_manager`` loop at 1 kHz, next to its baseline.

Measured in one invocation, one after the other, with the load average printed next to them (the
machine may be shared):

* ``bare_loop``: a Python thread in this process sleeping to absolute 1 kHz deadlines, nothing else (the
  floor a Python loop has here now);
* ``manager``: ``vsc-ros run tvsc_two_link --manager --mode realtime``, the recorder in its own process;
* ``manager_composed``: the same with the recorder composed in the manager's process (``vsc_container``);
* ``manager_late_subscriber``: ``manager`` with a subscriber to ``joint_states`` started in its own
  process a third into the run (DDS discovery mid-run): the worst tick lateness of the run and of the
  second the subscriber joined in.

Each manager entry: fresh-command ratio (periods the loop updated / all periods), tick lateness
p50/p99/max (:func:`vsc_ros.core.statistics.summary`), the loop thread's CPU (cores), queue drops, and
whether every published message was recorded.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import threading
import time

from vsc_ros.core.statistics import summary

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


def bare_loop(duration: float, period: float = 1e-3) -> dict:
    """Tick lateness (us) of a thread that only sleeps to absolute deadlines."""
    lateness = []

    def run():
        start = time.monotonic() + 0.01
        for k in range(int(duration / period)):
            deadline = start + k * period
            remaining = deadline - time.monotonic()
            if remaining > 0:
                time.sleep(remaining)
            lateness.append(max(0.0, time.monotonic() - deadline) * 1e6)

    thread = threading.Thread(target=run)
    thread.start()
    thread.join()
    return {"tick_lateness_us": summary(lateness, (50, 99), suffix="_us"),
            "late_over_0.5ms_ratio": sum(v > 500 for v in lateness) / len(lateness)}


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


def manager_run(duration: float, domain_id: int, compose: bool = False, late_subscriber: bool = False) -> dict:
    from vsc_ros.orchestration import bringup

    monitor, state = _late_subscriber(duration / 3, duration / 3) if late_subscriber else (None, {})
    with tempfile.TemporaryDirectory() as tmp:
        outcome = bringup.run("tvsc_two_link", duration=duration, mode="realtime", out=f"{tmp}/bag",
                              domain_id=domain_id, compose=compose, manager={}, monitor=monitor)
        counts = bringup.count_check(outcome.reports)
    timing = outcome.timing
    entry = {"layout": "composed" if compose else "separate", "steps": timing.get("steps"),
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


def bench_manager(duration: float, domain_id: int, progress=None) -> dict:
    def say(text):
        if progress is not None:
            progress(text)

    report = {"duration_s": duration, "load_average": os.getloadavg()}
    say("bare 1 kHz deadline loop (baseline)")
    report["bare_loop"] = bare_loop(duration)
    say("manager, recorder in its own process")
    report["manager"] = manager_run(duration, domain_id)
    say("manager, recorder composed")
    report["manager_composed"] = manager_run(duration, domain_id, compose=True)
    say("manager, a subscriber joins mid-run")
    report["manager_late_subscriber"] = manager_run(duration, domain_id, late_subscriber=True)
    report["load_average_after"] = os.getloadavg()
    return report


def format_bench_manager(report: dict) -> str:
    def us(stats, key):
        value = (stats or {}).get(key)
        return f"{value:9.0f}" if isinstance(value, (int, float)) else f"{'-':>9}"

    lines = [f"vsc_manager at 1 kHz, {report['duration_s']:g} s per run; load average before "
             f"{', '.join(f'{v:.2f}' for v in report['load_average'])}, after "
             f"{', '.join(f'{v:.2f}' for v in report['load_average_after'])} (2 cores; a shared machine is no quiet one)",
             f"{'':<36}{'late p50':>9}{'p99':>9}{'max us':>9}{'fresh':>9}{'loop cpu':>9}{'drops':>7}  recorded"]
    bare = report["bare_loop"]
    lines.append(f"{'bare deadline loop (baseline)':<36}{us(bare['tick_lateness_us'], 'p50_us')}"
                 f"{us(bare['tick_lateness_us'], 'p99_us')}{us(bare['tick_lateness_us'], 'max_us')}")
    for key in ("manager", "manager_composed", "manager_late_subscriber"):
        e = report[key]
        lines.append(f"{key:<36}{us(e['tick_lateness_us'], 'p50_us')}{us(e['tick_lateness_us'], 'p99_us')}"
                     f"{us(e['tick_lateness_us'], 'max_us')}{(e['fresh_command_ratio'] or 0):>9.2%}"
                     f"{(e['loop_thread_cores'] or 0):>9.2f}{e['queue_drops'] or 0:>7}  {e['every_message_recorded']}")
    late = report["manager_late_subscriber"]
    if "subscriber_joined_s" in late:
        lines.append(f"late subscriber joined at {late['subscriber_joined_s']:.2f} s, received "
                     f"{late['subscriber_received']} states; worst tick lateness in that second and the next: "
                     f"{late['worst_lateness_in_join_second_us'] or 0:.0f} us; longest publishing of one period "
                     f"{late.get('longest_period_publish_ms') or 0:.1f} ms (publisher thread)")
    return "\n".join(lines)
