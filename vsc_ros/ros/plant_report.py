"""What ``plant_sim`` reports: its timing (every period fresh, stale or skipped; latency, tick lateness, the loop's
CPU), its ``/diagnostics`` status and the fields of its shutdown report, read from the node's counters."""
from __future__ import annotations

import sys

from diagnostic_msgs.msg import DiagnosticStatus

from vsc_ros.core.statistics import summary
from vsc_ros.ros import health


def plant_timing(plant) -> dict:
    """The run's periods (:func:`vsc_ros.ros.health.period_counts`), latency and loop CPU."""
    latency = summary(plant.latency.values, (50, 99), unit=1e3)  # us -> ms
    steps = plant.integrator.step_index
    cpu = {}
    if "start" in plant.loop_cpu and "end" in plant.loop_cpu:
        (cpu0, wall0), (cpu1, wall1) = plant.loop_cpu["start"], plant.loop_cpu["end"]
        cpu = {"loop_wall_s": wall1 - wall0, "loop_cpu_s": cpu1 - cpu0}
    lateness = plant.tick_lateness.summary(None)
    if plant.mode == "realtime" and cpu.get("loop_wall_s"):
        cpu["overruns"] = plant.overruns
        cpu["realtime_factor"] = steps * plant.period_ns / 1e9 / cpu["loop_wall_s"]
    return {"mode": plant.mode, "steps": steps, **health.period_counts(
                steps, plant.fresh_periods, plant.deadline_misses, plant.skipped_periods),
            "latency_ms": latency, **cpu,
            **({"tick_lateness_us": lateness} if lateness else {}),
            **({"t0_offset_us": plant.handshake.t0_offset_us, "t0_offset_bound_us": plant.handshake.t0_offset_bound_us}
               if plant.handshake.t0_offset_us is not None else {})}


def plant_diagnostics(plant):
    """(level, message, values) of the plant's ``/diagnostics`` status."""
    grown = plant.diagnostics.new_since_last
    rejected = grown("rejected", plant.rejects.total)
    # zero effort before the first command is the start of a realtime run (the controller not yet answering)
    zeroed = grown("zeroed", plant.zeroed_samples - plant.zeroed_before_first_command)
    braked = grown("braked", plant.brakes["samples"])
    # realtime: the share of the last second's periods with a fresh command, judged from the second after the one
    # the first command came in (before it, the arm rests at the start under zero effort: every fail-safe mode)
    periods = grown("periods", plant.integrator.step_index)
    fresh = grown("fresh", plant.fresh_periods)
    commanding = plant.latest_command_wall is not None
    judged = commanding and grown("commanding", int(commanding)) == 0
    starved = plant.mode == "realtime" and judged and periods > 0 and fresh / periods < health.FRESH_SHARE_FLOOR
    # in the fail-safe now: no command came since it was entered (command_timeout, or the brakes)
    failsafe = plant.failsafe_for is not None and plant.failsafe_for == plant.latest_command_wall
    level, message = DiagnosticStatus.OK, plant.status
    if failsafe or braked or plant.braked:
        action = {"zero": "zero effort", "hold": "holding the last command", "brake": "brakes engaged"}
        level, message = DiagnosticStatus.ERROR, (f"{plant.status}; no commands within command_timeout: "
                                                  f"{action.get(plant.on_command_timeout, plant.on_command_timeout)}")
    elif zeroed:
        level, message = DiagnosticStatus.ERROR, (f"{plant.status}; no commands within command_timeout: zero effort "
                                                  f"({zeroed} periods in the last second)")
    elif rejected:
        level, message = DiagnosticStatus.WARN, f"{plant.status}; {rejected} rejected commands in the last second"
    elif starved:
        level, message = DiagnosticStatus.WARN, (f"{plant.status}; fresh commands {100 * fresh / periods:.0f} % of "
                                                 f"the last second's periods")
    return level, message, {
        "sim_time_s": plant.integrator.time, "steps": plant.integrator.step_index, "mode": plant.mode,
        "fresh_periods": plant.fresh_periods, "deadline_misses": plant.deadline_misses,
        "skipped_periods": plant.skipped_periods, "overruns": plant.overruns,
        "fresh_share": plant.fresh_periods / plant.integrator.step_index if plant.integrator.step_index else 0.0,
        "effort_limited_samples": plant.integrator.limited_count, "zero_effort_samples": plant.zeroed_samples,
        "zero_effort_before_first_command": plant.zeroed_before_first_command,
        "braked_samples": plant.brakes["samples"],
        "rejected_total": plant.rejects.total, "rejected": dict(plant.rejects.counts),
        "latency": plant.latency.summary()}


def plant_report(plant) -> dict:
    """The shutdown report's fields beyond the message counts."""
    return {
        "timing": plant_timing(plant), "rejected": dict(plant.rejects.counts),
        "effort_limited_samples": plant.integrator.limited_count, "zero_effort_samples": plant.zeroed_samples,
        "zero_effort_before_first_command": plant.zeroed_before_first_command, "status": plant.status,
        "on_command_timeout": plant.on_command_timeout, "brakes": plant.brake_report(),
        "redundancy": plant.arbiter.report(), "scheduling": plant.scheduling}


def judge_run(plant) -> None:
    """A run that got to its end but was not controlled throughout (:mod:`vsc_ros.ros.health`: zero effort
    after the first command, far too few fresh commands) ends the plant's process with exit status 3 and one
    line, as ``vsc-ros run`` would (``ros2 run`` / ``ros2 launch``); ``allow_degraded`` accepts it (and
    ``vsc-ros run``, which judges the run from its bag, sets it)."""
    if plant.status != "done":
        return
    line = health.degraded_line(plant.get_name(), health.from_reports(
        {plant.get_name(): plant_report(plant)}, plant=plant.get_name()))
    if line is None:
        return
    if plant.get_parameter("allow_degraded").value:
        plant.get_logger().warning(line.split(" (exit status")[0] + " (allowed)")
        return
    print(line, file=sys.stderr, flush=True)
    plant.exit_code = health.DEGRADED_EXIT
