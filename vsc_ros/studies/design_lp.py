"""Paper 000's condition (11) with the table chosen for the box: the best mu^ per table cell by linear
programming, the tables made of it (robust tables), and the widest box on which (11) can hold (the reach).

**The LP per cell.** At a cell's grid point q (the state the tables tabulate, :meth:`TorqueTables.build`) and
for the box's plants p (a grid of ``points`` per varied column, corners included), (11) asks of the cell's
mu^ that every row sum of (M_p(q))^-1 mu^ - I be below 1. The worst row sum is convex and piecewise linear
in mu^, so its minimum over mu^ is the linear program

    minimise t over (mu^, t):  sum_j s_j ([M_p^-1 mu^]_ij - delta_ij) <= t
                               for every plant p, row i and sign pattern s in {-1, 1}^n

(sum_j |a_j| <= t is the 2^n inequalities sum_j s_j a_j <= t). mu^ = 0 gives t = 1 for any box, so
t* <= 1; (11) can hold at the cell with some table exactly when t* < 1, and epsilon = 1 - t* is the best
epsilon of (11)/(13) any table reaches there. Solved with scipy's HiGHS (``linprog(method="highs")``).
Cells with the same plant inertias (the two-link arm's depend on q2 only) share one LP.

(11) does not involve the tau* table. By default it stays nominal; with ``tau`` (``--robust-tau``) tau^ per
cell is the LP minimiser of (13)'s table term sum_i sup_p |[M_p^-1 (tau*_p - tau^)]_i| over the box's plants
at the cell's grid point and the tables' mean velocity (:func:`min_worst_table_term`), which lowers (13)'s
bound and the drift the layer has to hold.

**The reach.** For a box of the given shape, the upper ends of the chosen columns are scaled,
hi(f) = lo + f (hi - lo), and f is bisected for the largest box on which max over the visited cells of
t* < 1 (any table) or of the scenario's tables' worst row sum < 1. At the first box past it the report
gives the blocking pair: for any table, two plants whose M_B^-1 M_A has a row with no entry of the sign
that would let one switching torque serve both (:func:`vsc_ros.core.control.conditions.
switching_sign_obstruction`); for the scenario's tables, the plant and cell of the worst row sum.
"""
from __future__ import annotations

import itertools
import time

import numpy as np

from vsc_ros import scenarios
from vsc_ros.core.control import conditions
from vsc_ros.studies.design_box import DesignError, box_columns, rows_for, visited_states

DEFAULT_POINTS = 9
#: t* this close to 1 counts as 1 (the LP solver's tolerance is about 1e-7)
FEASIBLE_BELOW = 1.0 - 1e-7
#: how much worse than t* the second stage of :func:`min_worst_row_sum` may be for a mu^ nearer the nominal
SECOND_STAGE_SLACK = 1e-6
#: the bisection stops when the scale factor is known to this relative width
REACH_RELATIVE = 1e-4
#: the reach is looked for up to this many times the given width
REACH_GROWTH = 64.0


def _linprog():
    try:
        from scipy.optimize import linprog
    except ImportError:
        raise DesignError("robust tables and --reach need scipy (pip install scipy): its HiGHS LP solver") from None
    return linprog


