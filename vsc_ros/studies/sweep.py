"""Parameter sweeps over ROS-free simulations: the cartesian product of ``--vary`` values.

For each combination: the per-joint metrics of :mod:`vsc_ros.analysis.metrics` and, for IVSC step
scenarios, the largest deviation from the ideal sliding-mode response (14) (paper 003's robustness claim).
The runs go through the study engine (Dask), as ``vsc-ros montecarlo``'s do.
"""
from __future__ import annotations

from itertools import product

from vsc_ros import scenarios


def parse_variations(assignments) -> dict[str, list[str]]:
    """``NAME=VALUE`` strings, a NAME repeated once per value, to {NAME: [VALUE, ...]} in order."""
    variations: dict[str, list[str]] = {}
    for assignment in assignments:
        if "=" not in assignment:
            raise scenarios.ScenarioError(f"--vary needs NAME=VALUE, got {assignment!r}")
        name, value = assignment.split("=", 1)
        variations.setdefault(name.strip(), []).append(value)
    return variations


def sweep(scenario: str, variations: dict[str, list[str]], fixed=(), duration: float | None = None,
          engine=None) -> list[dict]:
    """Every combination of ``variations`` (grid order), run on ``engine`` (:mod:`vsc_ros.studies.engine`).

    Combinations that differ only in plant parameters share one batched simulation; the others run as
    separate tasks, in parallel on the engine's workers.
    """
    base = scenarios.apply_overrides(scenarios.load(scenario), list(fixed))
    if duration is not None:
        base = scenarios.apply_overrides(base, [f"duration={duration}"])
    names = list(variations)
    combinations = list(product(*(variations[n] for n in names)))
    grid = [scenarios.apply_overrides(base, [f"{n}={v}" for n, v in zip(names, values)]) for values in combinations]
    for params in grid:
        scenarios.build(params)  # refuse a bad combination before any work
    results = engine.run(grid, base["duration"]) if grid else []
    rows = []
    for values, params, result in zip(combinations, grid, results):
        if result["diverged_at_s"] is not None:
            raise FloatingPointError(f"{dict(zip(names, values))}: plant state diverged at t = "
                                     f"{result['diverged_at_s']:.4f} s")
        rows.append({"set": dict(zip(names, values)), "joints": result["joints"]})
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
            settle = joint['settling_time_s']
            line = (f"{prefix}  {joint['name']:<12}{'-' if settle is None else format(settle, '.3f'):>9}"
                    f"{joint['final_abs_error_rad']:>11.2e}{joint['rms_error_rad']:>10.3f}"
                    f"{joint['peak_abs_effort']:>11.1f}{joint['effort_total_variation']:>11.0f}")
            if has_ideal:
                line += f"{joint['max_ideal_deviation_rad']:>17.4f}"
            lines.append(line)
    return "\n".join(lines)
