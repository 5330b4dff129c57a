"""Gain design from the papers' own conditions: paper 000 (11), (13) and paper 003 (23a-c), over a box.

The box is the Monte Carlo's ``--vary`` terms (:mod:`vsc_ros.studies.montecarlo`): ``uniform(a, b)``
spans [a, b], ``choice(...)`` its smallest to largest value, ``normal(m, s)`` m +/- 3 s. The states are
those the scenario's reference visits plus a tube around them:

* TVSC / full-model SMC: q = q_d(t) + dq, q_dot = q_d_dot(t) + dv, |dq_i| <= ``tube_rad``,
  |dv_i| <= ``tube_velocity`` (rad/s), at ``time_points`` instants over the run;
* IVSC: the ideal response (13)-(14) theta(t) and its rate (for a step reference; else the reference
  path), the same tube, z on the plane sigma = 0 (the condition (8) is a limit sigma -> 0):
  z = (theta + theta_dot / c) / k.

Each tube instant takes its centre and ``tube_samples`` uniform draws. A supremum over the box is
estimated from the box's corners, ``samples`` random draws from the ``--vary`` distributions (clipped
to the box), then a coordinate search (step halved when no neighbour is worse) from the worst point
of each quantity. :func:`design` reports how each estimate moved with the number of points.

The terms themselves are :mod:`vsc_ros.core.control.conditions`.
"""
from __future__ import annotations

import math

import numpy as np

from vsc_ros import scenarios
from vsc_ros.core.control import conditions
from vsc_ros.studies import montecarlo
from vsc_ros.studies.design_box import (PAPERS, TIME_POINTS, TUBE_SAMPLES, DesignError, box_columns, box_points,  # noqa: F401
                                        law_of, layer_of, paper_of, rows_for, variation_interval, visited_states)
from vsc_ros.studies.design_report import designed_scenario, format_report, gain_assignments  # noqa: F401
from vsc_ros.studies.design_discrete import sampled_loop, scaled_layer
from vsc_ros.studies.design_sources import sources

DEFAULT_MARGIN = 1.2
DEFAULT_SAMPLES = 64
#: memory the design keeps per box draw (its validated parameter row and its terms, until the report is made;
#: measured: peak RSS 110.7 MB at 4,000 draws and 160.8 MB at 16,000 on tvsc_two_link, 4.2 kB a draw, and about
#: 4.8 kB on ivsc_puma560), checked against the memory available before anything is drawn
DESIGN_BYTES_PER_SAMPLE = 6e3
DEFAULT_TUBE_RAD = 0.05
DEFAULT_TUBE_VELOCITY = 0.5
SEARCH_ROUNDS = 6
#: where IVSC's proposed phi comes from: (8) with the law, or (23c) as printed
PHI_FROM = ("8", "23c")
# --- the conditions at one point of the box -------------------------------------------------------
class ConditionEvaluator:
    """The condition terms of the scenario's law over the visited states, for one plant point at a time."""

    def __init__(self, base: dict, states: dict, exact: bool = False):
        self.base = base
        self.states = states
        self.controller = base["controller"]
        self.paper = paper_of(base)
        self.model = scenarios.build_arm(base, nominal=True)
        q, q_dot = states["q"], states["q_dot"]
        if self.paper == "000":
            if exact:   # mu^ = M0(q), tau^ = tau* of the nominal model: the limit of a table grid step -> 0
                inertia = self.model.mass_matrix(q)
                self.estimates = (self.model.bias(q, q_dot) - np.matvec(inertia, states["c"] * q_dot), inertia)
            else:       # the law's own estimates of tau*, mu* over the states (TVSC: its tables)
                law = scenarios.build_controller(base, self.model)
                tau_hat, mu_hat = law.equivalent_control_estimate(q, q_dot)
                self.estimates = (np.array(tau_hat), np.array(mu_hat))     # copies: look-ups may be views

    #: the margin of (8)'s ``sliding_requirement_with_margin`` (IVSC)
    margin = 1.0

    def __call__(self, row: dict, gains=None) -> dict[str, np.ndarray]:
        """{quantity: (n,) max over the states} at the plant of ``row`` (IVSC: g_i bounded with ``gains``,
        the sampled-loop terms with the row's delta_1, delta_2 and period unless the law switches with sign)."""
        plant = scenarios.build_arm(row, nominal=False)
        n = self.model.n_joints
        disturbance = np.abs(_vector(row, "plant.disturbance_constant", n)) + np.abs(
            _vector(row, "plant.disturbance_amplitude", n))
        s = self.states
        with np.errstate(all="ignore"):
            if self.paper == "003":
                gains = gains if gains is not None else current_ivsc_gains(row, n)
                layer = None if row.get("ivsc.switching_function") == "sign" else (
                    _vector(row, "ivsc.delta_constant", n), _vector(row, "ivsc.delta_error_gain", n),
                    row["control_period"])
                terms = conditions.ivsc_terms(plant, self.model, s["q"], s["q_dot"], s["integral"], s["q_ref"],
                                              s["c"], s["k"], gains, disturbance, self.margin, layer)
            else:
                terms = conditions.tvsc_terms(plant, *self.estimates, s["q"], s["q_dot"], s["c"],
                                              s["reference_rate"], disturbance)
        return {name: np.max(values, axis=0) for name, values in terms.items()}


