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
from pathlib import Path

import numpy as np


def _graph_run(mode: str, duration: float, compose: bool, domain_id: int, rate_hz: float = 1000.0,
               executor: str = "events", scheduling: dict | None = None,
               recorder_parameters: dict | None = None) -> dict:
    from vsc_ros.orchestration import bringup

    saved = os.environ.get("VSC_ROS_EXECUTOR")
    os.environ["VSC_ROS_EXECUTOR"] = executor
    try:
        with tempfile.TemporaryDirectory() as tmp:
            started = time.monotonic()
            outcome = bringup.run(bringup.RunOptions(
                "tvsc_two_link", duration=duration, mode=mode, out=f"{tmp}/bag", domain_id=domain_id,
                compose=compose, overrides=[f"control_period={1.0 / rate_hz!r}"], scheduling=scheduling,
                recorder_parameters=recorder_parameters))
            wall = time.monotonic() - started
            counts = bringup.count_check(outcome.reports)
            from vsc_ros.analysis.run_data import load_run

            run = load_run(outcome.bag)
            # the effort's total variation per joint (N m), from the bag: chattering shows here first
            effort_tv = [joint["effort_total_variation"] for joint in run.metrics()]
    finally:
        if saved is None:
            os.environ.pop("VSC_ROS_EXECUTOR", None)
        else:
            os.environ["VSC_ROS_EXECUTOR"] = saved
    entry = _timing_entry(outcome.timing, compose, executor, rate_hz, outcome.cpu_cores,
                          outcome.cpu_s_by_process, outcome.driver_thread_cpu_s)
    entry.update(run_wall_s=wall, effort_tv=effort_tv, miss_causes=run.miss_causes,
                 every_message_recorded=all(c["published"] == c["recorded"] for c in counts.values()))
    controller = next((r for name, r in outcome.reports.items() if name.endswith("_controller")), {})
    entry["controller_law_us"] = controller.get("compute_time", {})
    entry["controller_step_us"] = controller.get("step_time", {})
    law, step = entry["controller_law_us"].get("p50_us"), entry["controller_step_us"].get("p50_us")
    # what the node costs beyond the law, per state (medians): next to the echo node's whole callback
    entry["controller_overhead_us"] = (step - law) if law is not None and step is not None else None
    timing = outcome.timing
    loop_wall = timing.get("loop_wall_s")
    if mode == "lockstep" and loop_wall:
        entry["loop_wall_s"] = loop_wall
        entry["simulated_s_per_wall_s"] = duration / loop_wall
    return entry


#: the realtime figures of an entry that come from the plant's report (vsc_ros.ros.health.period_counts + loop)
_PERIOD_KEYS = ("steps", "fresh_command_ratio", "fresh_periods", "stale_periods", "skipped_periods",
                "deadline_miss_ratio", "skipped_ratio", "overruns", "latency_ms", "tick_lateness_us")


def _timing_entry(timing: dict, compose: bool, executor: str, rate_hz: float, cpu_cores, cpu_s_by_process: dict,
                  driver_threads: dict) -> dict:
    """One realtime (or lockstep) entry: the plant's period counts, latency, CPU in all and per node per step."""
    entry = {"layout": "composed" if compose else "separate", "executor": executor, "rate_hz": rate_hz,
             **{key: timing.get(key) for key in _PERIOD_KEYS}, "cpu_cores": cpu_cores}
    steps = timing.get("steps") or 0
    per_step = {name: cpu * 1e6 / steps for name, cpu in cpu_s_by_process.items()} if steps else {}
    if compose and steps:   # one process: its executor thread runs every node's callbacks, the rest is DDS & writer
        per_step.update({name: cpu * 1e6 / steps for name, cpu in driver_threads.items()})
    entry["per_node_cpu_us_per_step"] = per_step
    return entry


