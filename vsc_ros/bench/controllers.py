"""Per-step compute cost of the controllers, measured side by side on the same states.

The states come from one simulation of the arm's TVSC scenario. Every registered law is timed
(:mod:`vsc_ros.core.control.registry`; one without a shipped ``<law>_<arm>`` scenario is built from the TVSC
scenario with its own defaults, :func:`vsc_ros.scenarios.controller_params`). Each round times every controller
over all states, in a rotated order so no controller always runs first (machines here are noisy);
the report gives the median over rounds, in microseconds per control step, and the ratio TVSC /
full-model SMC, which is the paper-000 claim ("calculation time can be greatly decreased").
"""
from __future__ import annotations

import time

import numpy as np



def _controllers(source_params: dict, arm: str) -> dict:
    """name -> law of every registered controller that can be built for ``arm`` (one line on stderr for one
    that cannot: it needs parameters without defaults and the arm has no scenario of it)."""
    import sys

    from vsc_ros import scenarios
    from vsc_ros.core.control import registry

    built = {}
    for name in registry.names():
        try:
            params = (scenarios.load(f"{name}_{arm}") if f"{name}_{arm}" in scenarios.scenario_names()
                      else scenarios.controller_params(source_params, name))
            built[name] = scenarios.build(params).controller
        except scenarios.ScenarioError as error:
            print(f"bench controllers: {name} left out on {arm}: {error}", file=sys.stderr)
    return built


def benchmark_controllers(arm: str = "two_link", samples: int = 2000, rounds: int = 7) -> dict:
    from vsc_ros import scenarios

    source = scenarios.build(scenarios.load(f"tvsc_{arm}"))
    duration = samples * source.params["control_period"]
    result = scenarios.run_simulation(source, duration)
    references = [source.reference(t) for t in result.t]
    states = list(zip(result.q, result.q_dot))
    controllers = _controllers(source.params, arm)
    names = tuple(controllers)
    timings: dict[str, list[float]] = {name: [] for name in names}
    for round_index in range(rounds):
        order = names[round_index % len(names):] + names[:round_index % len(names)]
        for name in order:
            controller = controllers[name]
            controller.reset()
            update = controller.update
            start = time.perf_counter()
            for (q, q_dot), (q_ref, q_ref_dot, q_ref_ddot) in zip(states, references):
                update(q, q_dot, q_ref, q_ref_dot, q_ref_ddot)
            timings[name].append((time.perf_counter() - start) / len(states) * 1e6)
    per_step = {name: float(np.median(values)) for name, values in timings.items()}
    report = {"arm": arm, "samples": len(states), "rounds": rounds, "per_step_us": per_step}
    # paper 000's claim: TVSC against the full-model SMC it approximates; what TVSC replaces (tau*, mu* from the
    # model) against what replaces it (look-up + averaging); the rest of the law is common to both, so even a
    # free look-up leaves ratio_with_free_lookup
    parts = _law_parts(controllers["tvsc"], controllers["model_smc"], states, rounds)
    report.update(tvsc_over_model_smc=per_step["tvsc"] / per_step["model_smc"], parts_us=parts,
                  ratio_with_free_lookup=(per_step["tvsc"] - parts["table_lookup"] - parts["averaging"])
                  / per_step["model_smc"])
    report["model_us"] = _model_evaluation(controllers["model_smc"].model, states, rounds)
    return report


def _model_evaluation(model, states, rounds: int) -> dict:
    """Median per-call cost (us) of the model evaluations the model-based laws need, on the same states:
    M(q) and h + g through the arm model, and for a Pinocchio arm the bare ``pin.crba`` and ``pin.rnea``
    (q_ddot = 0) underneath, so the wrapper's own cost shows."""
    parts = {"M(q)": lambda q, q_dot: model.mass_matrix(q), "h+g": lambda q, q_dot: model.bias(q, q_dot)}
    if hasattr(model, "model") and hasattr(model, "data"):
        import pinocchio as pin
        zero = np.zeros(model.model.nv)
        parts["pin.crba"] = lambda q, q_dot: pin.crba(model.model, model.data, q)
        parts["pin.rnea"] = lambda q, q_dot: pin.rnea(model.model, model.data, q, q_dot, zero)
    return _median_us(parts, states, rounds)


def _median_us(parts: dict, states, rounds: int) -> dict:
    """name -> the median over ``rounds`` of the mean cost (us) of ``part(q, q_dot)`` over ``states``."""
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
    return _median_us(parts, states, rounds)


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
    lines.append("model evaluations, same states: " + ", ".join(f"{name} {value:.1f} us"
                                                             for name, value in report["model_us"].items()))
    return "\n".join(lines)


# --- Monte Carlo throughput -----------------------------------------------------------------------
#: per scenario: samples of the study (the scenario's default uncertainty, seed 0), seconds per sample,
#: samples of the one-at-a-time baseline
MONTECARLO_CASES = {"tvsc_two_link": (4096, 1.0, 6), "ivsc_puma560": (256, 1.0, 6)}


def _study_rows(name: str, samples: int, duration: float) -> list[dict]:
    """The scenario's shipped Monte Carlo study (its ``montecarlo.vary``), ``samples`` rows, seed 0."""
    from vsc_ros.studies import montecarlo

    base = montecarlo.study_rows_base(name, (), duration)
    variations = [montecarlo.parse_variation(t) for t in base["montecarlo.vary"]]
    return montecarlo.sample_rows(base, montecarlo.draw_samples(base, variations, samples, 0), samples)


