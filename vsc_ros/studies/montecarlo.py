"""Monte Carlo over the plant's uncertainty: paper 003's random-deviation study (its Fig. 3), at scale.

``--vary NAME=uniform(a,b) | normal(m,s) | choice(v1,v2,...)`` draws a plant parameter
(:data:`vsc_ros.scenarios.factories.ROW_PARAMETERS`: the uncertainty of :mod:`vsc_ros.core.models.uncertainty`,
the initial state, limits, disturbance). ``NAME[i]`` is element i of a per-link parameter, counted
from 1 as the links are (``mass_scale[3]`` is paper 003's m3); a bare per-link NAME draws every link
independently. A scenario may carry its default in ``montecarlo.vary`` (``ivsc_puma560``: paper
003's m3 scale ~ U(1, 3), k3^2 scale ~ U(1, 6)).

All samples are drawn up front from one ``numpy.random.Generator(seed)``, in the order the
variations are given and element by element, and checked before any simulation starts. The
controller keeps its nominal model and gains (only the plant varies), so several controllers can be
compared on the same samples. Batch rows are bit-identical to single runs (see
:mod:`vsc_ros.studies.engine`): the same seed gives the same rows whatever the worker count, and
each worst sample comes with the ``vsc-ros simulate`` command that reruns it alone. What is written and
printed of a study: :mod:`vsc_ros.studies.montecarlo_outputs`.
"""
from __future__ import annotations

import math
import re
import shlex
import time
from dataclasses import dataclass

import numpy as np

from vsc_ros import scenarios
from vsc_ros.core.statistics import summary, summary_keys
from vsc_ros.scenarios.schema import PARAMETERS, resolve_name

DISTRIBUTIONS = ("uniform", "normal", "choice")
METRICS = ("reaching_time_s", "settling_time_s", "final_abs_error_rad", "rms_error_rad", "peak_abs_effort",
           "effort_total_variation", "max_ideal_deviation_rad")
#: the percentiles of each metric a study reports, between its min and max
QUANTILE_PERCENTILES = (5, 50, 95)
QUANTILES = tuple(summary_keys(QUANTILE_PERCENTILES, minimum=True))  # min, p05, p50, p95, max
DEFAULT_TOLERANCE_RAD = 0.01
#: a study larger than this many simulated seconds is refused before it starts (--max-simulated-s)
DEFAULT_MAX_SIMULATED_S = 100_000.0
#: trajectories kept for the overlay figure (per sample, points; samples beyond are not drawn)
TRAJECTORY_POINTS = 500
MAX_DRAWN_SAMPLES = 1000


class StudyError(scenarios.ScenarioError):
    """Bad study input (unknown parameter, bad distribution, non-physical draws, too large)."""


#: memory a study keeps per sample and scenario until it is written (rows, results, runs, rerun commands;
#: measured: peak 6.8 kB with trajectories, plus the JSON written at the end)
STUDY_BYTES_PER_SAMPLE = 8e3


def check_study_size(samples: int, studies: int, remedy: str = "fewer --samples") -> None:
    """StudyError, with the figures, when ``samples`` per study of ``studies`` would not fit in memory:
    checked before anything is drawn (drawing and checking alone take about 1 ms and 1.4 kB a sample)."""
    if samples < 1:
        raise StudyError(f"--samples must be >= 1, got {samples}")
    try:
        scenarios.check_fits(samples * studies * STUDY_BYTES_PER_SAMPLE, f"{samples} samples x {studies} "
                             "scenario(s)", remedy)
    except scenarios.ScenarioError as error:
        raise StudyError(str(error)) from None


def check_metric(metric: str, base: dict) -> None:
    """StudyError unless ``metric`` is one a study of ``base`` computes (checked before the study)."""
    if metric not in METRICS:
        raise StudyError(f"--metric {metric}: not a metric; one of {', '.join(METRICS)}")
    n = scenarios.build_arm(base, nominal=True).n_joints
    if metric == "max_ideal_deviation_rad" and scenarios.ideal_response(base, np.zeros(1), n) is None:
        raise StudyError(f"--metric {metric}: scenario {base.get('scenario')} defines no ideal response")