def _vector(params: dict, name: str, n: int) -> np.ndarray:
    return np.resize(np.asarray(params.get(name) or [0.0], dtype=float), n)


def current_ivsc_gains(params: dict, n: int):
    """(Psi, Phi, phi) per joint of the scenario."""
    return tuple(_vector(params, name, n) for name in law_of(params).SWITCHING_GAINS)


# --- suprema over the box -------------------------------------------------------------------------
def _search(evaluate, base, box, start: dict, quantity: str, joint: int, best: float, rounds: int):
    """Coordinate search from ``start`` for a larger ``quantity`` at flat index ``joint``: (point, value,
    evaluations)."""
    point, count = dict(start), 0
    step = {c: (box[c][1] - box[c][0]) / 4 for c in box}
    for _ in range(rounds):
        improved = False
        for column in box:
            for sign in (1.0, -1.0):
                trial = dict(point, **{column: float(np.clip(point[column] + sign * step[column],
                                                             box[column][0], box[column][1]))})
                if trial[column] == point[column]:
                    continue
                value = float(np.ravel(evaluate(rows_for(base, {c: np.array([v]) for c, v in trial.items()})[0])
                                       [quantity])[joint])
                count += 1
                if value > best:
                    point, best, improved = trial, value, True
        if not improved:
            step = {c: s / 2 for c, s in step.items()}
    return point, best, count