def min_worst_row_sum(inverses, prefer=None) -> tuple[float, np.ndarray]:
    """(t*, mu^) of the LP (module docstring) for the plants' inverse inertias ``inverses`` (K, n, n).

    The optimal mu^ is rarely unique; with ``prefer`` (an (n, n) matrix, the nominal M0 of the cell) a second LP
    picks, among the mu^ whose worst row sum is within :data:`SECOND_STAGE_SLACK` of t*, the one nearest to it
    (least sum_kj |mu^_kj - prefer_kj|), so the table stays the nominal one wherever that is already optimal."""
    inverses = np.asarray(inverses, dtype=float)
    count, n = inverses.shape[:2]
    signs = np.array(list(itertools.product((1.0, -1.0), repeat=n)))                # (2^n, n)
    # coefficient of mu_kj in sum_j s_j [M^-1 mu]_ij: M^-1_ik s_j; rows (K, i, s), columns (k, j)
    coefficients = np.einsum("pik,sj->piskj", inverses, signs).reshape(count * n * len(signs), n * n)
    a_ub = np.hstack([coefficients, -np.ones((len(coefficients), 1))])
    b_ub = np.broadcast_to(signs.T[None], (count, n, len(signs))).reshape(-1)       # s_i (the identity's part)
    cost = np.zeros(n * n + 1)
    cost[-1] = 1.0
    linprog = _linprog()
    result = linprog(cost, A_ub=a_ub, b_ub=b_ub, bounds=[(None, None)] * (n * n + 1), method="highs")
    if result.status != 0:
        raise DesignError(f"the LP for mu^ did not solve: {result.message}")
    optimum, mu = float(result.x[-1]), result.x[:-1].reshape(n, n)
    if prefer is None:
        return optimum, mu
    # variables (mu, d): coefficients mu <= (t* + slack) + s_i, |mu - prefer| <= d, minimise sum d
    m = n * n
    eye = np.eye(m)
    a2 = np.vstack([np.hstack([coefficients, np.zeros((len(coefficients), m))]),
                    np.hstack([eye, -eye]), np.hstack([-eye, -eye])])
    target = np.asarray(prefer, dtype=float).reshape(-1)
    b2 = np.concatenate([b_ub + optimum + SECOND_STAGE_SLACK, target, -target])
    second = linprog(np.r_[np.zeros(m), np.ones(m)], A_ub=a2, b_ub=b2, bounds=[(None, None)] * (2 * m),
                     method="highs")
    if second.status != 0:       # the first stage's mu^ is optimal too
        return optimum, mu
    mu = second.x[:m].reshape(n, n)
    return float(np.abs(inverses @ mu - np.eye(n)).sum(-1).max()), mu


def min_worst_table_term(inverses, tau_star) -> tuple[np.ndarray, np.ndarray]:
    """(t*, tau^) minimising sum_i t_i with |[M_p^-1 (tau*_p - tau^)]_i| <= t_i for every plant p, (13)'s table
    term at one cell: ``inverses`` (P, n, n), ``tau_star`` (P, n) the plants' tau* of (9) at the cell's state
    and the tables' mean velocity. The LP in (tau^, t): -s [M_p^-1]_i tau^ - t_i <= -s [M_p^-1 tau*_p]_i."""
    inverses, tau_star = np.asarray(inverses, float), np.asarray(tau_star, float)
    count, n = tau_star.shape
    known = np.einsum("pij,pj->pi", inverses, tau_star)                              # [M_p^-1 tau*_p]_i
    rows, bounds = [], []
    for s in (1.0, -1.0):
        for i in range(n):
            picks = np.zeros((count, n))
            picks[:, i] = -1.0
            rows.append(np.hstack([-s * inverses[:, i, :], picks]))
            bounds.append(-s * known[:, i])
    cost = np.r_[np.zeros(n), np.ones(n)]
    result = _linprog()(cost, A_ub=np.vstack(rows), b_ub=np.concatenate(bounds), bounds=[(None, None)] * (2 * n),
                        method="highs")
    if result.status != 0:
        raise DesignError(f"the LP for tau^ did not solve: {result.message}")
    return result.x[n:], result.x[:n]


# --- the box's plants and the tables' cells ---------------------------------------------------------
def plant_grid(base: dict, box: dict, points: int) -> tuple[list, list[dict]]:
    """The box's plants on a grid of ``points`` per column (its ends included): (models, points)."""
    if points < 2:
        raise DesignError(f"--lp-points must be >= 2 (the box's ends), got {points}")
    axes = [np.linspace(lo, hi, points) if hi > lo else np.array([lo]) for lo, hi, *_ in box.values()]
    grid = np.array(list(itertools.product(*axes)))
    columns = {c: grid[:, i] for i, c in enumerate(box)}
    rows = rows_for(base, columns)
    return ([scenarios.build_arm(row, nominal=False) for row in rows],
            [{c: float(columns[c][k]) for c in box} for k in range(len(grid))])


def cell_states(tables, q=None) -> tuple[np.ndarray, list[tuple]]:
    """(C, n) grid-point states and their cell indices: of every cell, or (``q``) of the cells the states
    ``q`` look up (nearest cell, as TVSC picks them)."""
    n = len(tables.joint_names)
    shape = [len(g) for g in tables.grid]
    if q is None:
        cells = list(itertools.product(*(range(s) for s in shape)))
    else:
        q = np.atleast_2d(q)
        index = []
        for axis, grid in zip(tables.axes, tables.grid):
            step = grid[1] - grid[0] if len(grid) > 1 else 1.0
            position = (q[:, axis] - grid[0]) / step
            if len(grid) > 1 and np.isclose(grid[-1] - grid[0], 2 * np.pi):
                position %= 2 * np.pi / step
            index.append(np.clip(np.floor(position + 0.5), 0, len(grid) - 1).astype(int))
        cells = sorted(set(zip(*(i.tolist() for i in index))))
    states = np.zeros((len(cells), n))
    for c, cell in enumerate(cells):
        for axis, grid, k in zip(tables.axes, tables.grid, cell):
            states[c, axis] = grid[k]
    return states, cells