@dataclass(frozen=True)
class Variation:
    """One ``--vary`` term: parameter, element (0-based, None = all / scalar), distribution."""

    text: str
    name: str
    element: int | None
    kind: str
    arguments: tuple

    def columns(self, size: int) -> list[str]:
        """Column names this term draws: ``plant.mass_scale[3]``, or the scalar's name."""
        if PARAMETERS[self.name].kind != "double_array":
            return [self.name]
        elements = [self.element] if self.element is not None else range(size)
        return [f"{self.name}[{i + 1}]" for i in elements]

    def draw(self, rng: np.random.Generator, samples: int) -> np.ndarray:
        if self.kind == "uniform":
            return rng.uniform(self.arguments[0], self.arguments[1], samples)
        if self.kind == "normal":
            return rng.normal(self.arguments[0], self.arguments[1], samples)
        return rng.choice(np.array(self.arguments, dtype=float), samples)


_TERM = re.compile(r"^\s*([A-Za-z_][\w.]*)\s*(?:\[\s*(-?\d+)\s*\])?\s*=\s*(\w+)\s*\((.*)\)\s*$")


def parse_variation(text: str) -> Variation:
    """``NAME[i]=kind(args)`` to a :class:`Variation`, or :class:`StudyError` saying what is wrong."""
    match = _TERM.match(text)
    if not match:
        raise StudyError(f"--vary {text!r}: expected NAME=uniform(a,b), NAME=normal(mean,sd) or "
                         "NAME=choice(v1,v2,...); NAME[i] for link i (from 1)")
    name, element, kind, body = match.groups()
    try:
        full = resolve_name(name if "." in name or name in PARAMETERS else name)
    except ValueError as error:
        raise StudyError(f"--vary {text!r}: {error}") from None
    if full not in scenarios.ROW_PARAMETERS:
        raise StudyError(f"--vary {text!r}: {full} is not a plant parameter; a Monte Carlo study varies the plant "
                         f"only (the controller keeps its nominal model and gains): one of "
                         f"{', '.join(scenarios.ROW_PARAMETERS)} (use vsc-ros sweep for other parameters)")
    if kind not in DISTRIBUTIONS:
        raise StudyError(f"--vary {text!r}: unknown distribution {kind!r}; one of {', '.join(DISTRIBUTIONS)}")
    try:
        arguments = tuple(float(v) for v in body.split(",")) if body.strip() else ()
    except ValueError:
        raise StudyError(f"--vary {text!r}: the arguments of {kind}() must be numbers") from None
    if not all(math.isfinite(a) for a in arguments):
        raise StudyError(f"--vary {text!r}: the arguments must be finite")
    if kind == "uniform" and not (len(arguments) == 2 and arguments[0] < arguments[1]):
        raise StudyError(f"--vary {text!r}: uniform(a, b) needs two numbers a < b")
    if kind == "normal" and not (len(arguments) == 2 and arguments[1] > 0):
        raise StudyError(f"--vary {text!r}: normal(mean, sd) needs two numbers, sd > 0")
    if kind == "choice" and not arguments:
        raise StudyError(f"--vary {text!r}: choice() needs at least one value")
    index = None
    if element is not None:
        if PARAMETERS[full].kind != "double_array":
            raise StudyError(f"--vary {text!r}: {full} is one number, it has no elements")
        if int(element) < 1:
            raise StudyError(f"--vary {text!r}: links are counted from 1 (as joint1 and the papers' m3)")
        index = int(element) - 1
    return Variation(text, full, index, kind, arguments)


def check_variations_act(base: dict, variations: list[Variation]) -> None:
    """StudyError for a ``--vary`` that would vary nothing on ``base`` (as ``--set`` refuses an override
    without effect): judged with the other varied parameters set, so varying the payload mass too counts."""
    from vsc_ros.scenarios.schema import inert_reason

    varied = {v.name for v in variations}
    acting = dict(base, **{name: 1.0 for name in varied if PARAMETERS[name].kind == "double"})
    for variation in variations:
        reason = inert_reason(variation.name, acting)
        if reason:
            raise StudyError(f"--vary {variation.text!r}: varies nothing on scenario {base.get('scenario', '?')!r}: "
                             f"{reason}")


def _size(name: str, n: int) -> int:
    """Elements of a per-joint plant parameter (the payload position has x, y, z)."""
    return 3 if name in ("plant.payload_position", "plant.payload_inertia") else n