def _floor_run(duration: float, compose: bool, domain_id: int, rate_hz: float = 1000.0,
               scheduling: dict | None = None) -> dict:
    """The same plant loop (the graph's plant parameters) answered by :class:`vsc_ros.bench.echo.EchoController`:
    no law, no reference, no recorder; in two processes, or composed in one (``compose``)."""
    from vsc_ros import scenarios
    from vsc_ros.bench.echo import ECHO_NODE
    from vsc_ros.orchestration import bringup, plan
    from vsc_ros.orchestration.graph import CpuMeter, Graph, isolated_environment, params_file
    from vsc_ros.ros.interface import CONTROLLER_NODES, PLANT_NODE
    from vsc_ros.ros.node_parameters import SCHEDULING

    params = scenarios.apply_overrides(scenarios.load("tvsc_two_link"),
                                       [f"duration={float(duration)}", f"control_period={1.0 / rate_hz!r}"])
    per_node = plan.node_parameters(params["controller"], "realtime", None, progress=True, allow_degraded=True,
                                    scheduling=scheduling, compose=compose)
    plant = per_node[PLANT_NODE]
    # the echo node stands where the controller does: its scheduling
    echo = {key: value for key, value in per_node[CONTROLLER_NODES[params["controller"]]].items() if key in SCHEDULING}
    echo["mode"] = "realtime"   # its scheduling is a realtime run's (the mode changes nothing else in it)
    with tempfile.TemporaryDirectory() as tmp:
        log_dir = Path(tmp)
        environment = isolated_environment(domain_id, log_dir)
        # the transport the graph's run has (plan.transport_environment): two processes, loopback UDP
        environment.update(plan.transport_environment(False, False, environment, profile_dir=log_dir,
                                                      realtime_separate=not compose))
        graph = Graph(log_dir, environment)
        meter = CpuMeter(graph)
        try:
            if compose:
                path = params_file(params, log_dir / "params.yaml", {PLANT_NODE: plant, ECHO_NODE: echo})
                graph.driver = "floor_container"
                graph.start(graph.driver, path, module="vsc_ros.bench.echo", arguments=["composed"])
            else:
                path = params_file(params, log_dir / "params.yaml")
                graph.start(ECHO_NODE, path, echo, module="vsc_ros.bench.echo")
                graph.start(PLANT_NODE, path, plant)
            driver = graph.processes[graph.driver]
            deadline = time.monotonic() + duration + 120
            while driver.poll() is None:
                meter.poll()
                if time.monotonic() > deadline:
                    raise bringup.RunError(f"floor run did not end (logs: {graph.error_text(graph.driver)})")
                time.sleep(CpuMeter.POLL_S)
            meter.poll()
        finally:
            graph.stop()
        reports = graph.reports()
        if PLANT_NODE not in reports:
            raise bringup.RunError(f"floor run: plant_sim gave no report: {graph.error_text(graph.driver)}")
        entry = _timing_entry(reports[PLANT_NODE]["timing"], compose, "events", rate_hz, meter.cores(),
                              meter.per_process(), meter.driver_thread_split())
    entry["echo_step_us"] = reports.get(ECHO_NODE, {}).get("step_time", {})
    return entry


def median_report(reports: list[dict]):
    """The median of each number over runs of the same benchmark (dicts key by key; other values from
    the first run); a list of one report is that report."""
    first = reports[0]
    if isinstance(first, dict):
        return {key: median_report([r.get(key) for r in reports]) for key in first}
    if isinstance(first, bool) or not all(isinstance(r, (int, float)) and not isinstance(r, bool) for r in reports):
        return all(reports) if isinstance(first, bool) else first
    return float(np.median(reports))


def bench_ros(duration: float = 10.0, samples: int = 2000, rates=(500.0, 200.0), domain_id: int | None = None,
              progress=None, warn=None, repeat: int = 1, realtime_only: bool = False,
              scheduling: dict | None = None, recorder_parameters: dict | None = None, load: int = 0) -> dict:
    """Every figure of the module docstring; ``progress(text)`` is told what runs next. All parts run one
    after the other on one ROS domain, reserved for the whole benchmark (``domain_id``, else a free one:
    :func:`vsc_ros.orchestration.domain.reserved_domain`; DomainError if it is taken). ``load``: that many busy
    loops beside every entry, floors included (:func:`vsc_ros.bench.load.busy_loops`)."""
    from vsc_ros.orchestration.domain import reserved_domain

    with reserved_domain(domain_id, environ={}, warn=warn) as domain:
        runs = []
        for index in range(repeat):
            if progress is not None and repeat > 1:
                progress(f"repeat {index + 1} of {repeat}")
            runs.append(_bench_ros(duration, samples, rates, domain, progress, realtime_only, scheduling,
                                   recorder_parameters, load))
    report = median_report(runs)
    report.update(repeat=repeat, domain_id=domain, scheduling=scheduling, recorder_parameters=recorder_parameters,
                  load=load)
    # each run's fresh-command ratio, next to the medians
    report["fresh_command_ratio_runs"] = {key: [run[key]["fresh_command_ratio"] for run in runs]
                                          for key in REALTIME_ENTRIES if key in runs[0]}
    report["load_avg_1min"] = os.getloadavg()[0]
    return report