def _inverse_inertias(plants, states) -> np.ndarray:
    """(P, C, n, n) inverse inertias of the plants at the states."""
    return np.linalg.inv(np.stack([plant.mass_matrix(states) for plant in plants]))


def best_tables_mu(inverses, prefer=None) -> tuple[np.ndarray, np.ndarray]:
    """Per cell of (P, C, n, n) inverse inertias: t* (C,) and mu^ (C, n, n), nearest to ``prefer`` (C, n, n)
    among the optimal ones when given; one LP per distinct cell."""
    solved = {}
    optimum, mu = np.empty(inverses.shape[1]), np.empty(inverses.shape[1:])
    for c in range(inverses.shape[1]):
        key = np.round(inverses[:, c], 12).tobytes() + (b"" if prefer is None else np.round(prefer[c], 12).tobytes())
        if key not in solved:
            solved[key] = min_worst_row_sum(inverses[:, c], None if prefer is None else prefer[c])
        optimum[c], mu[c] = solved[key]
    return optimum, mu


def worst_row_sum(inverses, mu) -> np.ndarray:
    """(P, C) worst row sum of (11), max_i sum_j |[M_p^-1 mu^_c - I]_ij|, for the cells' mu^ (C, n, n)."""
    n = inverses.shape[-1]
    return np.abs(inverses @ mu[None] - np.eye(n)).sum(axis=-1).max(axis=-1)


# --- robust tables ----------------------------------------------------------------------------------
def robust_tables(base: dict, vary, points: int = DEFAULT_POINTS, tau: bool = False):
    """The scenario's tables with mu^ per cell from the LP over the box and a summary:
    ``(tables, {"epsilon": (cells,) 1 - t*, "cells_deg": ..., "worst": ..., "nominal_epsilon": ...})``.

    ``tau``: tau^ per cell from :func:`min_worst_table_term` too (else tau* stays the nominal table's); the
    summary then has the table term's worst sup per joint, robust and nominal."""
    from vsc_ros.core.control.tables import TorqueTables
    from vsc_ros.studies import montecarlo

    started = time.monotonic()
    box = box_columns(base, [montecarlo.parse_variation(t) for t in vary])
    model = scenarios.build_arm(base, nominal=True)
    tables = scenarios.build_tables(base, model)
    states, cells = cell_states(tables)
    plants, _ = plant_grid(base, box, points)
    inverses = _inverse_inertias(plants, states)
    nominal_mu = np.stack([tables.mu[cell] for cell in cells])
    optimum, mu = best_tables_mu(inverses, nominal_mu)
    shape = tables.mu.shape
    robust_mu = np.empty(shape)
    for c, cell in enumerate(cells):
        robust_mu[cell] = mu[c]
    robust_tau, table_term = tables.tau, None
    if tau:
        robust_tau = np.empty(tables.tau.shape)
        velocity = np.broadcast_to(tables.mean_velocity, states.shape)
        star = np.stack([p.bias(states, velocity) - np.einsum("cij,cj->ci", p.mass_matrix(states),
                                                               tables.c * velocity) for p in plants])   # (P, C, n)
        terms, nominal_terms = [], []
        for c, cell in enumerate(cells):
            worst, robust_tau[cell] = min_worst_table_term(inverses[:, c], star[:, c])
            terms.append(worst)
            nominal_terms.append(np.abs(np.einsum("pij,pj->pi", inverses[:, c], star[:, c] - tables.tau[cell]))
                                 .max(axis=0))
        table_term = {"robust": np.max(terms, axis=0).tolist(), "nominal": np.max(nominal_terms, axis=0).tolist()}
    robust = TorqueTables(tables.axes, tables.grid, robust_tau, robust_mu, tables.joint_names, tables.c,
                          tables.mean_velocity)
    nominal = 1.0 - worst_row_sum(inverses, nominal_mu).max(axis=0)
    epsilon = 1.0 - optimum
    worst = int(np.argmin(epsilon))
    return robust, {"box": {c: [lo, hi] for c, (lo, hi, _) in box.items()}, "plants": len(plants),
                    "cells": len(cells), "distinct_lps": len({np.round(inverses[:, c], 12).tobytes()
                                                               for c in range(len(cells))}),
                    "epsilon": epsilon.tolist(), "nominal_epsilon": nominal.tolist(),
                    "cells_deg": np.degrees(states[:, list(tables.axes)]).round(6).tolist(),
                    "axes": [tables.joint_names[a] for a in tables.axes],
                    "worst": {"cell_deg": np.degrees(states[worst, list(tables.axes)]).tolist(),
                              "epsilon": float(epsilon[worst]), "nominal_epsilon": float(nominal.min())},
                    "table_term": table_term, "seconds": time.monotonic() - started}