def suprema(evaluate: ConditionEvaluator, base: dict, box: dict, samples: int, seed: int,
            rounds: int = SEARCH_ROUNDS, gains=None, search=None) -> dict:
    """Sup of every quantity per joint over the box, with the estimate after each stage (convergence).

    ``search``: the quantities the local search refines (default every one); the others are the max over
    the corners and draws.

    Returns ``{"sup": {quantity: (n,)}, "worst": {quantity: [point per joint]}, "convergence": [...]}``;
    ``convergence`` lists {"points", "sup"} after the corners, a quarter, half and all the draws, and the
    local search.
    """
    points = box_points(box, samples, seed)
    rows = rows_for(base, points)
    values = [evaluate(row, gains) for row in rows]
    corners = 2 ** len(box)
    stages = sorted({corners, corners + samples // 4, corners + samples // 2, len(rows)})
    convergence = [{"points": m, "sup": {q: np.max([v[q] for v in values[:m]], axis=0).tolist()
                                         for q in values[0]}} for m in stages if m >= 1]
    sup = {q: np.max([v[q] for v in values], axis=0) for q in values[0]}
    worst = {}
    evaluations = len(rows)
    for quantity in sup:
        worst[quantity] = []
        flat = sup[quantity].reshape(-1)         # a view: (n,) terms, or the (n, n) coupling
        for entry in range(flat.size):
            index = int(np.argmax([np.ravel(v[quantity])[entry] for v in values]))
            start = {c: float(points[c][index]) for c in box}
            if flat[entry] == 0.0 or not box or (search is not None and quantity not in search):
                # nothing varies it (no disturbance, the diagonal of coupling), or not asked for
                worst[quantity].append(start)
                continue
            point, value, count = _search(lambda row: evaluate(row, gains), base, box, start, quantity, entry,
                                          float(flat[entry]), rounds)
            evaluations += count
            flat[entry] = max(value, flat[entry])
            worst[quantity].append(point)
    convergence.append({"points": evaluations, "sup": {q: v.tolist() for q, v in sup.items()}, "search": True})
    return {"sup": sup, "worst": worst, "convergence": convergence, "per_point": values[corners:]}


# --- the design -----------------------------------------------------------------------------------
def _feasible_part(per_point: list[dict], margin: float) -> dict | None:
    """Over the random draws: the share where some beta satisfies (15) for that plant (sup over the states
    only), and margin x the largest such bound (no local search): a beta for the feasible part of the box."""
    bounds = [conditions.tvsc_per_joint_gain_bound(v["diagonal_loss"], v["coupling"],
                                                   v["table_term"] + v["inertia_term"] + v["disturbance_term"])
              for v in per_point]
    finite = [b for b in bounds if np.all(np.isfinite(b))]
    if not bounds:
        return None
    return {"draws": len(bounds), "feasible_fraction": len(finite) / len(bounds),
            "proposed": (margin * np.max(finite, axis=0)).tolist() if finite else None}


def _tvsc_conditions(sup: dict, current: np.ndarray, margin: float, per_point=()) -> dict:
    """Paper 000: epsilon of (11), the bound of (13), the per-joint bound of (15), current and proposed beta;
    when the box admits none, what its feasible part would need (:func:`_feasible_part`)."""
    terms = sup["table_term"] + sup["inertia_term"] + sup["disturbance_term"]
    paper = conditions.tvsc_gain_bound(sup["row_sum"], sup["table_term"], sup["inertia_term"],
                                       sup["disturbance_term"])
    per_joint = conditions.tvsc_per_joint_gain_bound(sup["diagonal_loss"], sup["coupling"], terms)
    bound = per_joint if np.all(np.isfinite(per_joint)) else paper
    return {"epsilon": 1.0 - float(np.max(sup["row_sum"])), "condition_11": bool(np.max(sup["row_sum"]) < 1.0),
            "min_gain_diagonal": (1.0 - sup["diagonal_loss"]).tolist(), "terms_sum": terms.tolist(),
            "bound_13": paper.tolist(), "bound_15": per_joint.tolist(),
            "gains": {"sliding_mode.beta": _gain_row(current, bound, margin, sign=1.0)},
            "feasible_part": None if np.all(np.isfinite(bound)) else _feasible_part(list(per_point), margin)}


def _gain_row(current, bound, margin: float, sign: float) -> dict:
    """Current gain, the bound on its magnitude, whether it meets it, the proposed gain sign x margin x bound."""
    bound = np.asarray(bound, dtype=float)
    feasible = bool(np.all(np.isfinite(bound)))
    return {"current": np.asarray(current, dtype=float).tolist(), "bound": bound.tolist(),
            "satisfied": (np.abs(current) > bound).tolist(),
            "proposed": (sign * margin * bound).tolist() if feasible else None}


#: the quantities each IVSC pass refines by local search (the others: max over corners and draws)
IVSC_SEARCH = {"current": ("sliding_deficit", "position_term", "velocity_term", "constant_term", "inertia_deviation",
                           "sampled_gain"),
               "at_zero": ("constant_term", "sliding_requirement", "sliding_requirement_with_margin", "diagonal_loss"),
               "proposed": ("sliding_deficit", "sampled_gain", "layer_needed")}


def _ivsc_conditions(evaluate, base, box, samples, seed, sup, current, margin, rounds, phi_from="8") -> dict:
    """Paper 003: Psi and Phi from (23a), (23b); phi from (8) with the law (the smallest |phi| for which it
    holds with the margin, :func:`conditions.ivsc_constant_gain_from_sliding`), both at the proposed Psi,
    Phi; next to it (23c) as printed, whose bound on |g_i| holds the switching torque (and phi itself):
    |phi| = margin (A + D |phi|), A = sup |g_i| at phi = 0 (:func:`conditions.ivsc_constant_gain_bound`).
    ``phi_from``: which of the two the proposal takes ("8" or "23c"). Then (8) and the sampled loop at the
    proposed gains."""
    n = len(current[2])
    psi = _gain_row(current[0], sup["position_term"], margin, -1.0)
    velocity = _gain_row(current[1], sup["velocity_term"], margin, -1.0)
    printed = _gain_row(current[2], sup["constant_term"], margin, -1.0)
    evaluate.margin = margin
    at_zero = suprema(evaluate, base, box, samples, seed, rounds, search=IVSC_SEARCH["at_zero"],
                      gains=(np.array(psi["proposed"]), np.array(velocity["proposed"]), np.zeros(n)))["sup"]
    magnitude = conditions.ivsc_constant_gain_bound(at_zero["constant_term"], sup["inertia_deviation"], margin)
    printed["bound_at_proposed_psi_phi"] = (magnitude / margin).tolist()
    printed["proposed"] = (-magnitude).tolist() if np.all(np.isfinite(magnitude)) else None
    bound = conditions.ivsc_constant_gain_from_sliding(at_zero["sliding_requirement"], at_zero["diagonal_loss"],
                                                      sup["inertia_deviation"], 1.0)
    needed = conditions.ivsc_constant_gain_from_sliding(at_zero["sliding_requirement_with_margin"],
                                                       at_zero["diagonal_loss"], sup["inertia_deviation"], margin)
    from_8 = (-needed).tolist() if np.all(np.isfinite(needed)) else None
    constant = {"current": np.asarray(current[2], dtype=float).tolist(), "bound": bound.tolist(),
                "satisfied": (sup["sliding_deficit"] <= 0).tolist(), "proposed_from_8": from_8,
                "proposed": printed["proposed"] if phi_from == "23c" else from_8, "condition_23c": printed}
    deficit = {"current": sup["sliding_deficit"].tolist(), "proposed": None}
    sampled = {"current": sup["sampled_gain"].tolist() if "sampled_gain" in sup else None, "proposed": None,
               "layer_needed": None}
    if constant["proposed"] is not None:
        proposed = tuple(np.array(row["proposed"]) for row in (psi, velocity, constant))
        at_proposed = suprema(evaluate, base, box, samples, seed, rounds, gains=proposed,
                              search=IVSC_SEARCH["proposed"])["sup"]
        deficit["proposed"] = at_proposed["sliding_deficit"].tolist()
        if "sampled_gain" in at_proposed:
            sampled.update(proposed=at_proposed["sampled_gain"].tolist(),
                           layer_needed=at_proposed["layer_needed"].tolist())
    return {"gains": {"ivsc.position_gain": psi, "ivsc.velocity_gain": velocity, "ivsc.constant_gain": constant},
            "sliding_deficit": deficit, "sampled": sampled, "phi_from": phi_from}


def table_obstruction(base: dict, box: dict, states: dict, samples: int, seed: int) -> dict | None:
    """When (11) fails for TVSC: a pair of the box's plants for which no table at all (any mu^, any grid step)
    and no beta > 0 meets (11) or the per-joint bound of (15) at a visited state
    (:func:`conditions.switching_sign_obstruction`), over the corners and up to ``samples`` draws; None if
    no pair shows it (then a better table might pass)."""
    points = box_points(box, samples, seed)
    rows = rows_for(base, points)
    q = states["q"]
    inertias = np.stack([scenarios.build_arm(row, nominal=False).mass_matrix(q) for row in rows])
    found = conditions.switching_sign_obstruction(inertias)
    if found is None:
        return None
    a, b = found["plants"]
    found["plant_points"] = [{c: float(points[c][i]) for c in box} for i in (a, b)]
    found["q_deg"] = np.degrees(q[found["state"]]).tolist()
    found["points_searched"] = len(rows)
    return found


def grid_verdict(base: dict, box: dict, states: dict, samples: int, seed: int, rounds: int,
                 finest_deg: float = 1.25) -> str:
    """When (11) fails for TVSC: does it hold with the exact nominal inertia (a grid step -> 0), and if so
    from which table step on (the step halved from the scenario's down to ``finest_deg``)?"""
    def holds(params, exact=False):
        evaluate = ConditionEvaluator(params, states, exact=exact)
        return float(np.max(suprema(evaluate, params, box, samples, seed, rounds)["sup"]["row_sum"])) < 1.0

    if not holds(base, exact=True):
        return ("(11) fails with the exact nominal inertia too (mu^ = M0(q), any grid step): the box's plants are "
                "too far from the nominal model, no table step passes")
    step = base["table.step_deg"] / 2
    while step >= finest_deg:
        if holds(dict(base, **{"table.step_deg": step})):
            return f"(11) holds with table.step_deg = {step:g} (the scenario has {base['table.step_deg']:g})"
        step /= 2
    return f"(11) holds with the exact nominal inertia but with no table step down to {finest_deg:g} deg"




def nominal_effort(base: dict, assignments: list[str]) -> list[dict]:
    """Per joint the metrics (peak |tau|, total variation, final error) of the nominal run with the gains."""
    from vsc_ros.analysis.metrics import result_metrics

    params = scenarios.apply_overrides(base, assignments)
    return result_metrics(scenarios.run_simulation(scenarios.build(params)))


def design(base: dict, vary, margin: float = DEFAULT_MARGIN, samples: int = DEFAULT_SAMPLES, seed: int = 0,
           tube_rad: float = DEFAULT_TUBE_RAD, tube_velocity: float = DEFAULT_TUBE_VELOCITY,
           rounds: int = SEARCH_ROUNDS, scale_layer: bool = False, tube_samples: int = TUBE_SAMPLES,
           phi_from: str = "8", keep_layer: bool = False, layer_target: float = 1.0) -> dict:
    """The report of ``vsc-ros design``: box, states, every term's sup and convergence, bounds and gains, and
    where each number comes from (:func:`vsc_ros.studies.design_sources.sources`).

    ``phi_from``: IVSC's phi from (8) with the law ("8") or from (23c) as printed ("23c"). The proposal's layer
    is widened when the sampled loop cannot hold its gain (:func:`vsc_ros.studies.design_discrete.scaled_layer`;
    ``scale_layer``: whenever lambda Ts > 1; ``keep_layer``: never), to lambda Ts = ``layer_target`` (TVSC)."""
    law = law_of(base)
    if not law.SWITCHING_GAINS or law.PAPER not in PAPERS:
        what = ("has no switching gain (SWITCHING_GAINS)" if not law.SWITCHING_GAINS
                else f"is of no paper here (PAPER {law.PAPER!r})")
        raise DesignError(f"controller {base['controller']!r} {what}: vsc-ros design evaluates paper 000 (11), (13) "
                          "and paper 003 (23), for laws that declare PAPER '000' or '003' and their SWITCHING_GAINS")
    if not 0.0 < layer_target < 2.0 or (law.PAPER == "003" and layer_target != 1.0):
        raise DesignError(f"--layer-target must be in (0, 2) (the sampled loop's limit is 2), and 1 for IVSC, got "
                          f"{layer_target}")
    if phi_from not in PHI_FROM:
        raise DesignError(f"--phi-from must be one of {', '.join(PHI_FROM)}, got {phi_from!r}")
    if not margin >= 1.0 or not math.isfinite(margin):
        raise DesignError(f"--margin must be a finite number >= 1 (the bound x margin), got {margin}")
    if samples < 0:
        raise DesignError(f"--samples must be >= 0, got {samples}")
    if seed < 0:
        raise DesignError(f"--seed must be >= 0 (numpy's Generator takes no negative seed), got {seed}")
    try:
        scenarios.check_fits(samples * DESIGN_BYTES_PER_SAMPLE, f"--samples {samples} box draws", "fewer --samples")
    except scenarios.ScenarioError as error:
        raise DesignError(str(error)) from None
    if tube_samples < 0:
        raise DesignError(f"--tube-samples must be >= 0, got {tube_samples}")
    for name, value in (("--tube-rad", tube_rad), ("--tube-velocity", tube_velocity)):
        if not (math.isfinite(value) and value >= 0):
            raise DesignError(f"{name} must be a finite number >= 0, got {value}")
    terms = list(vary) or list(base.get("montecarlo.vary") or [])
    if not terms:
        raise DesignError("no uncertainty box: give --vary NAME=uniform(a,b) (the scenario has no montecarlo.vary)")
    box = box_columns(base, [montecarlo.parse_variation(t) for t in terms])
    states = visited_states(base, tube_rad, tube_velocity, tube_samples=tube_samples)  # the same states for any --seed
    evaluate = ConditionEvaluator(base, states)
    n = evaluate.model.n_joints
    result = suprema(evaluate, base, box, samples, seed, rounds,
                     search=IVSC_SEARCH["current"] if law.PAPER == "003" else None)
    sup = result["sup"]
    if law.PAPER == "003":
        found = _ivsc_conditions(evaluate, base, box, samples, seed, sup, current_ivsc_gains(base, n), margin, rounds,
                                 phi_from)
    else:
        found = _tvsc_conditions(sup, _vector(base, "sliding_mode.beta", n), margin, result["per_point"])
        if "table.step_deg" in {spec.name for spec in law.PARAMETERS} and not found["condition_11"]:
            found["grid"] = grid_verdict(base, box, states, samples, seed, rounds)
        if not found["condition_11"]:      # any mu^: the tables' and the full model's alike
            found["obstruction"] = table_obstruction(base, box, states, min(samples, 28), seed)
    report = {"scenario": base.get("scenario", "?"), "controller": base["controller"], "vary": terms,
              "box": {c: [lo, hi] for c, (lo, hi, _) in box.items()}, "margin": margin, "samples": samples,
              "seed": seed, "tube": {"position_rad": tube_rad, "velocity_rad_s": tube_velocity,
                                     "draws_per_instant": tube_samples},
              "states": len(states["q"]), "joints": list(evaluate.model.joint_names),
              "sup": {q: v.tolist() for q, v in sup.items()}, "worst": result["worst"],
              "convergence": result["convergence"], "conditions": found}
    report["sampled_loop"] = sampled_loop(report, base, layer_target)
    report["layer"] = None if keep_layer else scaled_layer(base, report, always=scale_layer)
    report["sources"] = sources(report)
    report["effort"] = {which: nominal_effort(base, gain_assignments(report, which))
                        for which in ("current", "proposed") if gain_assignments(report, which)}
    if report["layer"] is not None:     # what the gain costs with the scenario's layer, for comparison
        report["effort"]["proposed, scenario's layer"] = nominal_effort(
            base, gain_assignments(dict(report, layer=None), "proposed"))
    return report