#: the entries the floors stand next to (fresh-command ratio per run reported)
REALTIME_ENTRIES = ("floor_separate", "realtime", "floor_composed", "realtime_composed")


def _bench_ros(duration: float, samples: int, rates, domain: int, progress, realtime_only: bool = False,
               scheduling: dict | None = None, recorder_parameters: dict | None = None, load: int = 0) -> dict:
    from vsc_ros.bench.load import busy_loops
    from vsc_ros.bench.pingpong import measure as measure_pingpong

    def say(text):
        if progress is not None:
            progress(text)

    def loaded(function):
        """``function`` beside ``load`` busy loops of its own (each bounded: the run's longest wait and more)."""
        def run(*args, **kwargs):
            with busy_loops(load, limit_s=10 * duration + 600):
                return function(*args, **kwargs)
        return run

    measure, _floor, _graph = loaded(measure_pingpong), loaded(_floor_run), loaded(_graph_run)

    domain_id = domain
    report = {"duration_s": duration, "domain_id": domain}
    say("bare ping-pong (events executor)")
    report["pingpong_ms"] = measure(samples, domain_id=domain_id, executor="events")
    say("bare ping-pong (default executor)")
    report["pingpong_default_executor_ms"] = measure(samples, domain_id=domain_id, executor="single")
    say("floor: plant answered by the echo node, separate processes")
    report["floor_separate"] = _floor(duration, False, domain_id, scheduling=scheduling)
    say("realtime, separate processes")
    report["realtime"] = _graph("realtime", duration, False, domain_id, scheduling=scheduling,
                                    recorder_parameters=recorder_parameters)
    say("floor: plant answered by the echo node, composed")
    report["floor_composed"] = _floor(duration, True, domain_id, scheduling=scheduling)
    say("realtime, composed")
    report["realtime_composed"] = _graph("realtime", duration, True, domain_id, scheduling=scheduling,
                                             recorder_parameters=recorder_parameters)
    if realtime_only:   # and the lockstep run, the effort's reference without deadlines
        say("lockstep, separate processes")
        report["lockstep"] = _graph("lockstep", duration, False, domain_id)
        return report
    say("realtime, separate processes, default executor")
    report["realtime_default_executor"] = _graph("realtime", duration, False, domain_id, executor="single")
    report["realtime_composed_rates"] = {}
    for rate in rates:
        say(f"realtime, composed, {rate:g} Hz")
        report["realtime_composed_rates"][f"{rate:g}"] = _graph("realtime", duration, True,
                                                                    domain_id, rate_hz=rate)
    say("lockstep, separate processes")
    report["lockstep"] = _graph("lockstep", duration, False, domain_id)
    say("lockstep, composed")
    report["lockstep_composed"] = _graph("lockstep", duration, True, domain_id)
    from vsc_ros.bench.manager import bench_manager

    report["manager"] = loaded(bench_manager)(duration, domain_id, progress=progress)
    return report


