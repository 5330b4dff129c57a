"""``vsc-ros bench faults``: what a fault costs the arm, per fault kind and per recovery mode (issue 21).

Each run is ``vsc-ros run tvsc_two_link --mode realtime`` (1 kHz, separate processes, recorded) with one fault
injected at a random time in ``FAULT_WINDOW_S`` (1-2 s) of the plant's loop:

* ``controller_kill``: SIGKILL of the controller (with a standby: of the one commanding, from its role lines);
* ``controller_stop``: SIGSTOP of it for ``STOP_S`` (0.2 s), then SIGCONT;
* ``trajectory_kill``: SIGKILL of the trajectory node;
* ``none``: no fault, the baseline of the same machine in the same invocation (its "outage" is the longest run
  without a fresh command in the same window, what the machine's load alone does);

in each mode of :data:`MODES`: ``respawn`` (``--respawn``: a dead node is restarted, the plant brakes after 50
periods without a fresh command) and ``standby`` (``--standby --respawn``: a hot-standby controller takes over,
the dead one is restarted as the new standby; the trajectory node is restarted as with ``respawn``).

Measured from each run's bag (:mod:`vsc_ros.analysis.command_stream`, :func:`vsc_ros.analysis.run_data.load_run`):
the periods without a fresh command of the fault's outage (the longest such run overlapping the first 0.1 s
after the fault), the largest |q - q_ref| during the outage (from the fault to the first fresh command after it,
or to the restarted trajectory node's first chunk, or to SIGCONT, whichever is last) and after it, the final
|e|, how far the arm moved while braked, and, with a standby, the takeover the plant logged. Per fault and mode:
medians over ``repeat`` runs, and the issue's targets counted (final |e| <= 0.01 rad; moved < 0.01 rad while
braked; at most 5 periods without a fresh command at a takeover; step within the 100 ms before). The machine's
load average is printed with it: these are wall-clock runs on a shared machine.
"""
from __future__ import annotations

import os
import random
import signal
import statistics
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

SCENARIO = "tvsc_two_link"
#: ``none``: the baseline, the same run without a fault, measured in the same invocation
FAULTS = ("none", "controller_kill", "controller_stop", "trajectory_kill")
MODES = {"respawn": {"respawn": True}, "standby": {"respawn": True, "standby": True}}
FAULT_WINDOW_S = (1.0, 2.0)
STOP_S = 0.2
#: the issue's targets
FINAL_ERROR_RAD = 0.01
BRAKED_MOTION_RAD = 0.01
TAKEOVER_PERIODS_MAX = 5


class FaultInjector:
    """A ``monitor`` (:class:`vsc_ros.orchestration.bringup.RunOptions`): signals one node process once the
    plant's loop has run ``at_s``."""

    def __init__(self, fault: str, at_s: float):
        self.fault, self.at_s = fault, at_s
        self.target: str | None = None
        self.wall_ns: int | None = None      # time.time_ns() of the signal (the states' stamps are on this clock)
        self.loop_t_s: float | None = None   # the same as s since the loop start

    def _target(self, graph) -> str | None:
        if self.fault == "trajectory_kill":
            return "trajectory_publisher"
        controllers = [name for name in graph.processes if name.startswith("tvsc_controller")]
        if len(controllers) == 1:
            return controllers[0]
        active = [name for name in controllers if (graph.roles(name) or [("passive",)])[-1][0] == "active"]
        return active[0] if len(active) == 1 else None

    def __call__(self, graph) -> None:
        if self.wall_ns is not None:
            return
        if self.fault == "none":   # the baseline: the moment is noted, nothing is signalled
            marks = graph.loop_marks()
            if "start" in marks and time.monotonic() - marks["start"][1] >= self.at_s:
                self.target, self.wall_ns = "-", time.time_ns()
                self.loop_t_s = time.monotonic() - marks["start"][1]
            return
        marks = graph.loop_marks()
        if "start" not in marks or time.monotonic() - marks["start"][1] < self.at_s:
            return
        target = self._target(graph)
        if target is None:
            return   # two active for a moment (a swap): try at the next poll
        pid = graph.processes[target].pid
        self.target, self.wall_ns = target, time.time_ns()
        self.loop_t_s = time.monotonic() - marks["start"][1]
        if self.fault == "controller_stop":
            os.kill(pid, signal.SIGSTOP)
            threading.Timer(STOP_S, os.kill, (pid, signal.SIGCONT)).start()
        else:
            os.kill(pid, signal.SIGKILL)


