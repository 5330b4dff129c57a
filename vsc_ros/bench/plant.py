"""``vsc-ros bench plant``: the two plant engines (rk4, mujoco) side by side on every arm with a rigid-body model.

Per case (a scenario, with the overrides MuJoCo needs: the PUMA of paper 003 read with k^2 about the centre
of mass, Corke's PUMA with ``plant.balance_inertia``):

* zero-effort fall: 1 s from q = 0.3 rad on every joint, both engines, max |q_mujoco - q_rk4| (rad);
* closed loop: the scenario run on both engines, max |q_mujoco - q_rk4| and the largest relative difference
  of any metric of :func:`vsc_ros.analysis.metrics.result_metrics` (|a - b| / max(|a|, |b|));
* step cost: microseconds per control period of each engine on the fall (median of ``rounds``, the engines
  alternating), the machine's load average beside it.
"""
from __future__ import annotations

import os
import time

import numpy as np

#: (scenario, overrides): the paper scenarios on arms MuJoCo takes
CASES = (
    ("tvsc_two_link_urdf", ()),
    ("ivsc_puma560", ("puma560.inertia_reference=com",)),
    ("ivsc_puma560_loaded", ("puma560.inertia_reference=com",)),
    ("ivsc_puma560_armstrong", ("plant.balance_inertia=true",)),
    ("ivsc_puma560_armstrong_loaded", ("plant.balance_inertia=true",)),
)
ENGINES = ("rk4", "mujoco")
FALL_START_RAD = 0.3


def _params(name: str, overrides, engine: str) -> dict:
    from vsc_ros import scenarios

    return scenarios.apply_overrides(scenarios.load(name), list(overrides) + [f"plant.engine={engine}"])


def fall(name: str, overrides=(), duration: float = 1.0) -> dict:
    """Zero-effort fall on both engines: trajectories (steps, n) per engine and the wall time per step."""
    from vsc_ros import scenarios
    from vsc_ros.core.simulation import make_integrator

    out = {}
    for engine in ENGINES:
        params = _params(name, overrides, engine)
        plant = scenarios.build_arm(params, nominal=False)
        n = plant.n_joints
        options = dict(scenarios.plant_options(params, n), initial_position=np.full(n, FALL_START_RAD),
                       initial_velocity=np.zeros(n), disturbance=None, effort_limits=np.zeros(n))
        integrator = make_integrator(plant, **options)
        steps = int(round(duration / integrator.control_period))
        q, zero = np.empty((steps, n)), np.zeros(n)
        start = time.perf_counter()
        for k in range(steps):
            integrator.advance(zero)
            q[k] = integrator.q
        out[engine] = (q, (time.perf_counter() - start) / steps * 1e6)
    return out


def relative_metric_difference(a: list[dict], b: list[dict]) -> float:
    """The largest |x - y| / max(|x|, |y|) over every numeric metric of every joint (0 where both are 0);
    inf where one run has a metric (e.g. a settling time) the other lacks."""
    worst = 0.0
    for row_a, row_b in zip(a, b):
        for key, x in row_a.items():
            y = row_b[key]
            if key == "name" or (x is None and y is None):
                continue
            if x is None or y is None:
                return float("inf")
            scale = max(abs(x), abs(y))
            worst = max(worst, abs(x - y) / scale if scale else 0.0)
    return worst


def closed_loop(name: str, overrides=(), duration: float | None = None) -> dict:
    """The scenario on both engines: max |dq| (rad) and the largest relative metric difference."""
    from vsc_ros import scenarios
    from vsc_ros.analysis.metrics import result_metrics

    results = {engine: scenarios.run_simulation(scenarios.build(_params(name, overrides, engine)), duration)
               for engine in ENGINES}
    rk4, mujoco = results["rk4"], results["mujoco"]
    return {"max_abs_dq_rad": float(np.max(np.abs(mujoco.q - rk4.q))),
            "max_rel_metric_difference": relative_metric_difference(result_metrics(rk4), result_metrics(mujoco)),
            "metrics": {engine: result_metrics(r) for engine, r in results.items()}}


def benchmark_plant(rounds: int = 3, closed_loop_duration: float | None = None) -> dict:
    """Every case of :data:`CASES`: fall agreement, closed-loop agreement, step cost per engine."""
    rows = []
    for name, overrides in CASES:
        costs = {engine: [] for engine in ENGINES}
        for _ in range(rounds):
            runs = fall(name, overrides)
            for engine in ENGINES:
                costs[engine].append(runs[engine][1])
        loop = closed_loop(name, overrides, closed_loop_duration)
        rows.append({"scenario": name, "overrides": list(overrides),
                     "fall_max_abs_dq_rad": float(np.max(np.abs(runs["mujoco"][0] - runs["rk4"][0]))),
                     "closed_loop_max_abs_dq_rad": loop["max_abs_dq_rad"],
                     "closed_loop_max_rel_metric_difference": loop["max_rel_metric_difference"],
                     "step_us": {engine: float(np.median(v)) for engine, v in costs.items()}})
    return {"cases": rows, "load_average": list(os.getloadavg()), "cpus": os.cpu_count()}


def format_plant_table(report: dict) -> str:
    lines = ["plant engines: rk4 (this project's RK4 over Pinocchio's ABA) vs mujoco (MuJoCo RK4), 1 substep",
             f"{'scenario':32s} {'fall max|dq|':>13s} {'loop max|dq|':>13s} {'metric rel':>11s} "
             f"{'rk4 us/step':>12s} {'mujoco us/step':>15s}"]
    for row in report["cases"]:
        lines.append(f"{row['scenario']:32s} {row['fall_max_abs_dq_rad']:13.2e} "
                     f"{row['closed_loop_max_abs_dq_rad']:13.2e} {row['closed_loop_max_rel_metric_difference']:11.2e} "
                     f"{row['step_us']['rk4']:12.1f} {row['step_us']['mujoco']:15.1f}")
    load = report["load_average"]
    overrides = [row["scenario"] + ": " + ", ".join(row["overrides"]) for row in report["cases"] if row["overrides"]]
    lines.append("overrides on both engines: " + "; ".join(overrides))
    lines.append(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {report['cpus']} CPUs "
                 "(shared machine: step costs measured under that load)")
    return "\n".join(lines)