def format_bench_ros(report: dict) -> str:
    def ms(value):
        return f"{value:9.3f}" if isinstance(value, (int, float)) else f"{'-':>9}"

    def pct(value):
        return f"{value:>9.2%}" if isinstance(value, (int, float)) else f"{'-':>9}"

    def row(label, latency, entry=None):
        latency = latency or {}
        text = f"{label:<46}{ms(latency.get('p50'))}{ms(latency.get('p99'))}{ms(latency.get('max'))}"
        if entry is not None:
            text += (f"{pct(entry.get('fresh_command_ratio'))}{pct(entry.get('deadline_miss_ratio'))}"
                     f"{pct(entry.get('skipped_ratio'))}{entry.get('overruns') or 0:>9.0f}"
                     f"{entry.get('cpu_cores') or 0:>7.2f}")
        return text

    repeat = report.get("repeat", 1)
    lines = [f"ROS loop on tvsc_two_link, {report['duration_s']:g} s per run"
             + (f", medians of {repeat} runs" if repeat > 1 else "")
             + (f", beside {report['load']} busy loops (bench ros --load)" if report.get("load") else "")
             + f", ROS domain {report['domain_id']}, load average {report.get('load_avg_1min', float('nan')):.2f} at "
             f"the end; latency = state published -> command received (ms); fresh = periods whose effort was computed "
             f"from the state published at their start; stale = deadline misses; skipped = no state (after an "
             f"overrun); cpu = cores used by all the run's processes"
             + (f"; recorder {report['recorder_parameters']}" if report.get("recorder_parameters") else ""),
             f"{'':<46}{'p50':>9}{'p99':>9}{'max':>9}{'fresh':>9}{'stale':>9}{'skipped':>9}{'overruns':>9}{'cpu':>7}",
             row("bare ping-pong, events executor (baseline)", report["pingpong_ms"]),
             row("bare ping-pong, default executor", report["pingpong_default_executor_ms"])]
    graphs = [("floor 1 kHz: plant + echo node, separate", report.get("floor_separate")),
              ("full graph 1 kHz, separate processes", report.get("realtime")),
              ("floor 1 kHz: plant + echo node, composed", report.get("floor_composed")),
              ("full graph 1 kHz, composed", report.get("realtime_composed")),
              ("full graph 1 kHz, separate, default executor", report.get("realtime_default_executor"))]
    graphs += [(f"full graph {rate} Hz, composed", entry)
               for rate, entry in report.get("realtime_composed_rates", {}).items()]
    graphs = [(label, entry) for label, entry in graphs if entry]
    for label, entry in graphs:
        lines.append(row(label, entry["latency_ms"], entry))
    for label, key in (("separate processes", "lockstep"), ("composed", "lockstep_composed")):
        entry = report.get(key)
        if entry:
            lines.append(f"lockstep, {label}: {entry['steps']:.0f} steps, {entry.get('simulated_s_per_wall_s', 0):.2f} "
                         f"simulated s per wall s")
    for label, key in (("separate", "floor_separate"), ("separate", "realtime"), ("composed", "floor_composed"),
                       ("composed", "realtime_composed")):
        entry = report.get(key)
        if entry and entry.get("per_node_cpu_us_per_step"):
            parts = ", ".join(f"{name} {us:.0f}" for name, us in entry["per_node_cpu_us_per_step"].items())
            lines.append(f"CPU us per period, {key}: {parts}")
    tv = {key: (report.get(key) or {}).get("effort_tv") for key in ("realtime", "realtime_composed", "lockstep")}
    if tv["lockstep"]:
        lines.append("effort TV joint 1 (N m): " + ", ".join(
            f"{key} {values[0]:.0f}"
            + (f" = {values[0] / tv['lockstep'][0]:.2f}x lockstep" if key != "lockstep" else "")
            for key, values in tv.items() if values))
    for key, floor_key in (("realtime", "floor_separate"), ("realtime_composed", "floor_composed")):
        entry, floor = report.get(key), report.get(floor_key)
        if not entry or not floor:
            continue
        law, step = entry.get("controller_law_us") or {}, entry.get("controller_step_us") or {}
        echo = (floor.get("echo_step_us") or {}).get("p50_us")
        misses, floor_misses = 1 - (entry["fresh_command_ratio"] or 0), 1 - (floor["fresh_command_ratio"] or 0)
        text = (f"{key}: not fresh {misses:.2%} = {misses / floor_misses:.2f}x the floor's {floor_misses:.2%}"
                if floor_misses > 0 else f"{key}: not fresh {misses:.2%}, the floor's 0")
        if law and step and echo:
            text += (f"; controller callback {step['p50_us']:.1f} us median, law {law['p50_us']:.1f} us: overhead "
                     f"{entry['controller_overhead_us']:.1f} us = "
                     f"{entry['controller_overhead_us'] / echo:.2f}x the echo "
                     f"node's {echo:.1f} us per state")
        lines.append(text)
    for key in ("realtime", "realtime_composed"):   # where the misses went (analysis.miss_causes), from each bag
        causes = (report.get(key) or {}).get("miss_causes")
        if causes:
            from vsc_ros.analysis.miss_causes import miss_causes_text

            lines.append(f"{key}: {miss_causes_text(causes)}")
    runs = report.get("fresh_command_ratio_runs") or {}
    if repeat > 1 and runs:
        lines.append("fresh per run: " + "; ".join(f"{key} " + " / ".join(f"{v:.2%}" for v in values)
                                                   for key, values in runs.items()))
    rt, base = report.get("realtime") or {}, report["pingpong_ms"]
    if rt.get("latency_ms") and rt["latency_ms"].get("p99") and base.get("p99"):
        lines.append(f"separate-process p99 / bare ping-pong p99 = {rt['latency_ms']['p99'] / base['p99']:.2f}")
    recorded = [(label, entry) for label, entry in graphs if "every_message_recorded" in entry]
    unrecorded = [label for label, entry in recorded if not entry["every_message_recorded"]]
    lines.append("every published message recorded in every run" if not unrecorded
                 else f"NOT every message recorded in: {', '.join(unrecorded)}")
    if "manager" in report:
        from vsc_ros.bench.manager import format_bench_manager

        lines.append(format_bench_manager(report["manager"]))
    return "\n".join(lines)