def one_run(fault: str, mode: str, duration: float, rng: random.Random, work: Path,
            scheduling: dict | None = None) -> dict:
    """One run with one fault; its figures (see the module docstring). ``scheduling``: as ``vsc-ros run
    --realtime-priority / --cpu-affinity / --lock-memory`` (None: the run's defaults)."""
    from vsc_ros.analysis.command_stream import read_command_stream
    from vsc_ros.analysis.run_data import load_run
    from vsc_ros.orchestration import bringup

    injector = FaultInjector(fault, rng.uniform(*FAULT_WINDOW_S))
    bag = work / f"{fault}-{mode}-{time.time_ns()}"
    load = os.getloadavg()[0]
    outcome = bringup.run(bringup.RunOptions(SCENARIO, duration=duration, mode="realtime", out=str(bag),
                                             monitor=injector, scheduling=scheduling, **MODES[mode]))
    if injector.wall_ns is None:
        raise bringup.RunError(f"bench faults: the {fault} was never injected (the run ended first)")
    stream = read_command_stream(bag)
    run = load_run(bag)
    t_fault = (injector.wall_ns - stream.first_stamp_ns) / 1e9
    start, length = stream.outage(t_fault, t_fault + 0.1)
    end = stream.t_s(start + length) if length else t_fault
    for entry in outcome.faults:
        if (entry["node"] == injector.target and entry.get("restarted_after_s") is not None
                and fault == "trajectory_kill"):
            end = max(end, t_fault + entry["restarted_after_s"])
    if fault == "controller_stop":
        end = max(end, t_fault + STOP_S)
    t = (run.stamps_ns - stream.first_stamp_ns) / 1e9   # the stream's time: s since the first state
    error = np.max(np.abs(run.q - run.q_ref), axis=1)
    during = error[(t >= t_fault) & (t <= end)]
    after = error[t > end]
    plant = outcome.reports.get("plant_sim", {})
    brakes = plant.get("brakes") or {}
    braked_motion = []
    for event in brakes.get("events", []):
        released = event.get("released_at_s")
        inside = (t >= event["engaged_at_s"] + 1e-6) & (t <= (released if released is not None else t[-1]))
        if np.any(inside):
            braked_motion.append(float(np.max(np.abs(run.q[inside] - np.asarray(event["position"])))))
    takeovers = [t for t in outcome.takeovers if t["t_s"] >= t_fault - 0.01]
    # the fault's takeover: the first one away from the signalled controller after the signal (others are swaps)
    taken = [t for t in takeovers if t["from"] == injector.target]
    uncovered = max((sum((report.get("reference_not_covering") or {}).values())
                     for name, report in outcome.reports.items() if name.startswith("tvsc_controller")), default=0)
    # the longest the plant went without a state after the fault (stamps: the plant's own grid); a plant loop
    # that stalls (it did for 1 s + 1.3 s on Fast DDS's shared memory after a SIGKILL) shows here
    stamps_after = run.stamps_ns[t >= t_fault]
    longest_gap_ms = float(np.max(np.diff(stamps_after)) / 1e6) if len(stamps_after) > 1 else None
    result = {
        "fault": fault, "mode": mode, "target": injector.target, "fault_t_s": round(t_fault, 4),
        "longest_state_gap_ms": longest_gap_ms,
        "outage_periods": length, "outage_end_t_s": round(end, 4),
        "max_error_during_rad": float(np.max(during)) if during.size else None,
        "max_error_after_rad": float(np.max(after)) if after.size else None,
        "final_error_rad": max(j["final_abs_error_rad"] for j in run.metrics()),
        "states_without_reference": uncovered,
        "brake_engagements": brakes.get("engaged", 0), "braked_motion_rad": max(braked_motion, default=None),
        "takeovers_after_fault": len(takeovers), "takeover_count": len(outcome.takeovers),
        "takeover": taken[0] if taken else None,
        "faults": outcome.faults,
        "deadline_miss_ratio": outcome.timing.get("deadline_miss_ratio"),
        "skipped_periods": outcome.timing.get("skipped_periods"),
        "periods_without_fresh_command": stream.without_fresh,
        "plant_deadline_misses": round(outcome.timing.get("deadline_miss_ratio", 0.0) * outcome.timing.get("steps", 0)),
        "load_avg_1min": load,
    }
    return result


def _median(values):
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def summarize(runs: list[dict], faults, modes) -> list[dict]:
    """Per fault and mode: medians over the runs of :func:`one_run` and the issue's targets counted."""
    summary = []
    for fault in faults:
        for mode in modes:
            these = [r for r in runs if r["fault"] == fault and r["mode"] == mode]
            takeovers = [r["takeover"] for r in these if r["takeover"]]
            without_fresh = [t.get("periods_without_fresh_command") for t in takeovers]
            summary.append({
                "fault": fault, "mode": mode, "runs": len(these),
                "outage_periods": _median(r["outage_periods"] for r in these),
                "max_error_during_rad": _median(r["max_error_during_rad"] for r in these),
                "max_error_after_rad": _median(r["max_error_after_rad"] for r in these),
                "final_error_rad": _median(r["final_error_rad"] for r in these),
                "final_within_target": sum(r["final_error_rad"] <= FINAL_ERROR_RAD for r in these),
                "braked_runs": sum(r["braked_motion_rad"] is not None for r in these),
                "braked_still": sum(r["braked_motion_rad"] is not None and r["braked_motion_rad"] < BRAKED_MOTION_RAD
                                    for r in these),
                "takeover_runs": len(takeovers),
                "takeover_periods_without_fresh": _median(without_fresh),
                # 0 periods is within the target too (an `or` default once counted it as a miss)
                "takeover_within_periods": sum(n is not None and n <= TAKEOVER_PERIODS_MAX for n in without_fresh),
                "takeover_step_within_history": sum(bool(t.get("step_within_history")) for t in takeovers),
                "states_without_reference": _median(r["states_without_reference"] for r in these),
                "deadline_miss_ratio": _median(r["deadline_miss_ratio"] for r in these),
                "longest_state_gap_ms": max((r["longest_state_gap_ms"] for r in these
                                             if r["longest_state_gap_ms"] is not None), default=None),
            })
    return summary


