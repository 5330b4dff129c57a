"""``vsc-ros bench ros``: the ROS graph's timing, every figure next to its baseline from the same run.

One invocation measures, on this machine as it is:

* ``pingpong_ms``: the bare rclpy ping-pong between two processes (:mod:`vsc_ros.bench.pingpong`) on the
  executor the nodes use (EventsExecutor), and ``pingpong_default_executor_ms`` on rclpy's default;
* ``realtime``: the full graph (plant, trajectory, controller, recorder) at 1 kHz in separate processes;
  ``realtime_composed``: the same nodes composed in one process; ``realtime_default_executor``: separate
  processes on rclpy's default executor (what the nodes ran on before); ``realtime_composed_rates``: the
  composed graph at the other rates asked for. Each with ``deadline_miss_ratio``, state-to-command
  ``latency_ms`` {p50, p99, max} and ``cpu_cores`` (CPU seconds of all the graph's processes per wall
  second of its loop);
* ``lockstep`` / ``lockstep_composed``: ``simulated_s_per_wall_s`` of the loop;
* ``manager``: the one-thread ``vsc_manager`` (:mod:`vsc_ros.bench.manager`; alone: ``--manager``).
"""
from __future__ import annotations

import os
import tempfile
import time


def _graph_run(mode: str, duration: float, compose: bool, domain_id: int, rate_hz: float = 1000.0,
               executor: str = "events") -> dict:
    from vsc_ros.orchestration import bringup

    saved = os.environ.get("VSC_ROS_EXECUTOR")
    os.environ["VSC_ROS_EXECUTOR"] = executor
    try:
        with tempfile.TemporaryDirectory() as tmp:
            started = time.monotonic()
            outcome = bringup.run("tvsc_two_link", duration=duration, mode=mode, out=f"{tmp}/bag",
                                  domain_id=domain_id, compose=compose,
                                  overrides=[f"control_period={1.0 / rate_hz!r}"])
            wall = time.monotonic() - started
            counts = bringup.count_check(outcome.reports)
    finally:
        if saved is None:
            os.environ.pop("VSC_ROS_EXECUTOR", None)
        else:
            os.environ["VSC_ROS_EXECUTOR"] = saved
    timing = outcome.timing
    entry = {"layout": "composed" if compose else "separate", "executor": executor, "rate_hz": rate_hz,
             "steps": timing.get("steps"), "deadline_miss_ratio": timing.get("deadline_miss_ratio"),
             "latency_ms": timing.get("latency_ms"), "cpu_cores": outcome.cpu_cores,
             "run_wall_s": wall, "every_message_recorded": all(
                 c["published"] == c["recorded"] for c in counts.values())}
    controller = next((r for name, r in outcome.reports.items() if name.endswith("_controller")), {})
    entry["controller_law_us"] = controller.get("compute_time", {})
    entry["controller_step_us"] = controller.get("step_time", {})
    loop_wall = timing.get("loop_wall_s")
    if mode == "lockstep" and loop_wall:
        entry["loop_wall_s"] = loop_wall
        entry["simulated_s_per_wall_s"] = duration / loop_wall
    return entry


def bench_ros(duration: float = 10.0, samples: int = 2000, rates=(500.0, 200.0), domain_id: int | None = None,
              progress=None, warn=None) -> dict:
    """Every figure of the module docstring; ``progress(text)`` is told what runs next. All parts run one
    after the other on one ROS domain, reserved for the whole benchmark (``domain_id``, else a free one:
    :func:`vsc_ros.orchestration.domain.reserved_domain`; DomainError if it is taken)."""
    from vsc_ros.orchestration.domain import reserved_domain

    with reserved_domain(domain_id, environ={}, warn=warn) as domain:
        return _bench_ros(duration, samples, rates, domain, progress)


