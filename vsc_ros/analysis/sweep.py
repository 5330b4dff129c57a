"""Parameter sweeps over ROS-free simulations: the cartesian product of ``--vary`` values.

For each combination: the per-joint metrics of :mod:`vsc_ros.analysis.metrics` and, for IVSC step
scenarios, the largest deviation from the ideal sliding-mode response (14) (paper 003's robustness claim).
"""
from __future__ import annotations

from itertools import product

import numpy as np

from vsc_ros import scenarios
from vsc_ros.analysis.metrics import result_metrics


def parse_variations(assignments) -> dict[str, list[str]]:
    """``NAME=VALUE`` strings, a NAME repeated once per value, to {NAME: [VALUE, ...]} in order."""
    variations: dict[str, list[str]] = {}
    for assignment in assignments:
        if "=" not in assignment:
            raise scenarios.ScenarioError(f"--vary needs NAME=VALUE, got {assignment!r}")
        name, value = assignment.split("=", 1)
        variations.setdefault(name.strip(), []).append(value)
    return variations


def sweep(scenario: str, variations: dict[str, list[str]], fixed=(), duration: float | None = None) -> list[dict]:
    base = scenarios.apply_overrides(scenarios.load(scenario), list(fixed))
    if duration is not None:
        base = scenarios.apply_overrides(base, [f"duration={duration}"])
    names = list(variations)
    rows = []
    for values in product(*(variations[n] for n in names)):
        assignments = [f"{n}={v}" for n, v in zip(names, values)]
        params = scenarios.apply_overrides(base, assignments)
        built = scenarios.build(params)
        result = scenarios.run_simulation(built)
        joints = result_metrics(result)
        ideal = scenarios.ideal_response(params, result.t, len(result.joint_names))
        if ideal is not None:
            deviation = np.abs(result.q - ideal).max(axis=0)
            for row, value in zip(joints, deviation):
                row["max_ideal_deviation_rad"] = float(value)
        rows.append({"set": dict(zip(names, values)), "joints": joints})
    return rows


def format_sweep(scenario: str, rows: list[dict]) -> str:
    names = list(rows[0]["set"]) if rows else []
    has_ideal = bool(rows) and "max_ideal_deviation_rad" in rows[0]["joints"][0]
    head = "".join(f"{n:>22}" for n in names) + f"  {'joint':<12}{'settle s':>9}{'final |e|':>11}{'rms e':>10}" \
        f"{'peak |tau|':>11}{'tau TV':>11}" + (f"{'max |q - ideal|':>17}" if has_ideal else "")
    lines = [f"sweep of {scenario}: {len(rows)} runs", head]
    for row in rows:
        for i, joint in enumerate(row["joints"]):
            prefix = "".join(f"{v if i == 0 else '':>22}" for v in row["set"].values())
            line = (f"{prefix}  {joint['name']:<12}{joint['settling_time_s']:>9.3f}"
                    f"{joint['final_abs_error_rad']:>11.2e}{joint['rms_error_rad']:>10.3f}"
                    f"{joint['peak_abs_effort']:>11.1f}{joint['effort_total_variation']:>11.0f}")
            if has_ideal:
                line += f"{joint['max_ideal_deviation_rad']:>17.4f}"
            lines.append(line)
    return "\n".join(lines)