def _current(params: dict, name: str, size: int) -> list[float]:
    """The base value of a per-joint parameter as ``size`` numbers (the nominal default when unset)."""
    from vsc_ros.core.models.uncertainty import FIELD_NAMES, PlantUncertainty

    value = list(params.get(name) or [])
    if not value:
        field = name.split(".", 1)[1]
        if field not in FIELD_NAMES:
            raise StudyError(f"scenario lacks the parameter {name}")
        return [float(v) for v in PlantUncertainty().vector(field, size)]
    return value * size if len(value) == 1 else value


def draw_samples(base: dict, variations: list[Variation], samples: int, seed: int) -> dict[str, np.ndarray]:
    """Every sample's drawn values, {column: (samples,)}, from one Generator, in the order given."""
    n = scenarios.build_arm(base, nominal=True).n_joints
    rng = np.random.default_rng(seed)
    columns: dict[str, np.ndarray] = {}
    for variation in variations:
        size = _size(variation.name, n)
        if variation.element is not None and variation.element >= size:
            raise StudyError(f"--vary {variation.text!r}: the arm has {size} elements for {variation.name}")
        for column in variation.columns(size):
            if column in columns:
                raise StudyError(f"--vary {variation.text!r}: {column} is varied twice")
            columns[column] = variation.draw(rng, samples)
    return columns


def sample_rows(base: dict, columns: dict[str, np.ndarray], samples: int) -> list[dict]:
    """Full validated parameters per sample; every non-physical draw is refused here, before any work."""
    n = scenarios.build_arm(base, nominal=True).n_joints
    rows, problems = [], []
    for index in range(samples):
        params = dict(base)
        for column, values in columns.items():
            name, _, element = column.partition("[")
            value = float(values[index])
            if element:
                current = _current(params, name, _size(name, n))
                current[int(element[:-1]) - 1] = value
                value = current
            elif PARAMETERS[name].kind == "double_array":
                value = [value]
            params[name] = value
        try:
            scenarios.plant_uncertainty(params).check(n)  # first: it says why a value is not physical
            for name in {c.partition("[")[0] for c in columns}:
                params[name] = PARAMETERS[name].check(params[name])
        except (ValueError, scenarios.ScenarioError) as error:
            problems.append((index, str(error)))
            continue
        rows.append(params)
    if problems:
        index, message = problems[0]
        raise StudyError(f"{len(problems)} of {samples} drawn samples are not physical, e.g. sample {index}: "
                         f"{message}; narrow the distribution (uniform(a, b) inside the physical range)")
    return rows


def rerun_command(scenario: str, fixed: list[str], row: dict, columns, duration: float) -> str:
    """The ``vsc-ros simulate`` command that reruns one sample alone (exact floats: repr round-trips)."""
    names = sorted({c.partition("[")[0] for c in columns})
    parts = ["vsc-ros", "simulate", scenario, "--duration", repr(duration)]
    for assignment in fixed:
        parts += ["--set", assignment]
    for name in names:
        value = row[name]
        text = "[" + ",".join(repr(float(v)) for v in value) + "]" if isinstance(value, list) else repr(float(value))
        parts += ["--set", f"{name}={text}"]
    return " ".join(shlex.quote(p) for p in parts)


def _quantiles(values: np.ndarray) -> dict:
    return summary(values[np.isfinite(values)], QUANTILE_PERCENTILES, minimum=True)


def summarize(runs: list[dict], metric: str, tolerance: float, commands: list[str]) -> dict:
    """Per joint: quantiles of every metric, the fraction with ``metric`` <= ``tolerance``, the worst sample."""
    joint_names = [j["name"] for j in runs[0]["joints"]]
    if metric not in runs[0]["joints"][0]:
        raise StudyError(f"--metric {metric}: not a metric of this scenario; one of "
                         f"{', '.join(k for k in runs[0]['joints'][0] if k != 'name')}")

    def column(j, name):
        return np.array([np.nan if r["joints"][j][name] is None else r["joints"][j][name] for r in runs], dtype=float)

    joints = []
    passed_all = np.ones(len(runs), dtype=bool)
    for j, name in enumerate(joint_names):
        values = column(j, metric)
        passed = np.isfinite(values) & (values <= tolerance)  # a diverged sample (NaN) fails
        passed_all &= passed
        worst = int(np.nanargmax(values)) if np.any(np.isfinite(values)) else 0
        if np.any(~np.isfinite(values)):
            worst = int(np.argmax(~np.isfinite(values)))
        joints.append({
            "name": name,
            "success_fraction": float(passed.mean()),
            "quantiles": {m: _quantiles(column(j, m)) for m in runs[0]["joints"][j] if m != "name"},
            "worst": {"sample": worst, "value": None if not np.isfinite(values[worst]) else float(values[worst]),
                      "parameters": runs[worst]["parameters"], "command": commands[worst]},
        })
    return {"metric": metric, "tolerance": tolerance, "success_fraction": float(passed_all.mean()),
            "diverged": sum(r["diverged_at_s"] is not None for r in runs), "joints": joints}