def _bench_ros(duration: float, samples: int, rates, domain: int, progress) -> dict:
    from vsc_ros.bench.pingpong import measure

    def say(text):
        if progress is not None:
            progress(text)

    domain_id = domain
    report = {"duration_s": duration, "domain_id": domain}
    say("bare ping-pong (events executor)")
    report["pingpong_ms"] = measure(samples, domain_id=domain_id, executor="events")
    say("bare ping-pong (default executor)")
    report["pingpong_default_executor_ms"] = measure(samples, domain_id=domain_id, executor="single")
    say("realtime, separate processes")
    report["realtime"] = _graph_run("realtime", duration, False, domain_id)
    say("realtime, composed")
    report["realtime_composed"] = _graph_run("realtime", duration, True, domain_id)
    say("realtime, separate processes, default executor")
    report["realtime_default_executor"] = _graph_run("realtime", duration, False, domain_id, executor="single")
    report["realtime_composed_rates"] = {}
    for rate in rates:
        say(f"realtime, composed, {rate:g} Hz")
        report["realtime_composed_rates"][f"{rate:g}"] = _graph_run("realtime", duration, True,
                                                                    domain_id, rate_hz=rate)
    say("lockstep, separate processes")
    report["lockstep"] = _graph_run("lockstep", duration, False, domain_id)
    say("lockstep, composed")
    report["lockstep_composed"] = _graph_run("lockstep", duration, True, domain_id)
    from vsc_ros.bench.manager import bench_manager

    report["manager"] = bench_manager(duration, domain_id, progress=progress)
    return report


def format_bench_ros(report: dict) -> str:
    def ms(value):
        return f"{value:9.3f}" if isinstance(value, (int, float)) else f"{'-':>9}"

    def row(label, latency, misses=None, cpu=None):
        latency = latency or {}
        text = f"{label:<44}{ms(latency.get('p50'))}{ms(latency.get('p99'))}{ms(latency.get('max'))}"
        if misses is not None:
            text += f"{misses:>10.2%}"
        if cpu is not None:
            text += f"{cpu:>8.2f}"
        return text

    lines = [f"ROS loop on tvsc_two_link, {report['duration_s']:g} s per run, ROS domain {report['domain_id']}; latency = state published -> command "
             f"received (ms); cpu = cores used by all the graph's processes",
             f"{'':<44}{'p50':>9}{'p99':>9}{'max':>9}{'misses':>10}{'cpu':>8}",
             row("bare ping-pong, events executor (baseline)", report["pingpong_ms"]),
             row("bare ping-pong, default executor", report["pingpong_default_executor_ms"])]
    graphs = [("full graph 1 kHz, separate processes", report["realtime"]),
              ("full graph 1 kHz, composed", report["realtime_composed"]),
              ("full graph 1 kHz, separate, default executor", report["realtime_default_executor"])]
    graphs += [(f"full graph {rate} Hz, composed", entry)
               for rate, entry in report.get("realtime_composed_rates", {}).items()]
    for label, entry in graphs:
        lines.append(row(label, entry["latency_ms"], entry["deadline_miss_ratio"] or 0.0, entry["cpu_cores"] or 0.0))
    for label, key in (("separate processes", "lockstep"), ("composed", "lockstep_composed")):
        entry = report[key]
        lines.append(f"lockstep, {label}: {entry['steps']} steps, {entry.get('simulated_s_per_wall_s', 0):.2f} "
                     f"simulated s per wall s")
    rt, base = report["realtime"], report["pingpong_ms"]
    law, step = rt.get("controller_law_us") or {}, rt.get("controller_step_us") or {}
    if law and step:
        lines.append(f"controller node per state (realtime, separate): callback {step['p50_us']:.1f} us median, "
                     f"of which the law {law['p50_us']:.1f} us: overhead {step['p50_us'] - law['p50_us']:.1f} us "
                     f"= {(step['p50_us'] - law['p50_us']) / law['p50_us']:.2f}x the law")
    if rt["latency_ms"] and rt["latency_ms"].get("p99") and base.get("p99"):
        lines.append(f"separate-process p99 / bare ping-pong p99 = {rt['latency_ms']['p99'] / base['p99']:.2f}")
    unrecorded = [label for label, entry in graphs if not entry["every_message_recorded"]]
    lines.append("every published message recorded in every run" if not unrecorded
                 else f"NOT every message recorded in: {', '.join(unrecorded)}")
    if "manager" in report:
        from vsc_ros.bench.manager import format_bench_manager

        lines.append(format_bench_manager(report["manager"]))
    return "\n".join(lines)