def format_robust(summary: dict) -> str:
    """Text lines of a robust-table summary: epsilon per cell, the worst cells, beside the nominal tables'."""
    eps, nominal = np.array(summary["epsilon"]), np.array(summary["nominal_epsilon"])
    order = np.argsort(eps)
    axes = summary["axes"]
    lines = [f"robust tables over {', '.join(f'{c} [{lo:g}, {hi:g}]' for c, (lo, hi) in summary['box'].items())}"
             f" ({summary['plants']} plants, {summary['cells']} cells, {summary['distinct_lps']} distinct LPs, "
             f"{summary['seconds']:.1f} s): epsilon of (11) per cell at its grid point, LP mu^ (nominal tables)",
             f"  min {eps.min():.4g} ({nominal.min():.4g}), median {np.median(eps):.4g} ({np.median(nominal):.4g}); "
             f"(11) holds at {np.mean(eps > 0):.0%} of the cells ({np.mean(nominal > 0):.0%})",
             "  worst cells: " + "; ".join(
                 "(" + ", ".join(f"{a} {v:g}" for a, v in zip(axes, summary["cells_deg"][k])) + f") deg {eps[k]:.4g}"
                 f" ({nominal[k]:.4g})" for k in order[:4])]
    if summary.get("table_term"):
        term = summary["table_term"]
        lines.append("  tau^ per cell from the LP too: worst table term of (13) at the cells' grid points "
                     + " ".join(f"{v:.4g}" for v in term["robust"]) + " rad/s^2 (nominal tau*: "
                     + " ".join(f"{v:.4g}" for v in term["nominal"]) + ")")
    return "\n".join(lines)


# --- the reach --------------------------------------------------------------------------------------
def _scaled(box: dict, columns, factor: float) -> dict:
    return {c: (lo, lo + factor * (hi - lo) if c in columns else hi, v) for c, (lo, hi, v) in box.items()}


def _check(base, box, points, tables, states, which):
    """(holds, worst t, detail) of (11) on the box at the cells ``states``: any table (LP) or the tables'."""
    plants, plant_points = plant_grid(base, box, points)
    inverses = _inverse_inertias(plants, states)
    if which == "any":
        optimum, _ = best_tables_mu(inverses)
        cell = int(np.argmax(optimum))
        return optimum[cell] < FEASIBLE_BELOW, float(optimum[cell]), (plants, plant_points, cell)
    sums = worst_row_sum(inverses, tables)
    plant, cell = np.unravel_index(int(np.argmax(sums)), sums.shape)
    return sums[plant, cell] < 1.0, float(sums[plant, cell]), (plants, plant_points, int(cell), int(plant))


def _blocking(which, detail, states, inverses_of, tables_mu, axes) -> dict:
    plants, points, cell = detail[:3]
    q = states[cell]
    out = {"cell_deg": np.degrees(q[list(axes)]).tolist()}
    if which == "any":
        found = conditions.switching_sign_obstruction(np.stack([p.mass_matrix(q[None]) for p in plants]))
        if found is not None:
            a, b = found["plants"]
            out.update(plant_a=points[a], plant_b=points[b], joint=found["joint"] + 1, row=found["row"],
                       signs=found["signs"])
        return out
    plant = detail[3]
    inverse = inverses_of(plants[plant], q)
    out.update(plant=points[plant], row_sums=np.abs(inverse @ tables_mu[cell] - np.eye(len(q))).sum(-1).tolist())
    return out