def default_metric(runs: list[dict]) -> str:
    """The ideal-response deviation where the scenario defines one (IVSC, paper 003), else the final error."""
    return "max_ideal_deviation_rad" if "max_ideal_deviation_rad" in runs[0]["joints"][0] else "final_abs_error_rad"


def study_rows_base(scenario: str, fixed, duration):
    base = scenarios.apply_overrides(scenarios.load(scenario), list(fixed))
    if duration is not None:
        base = scenarios.apply_overrides(base, [f"duration={duration}"])
    return base


def run_study(scenario: str, samples: int, seed: int = 0, vary=(), fixed=(), duration: float | None = None,
              engine=None, tolerance: float = DEFAULT_TOLERANCE_RAD, metric: str | None = None,
              max_simulated_s: float = DEFAULT_MAX_SIMULATED_S, trajectories: bool = False, progress=None,
              base_for_vary: str | None = None) -> dict:
    """One scenario's study (the JSON of ``vsc-ros montecarlo``; ``trajectories`` adds what the figures need).

    ``base_for_vary`` names the scenario whose default ``montecarlo.vary`` applies when ``vary`` is empty
    (the compared controllers share the first scenario's uncertainty).
    """
    if samples < 1:
        raise StudyError(f"--samples must be >= 1, got {samples}")
    base = study_rows_base(scenario, fixed, duration)
    terms = list(vary) or list(scenarios.load(base_for_vary or scenario).get("montecarlo.vary") or [])
    if not terms:
        raise StudyError(f"scenario {scenario} carries no default uncertainty (montecarlo.vary): give --vary "
                         "NAME=uniform(a,b), e.g. --vary 'mass_scale[2]=uniform(1,3)'")
    variations = [parse_variation(t) for t in terms]
    check_variations_act(base, variations)
    length = base["duration"]
    if samples * length > max_simulated_s:
        raise StudyError(f"{samples} samples x {length:g} s = {samples * length:g} simulated s is more than "
                         f"--max-simulated-s {max_simulated_s:g}; refused before starting (raise the limit if meant)")
    columns = draw_samples(base, variations, samples, seed)
    rows = sample_rows(base, columns, samples)
    start = time.monotonic()
    results = engine.run(rows, length, TRAJECTORY_POINTS if trajectories else 0, progress, MAX_DRAWN_SAMPLES)
    wall = time.monotonic() - start
    commands = [rerun_command(scenario, list(fixed), row, columns, length) for row in rows]
    runs = []
    for index, (row, result) in enumerate(zip(rows, results)):
        run = {"sample": index, "parameters": {c: float(columns[c][index]) for c in columns},
               "diverged_at_s": result["diverged_at_s"], "joints": result["joints"]}
        if "trajectory" in result:
            run["trajectory"], run["trajectory_t"] = result["trajectory"], result["trajectory_t"]
        runs.append(run)
    metric = metric or default_metric(runs)
    study = {"scenario": base.get("scenario", scenario), "controller": base["controller"], "samples": samples,
            "seed": seed, "vary": terms, "set": list(fixed), "duration_s": length, "workers": engine.workers,
            "wall_s": wall, "simulated_s_per_wall_s": samples * length / wall, "runs": runs,
            "summary": summarize(runs, metric, tolerance, commands)}
    if trajectories and "trajectory_t" in runs[0]:
        t = runs[0]["trajectory_t"]
        reference = scenarios.build_reference(base, len(runs[0]["joints"]))
        study["figure_data"] = {"t": t, "reference": np.array([reference(tk)[0] for tk in t]),
                                "ideal": scenarios.ideal_response(base, t, len(runs[0]["joints"]))}
    return study
