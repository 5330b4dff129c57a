"""``vsc-ros run``: a scenario through ROS 2 (separate node processes, or composed), recorded and analysed.

``add_commands(subparsers)`` registers it on the ``vsc-ros`` parser; ``cmd_run`` runs it.
"""
from __future__ import annotations

import json
import sys

import numpy as np

from vsc_ros.cli.support import (DOMAIN_HELP, CliError, add_scheduling_options, degraded_status, format_summary,
                                periods_text, scheduling_from_args, warner)
from vsc_ros.ros import health as run_health
from vsc_ros.ros.interface import DEFAULT_MODE, MODES
from vsc_ros.ros.node_parameters import ON_COMMAND_TIMEOUT


class ProgressLine:
    """``simulated now / total s`` on stderr, redrawn, for runs longer than 3 s (not with --json)."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.shown = False

    def __call__(self, now: float, total: float) -> None:
        if not self.quiet and total > 3.0:
            print(f"\r  simulated {now:6.2f} / {total:.2f} s", end="", file=sys.stderr, flush=True)
            self.shown = True

    def end(self) -> None:
        if self.shown:
            print("", file=sys.stderr)  # end the progress line


def _plant_safety(reports: dict) -> dict:
    """What the plant did when commands stopped: its rule, the zero-effort samples, the brakes."""
    from vsc_ros.ros.interface import PLANT_NODE

    plant = reports.get(PLANT_NODE, {})
    safety = {key: plant.get(key) for key in ("on_command_timeout", "zero_effort_samples",
                                              "zero_effort_before_first_command", "brakes")}
    redundancy = plant.get("redundancy") or {}
    if redundancy.get("term") is not None:   # a hot-standby run: commands of an older term not applied
        safety["superseded_commands"] = redundancy.get("superseded_commands")
        safety["takeover_count"] = redundancy.get("takeover_count")
        safety["first_term"] = redundancy.get("first_term")
    return safety


def takeover_line(takeover: dict) -> str:
    """One takeover of a hot-standby run, for the summary."""
    text = (f"takeover at t = {takeover['t_s']:.3f} s: {takeover['from']} -> {takeover['to']} "
            f"(term {takeover['term']}), "
            f"{takeover['periods_without_command']} period(s) without a command")
    if "periods_without_fresh_command" in takeover:
        step, before = max(takeover["effort_step_nm"]), max(takeover["largest_step_before_nm"])
        text += (f", {takeover['periods_without_fresh_command']} without a fresh one; effort step {step:.3f} N m "
                 f"(largest period-to-period change in the 100 ms before: {before:.3f} N m)")
    else:
        text += "; no fresh command of the new term before the run ended"
    return text


def _run_report(args, outcome) -> tuple[dict, list, object]:
    """The run's JSON report (metrics and counts from its bag, when recorded), the figures drawn and the
    run's health (:mod:`vsc_ros.ros.health`: from the bag, as ``vsc-ros analyze`` judges it; else from the
    nodes' reports)."""
    from vsc_ros.orchestration import bringup

    report = {"scenario": outcome.scenario, "plant_engine": outcome.plant_engine, "joints": [],
              "layout": ("manager" if args.manager else "composed" if args.compose else "separate"),
              "timing": {**outcome.timing, "cpu_cores": outcome.cpu_cores}, "domain_id": outcome.domain_id,
              "faults": outcome.faults, "plant": _plant_safety(outcome.reports)}
    if args.standby:
        report["takeovers"] = outcome.takeovers
    manager = outcome.reports.get("vsc_manager")
    if manager is not None:
        report["switches"] = manager.get("switches", [])
    figures = []
    health = run_health.from_reports(outcome.reports)
    if outcome.bag is not None:
        from vsc_ros.analysis.run_data import load_run

        run_data = load_run(outcome.bag)
        health = run_data.health()
        if run_data.periods is not None:   # the same figures read back from the bag alone
            report["timing"]["from_bag"] = run_data.periods
            report["timing"]["miss_causes"] = run_data.miss_causes   # where the missed periods went
        report["joints"] = run_data.metrics()
        from vsc_ros.scenarios.limits import run_limit_report

        report["limits"] = run_limit_report(run_data.params, run_data.joint_names, run_data.t, run_data.q,
                                            run_data.q_dot, run_data.effort)
        from vsc_ros.analysis.metrics import effort_step_at

        from vsc_ros.scenarios.factories import ideal_response

        ideal = ideal_response(run_data.params, run_data.t, run_data.q.shape[1])
        if ideal is not None:   # IVSC on a step: the sliding-mode response (13)-(14) it should keep
            report["max_abs_deviation_from_ideal_rad"] = np.abs(run_data.q - ideal).max(axis=0).tolist()
        for switch in report.get("switches", []):   # the bag's applied effort at each switch (issue 17's test)
            try:
                switch["in_bag"] = effort_step_at(run_data.t, run_data.effort, switch["t_s"])
            except ValueError as error:
                switch["in_bag"] = {"error": str(error)}
        report["bag"] = str(outcome.bag)
        report["log_dir"] = str(outcome.log_dir)
        report["counts"] = bringup.count_check(outcome.reports, outcome.unreported_nodes)
        if not args.no_figures:
            from vsc_ros.analysis.figures import write_figures
            figures = write_figures(run_data, outcome.bag / "figures")
    return report, figures, health