def reach(base: dict, vary, columns=None, points: int = DEFAULT_POINTS, tube_rad: float = 0.05,
          tube_velocity: float = 0.5) -> dict:
    """The widest box of the given shape on which (11) can hold, with any table and with the scenario's
    (module docstring): per kind the upper ends, the factor f, the worst t at the reach and the blocking
    pair just past it. ``columns``: the box columns whose upper end scales (default every varied one)."""
    from vsc_ros.studies import montecarlo

    started = time.monotonic()
    box = box_columns(base, [montecarlo.parse_variation(t) for t in vary])
    chosen = _columns(box, columns)
    model = scenarios.build_arm(base, nominal=True)
    tables = scenarios.build_tables(base, model)
    visited = visited_states(base, tube_rad, tube_velocity)
    states, cells = cell_states(tables, visited["q"])
    tables_mu = np.stack([tables.mu[cell] for cell in cells])
    out = {"box": {c: [lo, hi] for c, (lo, hi, _) in box.items()}, "columns": chosen, "points": points,
           "cells": len(cells)}
    for which in ("any", "tables"):
        def holds(factor):
            return _check(base, _scaled(box, chosen, factor), points, tables_mu, states, which)

        low, high = 0.0, 1.0
        ok, worst, _ = holds(low)
        if not ok:
            out[which] = {"reach": None, "note": "(11) fails already at the box's lower ends", "worst": worst}
            continue
        while holds(high)[0] and high < REACH_GROWTH:
            low, high = high, 2 * high
        if high >= REACH_GROWTH and holds(high)[0]:
            out[which] = {"reach": None, "note": f"(11) holds up to {REACH_GROWTH:g} x the given width", "factor": high}
            continue
        while high - low > REACH_RELATIVE * high:
            middle = 0.5 * (low + high)
            low, high = (middle, high) if holds(middle)[0] else (low, middle)
        _, worst_inside, _ = holds(low)
        _, worst_past, detail = holds(high)
        out[which] = {"factor": low, "upper": {c: box[c][0] + low * (box[c][1] - box[c][0]) for c in chosen},
                      "worst_inside": worst_inside, "worst_past": worst_past,
                      "blocking": _blocking(which, detail, states, lambda p, q: np.linalg.inv(p.mass_matrix(q)),
                                            tables_mu, tables.axes)}
    out["seconds"] = time.monotonic() - started
    return out


def _columns(box: dict, columns) -> list[str]:
    if not columns:
        return list(box)
    chosen = []
    for name in columns:
        full = name if name in box else f"plant.{name}"
        if full not in box:
            raise DesignError(f"--reach {name}: not a column of the box (the box has {', '.join(box)})")
        chosen.append(full)
    return chosen


def format_reach(result: dict) -> str:
    """The reach as text (per kind: the widest upper ends, the worst row sum there, the blocking pair)."""
    lines = [f"reach of (11) over {', '.join(f'{c} [{lo:g}, {hi:g}]' for c, (lo, hi) in result['box'].items())}, "
             f"upper ends of {', '.join(result['columns'])} scaled ({result['points']} points per column, "
             f"{result['cells']} table cells the reference visits, {result['seconds']:.1f} s):"]
    for which, title in (("any", "any table (LP mu^ per cell)"), ("tables", "the scenario's tables")):
        r = result[which]
        if r.get("reach", 0) is None:
            lines.append(f"  {title}: {r['note']}")
            continue
        upper = ", ".join(f"{c} <= {v:.4g}" for c, v in r["upper"].items())
        b = r["blocking"]
        cell = "(" + ", ".join(f"{v:.0f}" for v in b["cell_deg"]) + ") deg"
        if which == "any" and "plant_a" in b:
            why = (f"past it, at the cell {cell}: plant A ({_point(b['plant_a'])}) and plant B "
                   f"({_point(b['plant_b'])}), row {b['joint']} of M_B^-1 M_A = ("
                   + ", ".join(f"{v:.3g}" for v in b["row"]) + ")")
        elif which == "any":
            why = f"past it, at the cell {cell}: best worst row sum {r['worst_past']:.6f}"
        else:
            why = (f"past it: plant ({_point(b['plant'])}) at the cell {cell}, row sums "
                   + " ".join(f"{v:.4f}" for v in b["row_sums"]))
        lines.append(f"  {title}: {upper} (worst row sum {r['worst_inside']:.6f}); {why}")
    return "\n".join(lines)


def _point(point: dict) -> str:
    return ", ".join(f"{c.removeprefix('plant.')} {v:.4g}" for c, v in point.items())