def _engine_rate(engine, rows, duration: float) -> float:
    """Simulated seconds per wall second of ``rows`` on the Dask ``engine``."""
    import time

    start = time.perf_counter()
    engine.run(rows, duration)
    return len(rows) * duration / (time.perf_counter() - start)


def _loop_rate(built, duration: float) -> float:
    """Simulated seconds per wall second of built scenarios run one after another in this process."""
    import time

    from vsc_ros import scenarios

    start = time.perf_counter()
    for scenario in built:
        scenarios.run_simulation(scenario, duration)
    return len(built) * duration / (time.perf_counter() - start)


def benchmark_montecarlo(workers: int | None = None, scale: float = 1.0, rounds: int = 3) -> dict:
    """Simulated s per wall s of a study on the Dask engine next to a plain loop of
    ``scenarios.run_simulation`` (one sample after another, this process, one core), same samples.

    The engine's figure is the study's wall time with the cluster up (its start-up is reported apart);
    the baseline times ``run_simulation`` only (building each scenario is not counted against it).
    ``two_over_one_worker``: the PUMA study on a 2-worker cluster over the same on a 1-worker cluster,
    both clusters up, runs alternated. Every figure is the median of ``rounds`` interleaved rounds (the
    machines here are shared and noisy); the rounds are in ``*_rounds``.
    """
    import os

    from vsc_ros import scenarios
    from vsc_ros.studies.engine import Engine

    report: dict = {"load_average_before": list(os.getloadavg()), "cores": os.cpu_count(), "rounds": rounds}
    cases = {name: (max(1, int(samples * scale)), duration, baseline)
             for name, (samples, duration, baseline) in MONTECARLO_CASES.items()}
    studies = {name: _study_rows(name, samples, duration) for name, (samples, duration, _) in cases.items()}
    start = time.perf_counter()
    with Engine(workers=workers) as engine, Engine(workers=1) as one, Engine(workers=2) as two:
        for each in (engine, one, two):
            each.wait_for_workers(each.requested_workers if not each.scheduler else 1)
            for rows in studies.values():
                _engine_rate(each, rows[: max(1, len(rows) // 16)], 0.1)  # every worker imports and runs once
        report["cluster_start_s"] = time.perf_counter() - start
        for name, (samples, duration, baseline_samples) in cases.items():
            rows = studies[name]
            built = [scenarios.build(row) for row in rows[:baseline_samples]]
            baseline, rate = [], []
            for _ in range(rounds):
                baseline.append(_loop_rate(built, duration))
                rate.append(_engine_rate(engine, rows, duration))
            report[name] = {"baseline_sim_s_per_wall_s": float(np.median(baseline)),
                            "sim_s_per_wall_s": float(np.median(rate)), "workers": engine.workers,
                            "samples": samples, "duration_s": duration,
                            "baseline_rounds": baseline, "sim_s_per_wall_s_rounds": rate}
        rows, duration = studies["ivsc_puma560"], cases["ivsc_puma560"][1]
        rates = {1: [], 2: []}
        for _ in range(rounds):
            rates[1].append(_engine_rate(one, rows, duration))
            rates[2].append(_engine_rate(two, rows, duration))
    puma = report["ivsc_puma560"]
    puma["one_worker_sim_s_per_wall_s"], puma["two_workers_sim_s_per_wall_s"] = (
        float(np.median(rates[k])) for k in (1, 2))
    puma["one_worker_rounds"], puma["two_workers_rounds"] = rates[1], rates[2]
    report["two_over_one_worker"] = puma["two_workers_sim_s_per_wall_s"] / puma["one_worker_sim_s_per_wall_s"]
    report["load_average_after"] = list(os.getloadavg())
    return report


def format_montecarlo_table(report: dict) -> str:
    lines = [f"Monte Carlo throughput (simulated s per wall s), {report['cores']} cores; load average "
             f"{report['load_average_before'][0]:.2f} before, {report['load_average_after'][0]:.2f} after",
             f"{'study':<16}{'samples':>8}{'one-at-a-time loop':>20}{'Dask engine':>13}{'workers':>9}{'speed-up':>10}"]
    for name in MONTECARLO_CASES:
        case = report[name]
        lines.append(f"{name:<16}{case['samples']:>8}{case['baseline_sim_s_per_wall_s']:>20.1f}"
                     f"{case['sim_s_per_wall_s']:>13.1f}{case['workers']:>9}"
                     f"{case['sim_s_per_wall_s'] / case['baseline_sim_s_per_wall_s']:>9.1f}x")
    puma = report["ivsc_puma560"]
    lines.append(f"ivsc_puma560 on 1 worker {puma['one_worker_sim_s_per_wall_s']:.1f}, on 2 workers "
                 f"{puma['two_workers_sim_s_per_wall_s']:.1f}: two over one = {report['two_over_one_worker']:.2f}x"
                 f"; cluster start-up {report['cluster_start_s']:.1f} s (not counted); "
                 f"medians of {report['rounds']} rounds")
    return "\n".join(lines)