def _bag_line(outcome, counts: dict) -> str:
    """Where the bag is, and whether every published message reached it."""
    missing = {t: c["published"] - c["recorded"] for t, c in counts.items()
               if c["recorded"] != c["published"]
               and not (c.get("published_by_last_process") and c["recorded"] > c["published"])}
    return f"bag: {outcome.bag}" + (
        f"  (NOT every message recorded: published - recorded = {missing}; the middleware reported "
        f"{ {t: c['lost'] for t, c in counts.items() if c['lost']} } lost)" if missing
        else "  (every published message recorded)") + f"; node logs: {outcome.log_dir}"


def _print_run(outcome, report: dict, figures: list) -> None:
    """The text report: title with the timing, metrics table, faults, bag, figures."""
    timing = outcome.timing
    latency = timing.get("latency_ms", {})
    if "dropped" in timing:   # a --manager run: the one loop thread's figures
        title = _manager_title(outcome, timing)
    else:
        title = (f"{outcome.scenario}: ROS {timing.get('mode')} run (domain {outcome.domain_id}, plant engine "
                 f"{outcome.plant_engine}), "
                 f"{timing.get('steps')} periods in {outcome.wall_s:.1f} s wall; {periods_text(timing)}; "
                 f"state-to-command latency p50 {latency.get('p50') or 0:.2f} ms, p99 {latency.get('p99') or 0:.2f} ms")
    if report["joints"]:
        print(format_summary(title, report["joints"]))
        if "limits" in report:
            from vsc_ros.core.limits import limit_lines
            print("\n".join(limit_lines(report["limits"])))
    else:
        print(title)
    causes = report["timing"].get("miss_causes")
    if causes and (causes["stale"] or causes["skipped"]):   # where the missed periods went, from the bag
        from vsc_ros.analysis.miss_causes import miss_causes_text

        print(miss_causes_text(causes))
    for line in outcome.fault_lines:
        print(f"fault: {line}")
    for takeover in report.get("takeovers", []):
        print(takeover_line(takeover))
    count = report["plant"].get("takeover_count")
    if count is not None and count > len(report.get("takeovers", [])):
        print(f"takeovers: {count} in all ({len(report['takeovers'])} listed)")
    for switch in report.get("switches", []):
        print(f"switch at {switch['t_s']:.3f} s: {switch['from']} -> {switch['to']}, effort before "
              f"{[round(v, 3) for v in switch['effort_before']]}, "
              f"after {[round(v, 3) for v in switch['effort_after']]}")
        in_bag = switch.get("in_bag") or {}
        if "effort_step_nm" in in_bag:
            print(f"  in the bag: effort step {[round(v, 3) for v in in_bag['effort_step_nm']]} N m at the switch, "
                  f"largest period-to-period change in the 100 ms before "
                  f"{[round(v, 3) for v in in_bag['largest_step_before_nm']]} N m")
    if "max_abs_deviation_from_ideal_rad" in report:
        print("max |q - ideal sliding-mode response| per joint: "
              + " / ".join(f"{v:.4f}" for v in report["max_abs_deviation_from_ideal_rad"]) + " rad")
    if outcome.bag is not None:
        print(_bag_line(outcome, report["counts"]))
    if figures:
        print(f"figures: {outcome.bag / 'figures'} ({len(figures)} PNG)")


def _manager_options(args) -> dict | None:
    """``--manager`` (and ``--switch T=NAME``): vsc_manager's parameters, or None for the separate graph."""
    if args.switch and not args.manager:
        raise CliError("--switch needs --manager (switching is the one-thread manager's)")
    if not args.manager:
        return None
    from vsc_ros.core.control_loop import parse_switch_schedule
    from vsc_ros.ros.node_parameters import CONTROLLER_KINDS

    switches = list(args.switch)
    try:
        schedule = parse_switch_schedule(switches, 1e-3)
    except ValueError as error:
        raise CliError(f"--switch: {error}") from None
    loaded = list(dict.fromkeys(schedule.values()))
    unknown = [name for name in loaded if name not in CONTROLLER_KINDS]
    if unknown:
        raise CliError(f"--switch: unknown controller {unknown[0]!r} (one of: {', '.join(CONTROLLER_KINDS)})")
    return {"controllers": loaded, "switch_schedule": switches} if switches else {}


