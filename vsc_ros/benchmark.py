"""Per-step compute cost of the controllers, measured side by side on the same states.

The states come from one simulation of the arm's TVSC scenario. Each round times every controller
over all states, in a rotated order so no controller always runs first (machines here are noisy);
the report gives the median over rounds, in microseconds per control step, and the ratio TVSC /
full-model SMC, which is the paper-000 claim ("calculation time can be greatly decreased").
"""
from __future__ import annotations

import time

import numpy as np

CONTROLLERS = ("tvsc", "model_smc", "ivsc", "computed_torque")


def benchmark_controllers(arm: str = "two_link", samples: int = 2000, rounds: int = 7) -> dict:
    from vsc_ros import scenarios

    source = scenarios.build(scenarios.load(f"tvsc_{arm}"))
    duration = samples * source.params["control_period"]
    result = scenarios.run_simulation(source, duration)
    references = [source.reference(t) for t in result.t]
    states = list(zip(result.q, result.q_dot))
    controllers = {name: scenarios.build(scenarios.load(f"{name}_{arm}")).controller
                   for name in CONTROLLERS}
    timings: dict[str, list[float]] = {name: [] for name in CONTROLLERS}
    for round_index in range(rounds):
        order = CONTROLLERS[round_index % len(CONTROLLERS):] + CONTROLLERS[:round_index % len(CONTROLLERS)]
        for name in order:
            controller = controllers[name]
            controller.reset()
            update = controller.update
            start = time.perf_counter()
            for (q, q_dot), (q_ref, q_ref_dot, q_ref_ddot) in zip(states, references):
                update(q, q_dot, q_ref, q_ref_dot, q_ref_ddot)
            timings[name].append((time.perf_counter() - start) / len(states) * 1e6)
    per_step = {name: float(np.median(values)) for name, values in timings.items()}
    parts = _law_parts(controllers["tvsc"], controllers["model_smc"], states, rounds)
    return {
        "arm": arm,
        "samples": len(states),
        "rounds": rounds,
        "per_step_us": per_step,
        "tvsc_over_model_smc": per_step["tvsc"] / per_step["model_smc"],
        # what TVSC replaces (tau*, mu* from the model) against what replaces it (look-up + averaging);
        # the rest of the law is common to both, so even a free look-up leaves this ratio:
        "parts_us": parts,
        "ratio_with_free_lookup": (per_step["tvsc"] - parts["table_lookup"] - parts["averaging"])
        / per_step["model_smc"],
    }


def _law_parts(tvsc, model_smc, states, rounds: int) -> dict:
    """Median per-call cost (us) of the table look-up, the averaging (22) and the model's tau*, mu*."""
    tables, model, c = tvsc.tables, model_smc.model, model_smc.c
    previous = tables.nearest(states[0][0])[0]

    def model_terms(q, q_dot):
        inertia = model.mass_matrix(q)
        return model.bias(q, q_dot) - inertia @ (c * q_dot), inertia

    parts = {"table_lookup": lambda q, q_dot: tables.nearest(q),
             "averaging": lambda q, q_dot: 0.5 * (previous + previous),
             "model_tau_mu": model_terms}
    result = {}
    for name, part in parts.items():
        runs = []
        for _ in range(rounds):
            start = time.perf_counter()
            for q, q_dot in states:
                part(q, q_dot)
            runs.append((time.perf_counter() - start) / len(states) * 1e6)
        result[name] = float(np.median(runs))
    return result


def format_controller_table(report: dict) -> str:
    lines = [f"controller step cost on {report['arm']} ({report['samples']} states x {report['rounds']} "
             f"rounds, median)", f"{'controller':<18}{'us/step':>10}{'vs model_smc':>14}"]
    base = report["per_step_us"]["model_smc"]
    for name, value in report["per_step_us"].items():
        lines.append(f"{name:<18}{value:>10.1f}{value / base:>14.2f}")
    parts = report["parts_us"]
    lines.append(f"inside: table look-up {parts['table_lookup']:.1f} us + averaging {parts['averaging']:.1f} us "
                 f"replace the model's tau*, mu* ({parts['model_tau_mu']:.1f} us); the rest of the law is common, "
                 f"so a free look-up would still give {report['ratio_with_free_lookup']:.2f}")
    return "\n".join(lines)