def bench_faults(repeat: int = 5, duration: float = 8.0, faults=FAULTS, modes=tuple(MODES), seed: int | None = None,
                 progress=None, keep: str | None = None, scheduling: dict | None = None) -> dict:
    """Every fault in every mode ``repeat`` times; returns the report (``vsc-ros bench faults --json``)."""
    rng = random.Random(seed)
    load_before = os.getloadavg()
    runs = []
    with tempfile.TemporaryDirectory(prefix="vsc_ros-faults-") as tmp:
        work = Path(keep) if keep else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        for fault in faults:
            for mode in modes:
                for index in range(repeat):
                    if progress:
                        progress(f"{fault} / {mode} run {index + 1} of {repeat}")
                    runs.append(one_run(fault, mode, duration, rng, work, scheduling))
    summary = summarize(runs, faults, modes)
    return {"scenario": SCENARIO, "repeat": repeat, "duration_s": duration, "fault_window_s": list(FAULT_WINDOW_S),
            "stop_s": STOP_S, "targets": {"final_error_rad": FINAL_ERROR_RAD, "braked_motion_rad": BRAKED_MOTION_RAD,
                                          "takeover_periods_max": TAKEOVER_PERIODS_MAX},
            "load_avg": {"before": list(load_before), "after": list(os.getloadavg()), "cpus": os.cpu_count()},
            "scheduling": scheduling, "summary": summary, "runs": runs}


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def format_bench_faults(report: dict) -> str:
    lines = [f"faults (none = no fault, the baseline): {report['scenario']} realtime 1 kHz, "
             f"{report['duration_s']:g} s runs, fault at a random time in "
             f"{report['fault_window_s'][0]:g}-{report['fault_window_s'][1]:g} s, medians of {report['repeat']} run(s)",
             f"{'fault':<17}{'mode':<9}{'outage':>7}{'|e| during':>11}{'|e| after':>10}{'final |e|':>10}"
             f"{'<=0.01':>7}{'braked still':>13}{'takeover':>9}{'<=5':>5}{'step ok':>8}{'no ref':>8}{'misses':>8}"
             f"{'gap ms':>8}"]
    for s in report["summary"]:
        n = s["runs"]
        lines.append(
            f"{s['fault']:<17}{s['mode']:<9}{_fmt(s['outage_periods'], '.0f'):>7}"
            f"{_fmt(s['max_error_during_rad'], '.3f'):>11}{_fmt(s['max_error_after_rad'], '.3f'):>10}"
            f"{_fmt(s['final_error_rad'], '.4f'):>10}{s['final_within_target']:>5}/{n}"
            f"{s['braked_still']:>10}/{s['braked_runs']}"
            f"{_fmt(s['takeover_periods_without_fresh'], '.0f'):>9}"
            f"{s['takeover_within_periods']:>3}/{s['takeover_runs']}"
            f"{s['takeover_step_within_history']:>6}/{s['takeover_runs']}"
            f"{_fmt(s['states_without_reference'], '.0f'):>8}{_fmt(s['deadline_miss_ratio'], '.1%'):>8}"
            f"{_fmt(s['longest_state_gap_ms'], '.0f'):>8}")
    lines.append("outage: periods without a fresh command (the fault's); |e| in rad, max over joints; braked still: "
                 "runs whose arm moved < 0.01 rad while braked / runs that braked; takeover: periods without a fresh "
                 "command at the standby's takeover (median), <=5 and step ok (effort step <= the largest "
                 "period-to-period change in the 100 ms before, every joint) counted over the runs with a takeover; "
                 "no ref: states the controller had no reference for; misses: the plant's deadline-miss share; "
                 "gap ms: the longest the plant went without a state after the fault (max over the runs; 1 ms is "
                 "none)")
    load = report["load_avg"]
    lines.append(f"load average {' '.join(f'{v:.2f}' for v in load['before'])} -> "
                 f"{' '.join(f'{v:.2f}' for v in load['after'])} on {load['cpus']} CPUs (shared machine)")
    return "\n".join(lines)