def _manager_title(outcome, timing: dict) -> str:
    late = timing.get("tick_lateness_us") or {}
    text = (f"{outcome.scenario}: vsc_manager {timing.get('mode')} run (domain {outcome.domain_id}, plant engine "
            f"{outcome.plant_engine}), "
            f"{timing.get('steps')} periods in {outcome.wall_s:.1f} s wall; fresh commands "
            f"{timing.get('fresh_command_ratio', 0):.2%}, queue drops {timing.get('dropped')}, loop thread "
            f"{timing.get('loop_thread_cores') or 0:.2f} cores")
    if late:
        text += f"; tick lateness p50 {late['p50_us']:.0f} us, p99 {late['p99_us']:.0f} us, max {late['max_us']:.0f} us"
    return text


def cmd_run(args) -> int:
    from vsc_ros.orchestration import bringup

    progress = ProgressLine(quiet=args.json)
    try:
        outcome = bringup.run(bringup.RunOptions(
            args.scenario, duration=args.duration, mode=args.mode, out=args.out, overrides=args.set,
            domain_id=args.domain_id, record=not args.no_record, progress=progress, compose=args.compose,
            warn=warner("run"), respawn=args.respawn, on_command_timeout=args.on_command_timeout,
            manager=_manager_options(args), standby=args.standby, scheduling=scheduling_from_args(args, args.mode)))
    except bringup.RunError as error:
        raise CliError(str(error)) from None
    finally:
        progress.end()
    report, figures, health = _run_report(args, outcome)
    # a fault run that recovered (--respawn) reports its faults, as it did; any other run is judged
    report["degraded"] = [] if outcome.restarted_nodes else health.reasons()
    if args.json:
        print(json.dumps(report))
    else:
        _print_run(outcome, report, figures)
    if outcome.restarted_nodes:
        return 0
    return degraded_status("run", health, args.allow_degraded)


def add_commands(subparsers) -> None:
    """Register ``run`` on the ``vsc-ros`` subparsers."""
    run = subparsers.add_parser("run", help="run a scenario through ROS 2 (separate node processes), recorded")
    run.add_argument("scenario", help="scenario name (config/NAME.yaml) or a YAML file")
    run.add_argument("--duration", type=float, help="seconds (default: the scenario's)")
    run.add_argument("--mode", default=DEFAULT_MODE, choices=MODES)
    run.add_argument("--out", help="bag directory (default runs/<scenario>-<timestamp>/)")
    run.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="override a parameter")
    run.add_argument("--domain-id", type=int, help=f"ROS_DOMAIN_ID {DOMAIN_HELP}")
    run.add_argument("--no-record", action="store_true", help="do not record (no bag, no metrics)")
    run.add_argument("--no-figures", action="store_true", help="record and analyse, but draw no figures")
    run.add_argument("--json", action="store_true", help="print metrics, timing and bag as JSON")
    run.add_argument("--on-command-timeout", choices=ON_COMMAND_TIMEOUT, default=None,
                     help="realtime: what the plant does when commands stop: zero effort after 2 s (default), hold the "
                          "last command, or brake (lock the joints after 50 periods; the default with --respawn)")
    run.add_argument("--respawn", action="store_true",
                     help="restart the controller or trajectory node if it dies mid-run (as launch's respawn)")
    run.add_argument("--standby", action="store_true",
                     help="realtime: a hot-standby controller process beside the primary; it runs the law on every "
                          "state and takes over when commands stop (takeover_periods, 3); see "
                          "docs/realtime-and-faults.md")
    run.add_argument("--allow-degraded", action="store_true",
                     help=f"exit 0 for a run that was not controlled throughout (else {run_health.DEGRADED_EXIT})")
    run.add_argument("--compose", action="store_true",
                     help="run the nodes composed in one process on one executor (vsc_container)")
    run.add_argument("--manager", action="store_true",
                     help="run arm, controllers and reference in one loop thread (vsc_manager, ros2_control style)")
    run.add_argument("--switch", action="append", default=[], metavar="TIME=CONTROLLER",
                     help="with --manager: switch to CONTROLLER at TIME s of the run (e.g. 1.5=model_smc; "
                          "0 < TIME < duration, one per control period)")
    add_scheduling_options(run)
    run.set_defaults(func=cmd_run)
