"""Where each number of a gain design comes from (:mod:`vsc_ros.studies.design`): per joint and gain, the
condition it is the bound of, the bound, the current and proposed gain with their margin over it, and
whether the condition is a paper's theorem, a step of its proof, or a rule of this project.

The bases, strongest first:

* ``theorem``: the paper states it as the condition of its result: paper 000 (11) with (13) (one beta,
  epsilon = 1 - the worst row sum of (11)); paper 003 (23a), (23b), (23c) with g_i of (9b).
* ``proof``: an inequality the paper's proof uses, solved here for a gain the theorem does not state:
  paper 000 (15) with one beta per joint (A beta > T, :func:`vsc_ros.core.control.conditions.
  tvsc_per_joint_gain_bound`), paper 003 (8) with the law (phi, :func:`vsc_ros.core.control.conditions.
  ivsc_constant_gain_from_sliding`). Sufficient in continuous time for the same sliding condition, but not
  the paper's statement.
* ``sampled``: the discrete-time limit of the sampled loop (:mod:`vsc_ros.studies.design_discrete`), in no
  paper of this project.
* ``heuristic``: the ``--margin`` factor on a bound, and any layer widened beyond what a limit asks.
"""
from __future__ import annotations

import math

#: what each basis means, printed under the table
BASES = {"theorem": "the paper's theorem",
         "proof": "an inequality of the paper's proof solved per joint (not the theorem's statement)",
         "sampled": "discrete-time limit of the sampled loop (not in the papers)",
         "heuristic": "a factor of this project's choosing (--margin)"}

_TVSC = (("bound_13", "(13)", "theorem"), ("bound_15", "(15)", "proof"))


def _ratio(gain, bound):
    if gain is None or bound is None or not math.isfinite(bound) or bound == 0:
        return None
    return abs(gain) / bound


def _row(gain, joint, condition, bound, current, proposed, basis, source=False) -> dict:
    if condition == "lTs<2":     # a layer: it holds the gain when it is at least the bound
        return {"gain": gain, "joint": joint, "condition": condition, "bound": float(bound),
                "current": current, "current_over_bound": None if current is None else current / bound,
                "satisfied": None if current is None else current > bound, "proposed": proposed,
                "proposed_over_bound": None if proposed is None else proposed / bound, "basis": basis,
                "proposal_source": bool(source)}
    return {"gain": gain, "joint": joint, "condition": condition,
            "bound": None if bound is None or not math.isfinite(bound) else float(bound),
            "current": None if current is None else float(current),
            "current_over_bound": _ratio(current, bound), "satisfied": None if bound is None else (
                math.isfinite(bound) and current is not None and abs(current) > bound),
            "proposed": None if proposed is None else float(proposed),
            "proposed_over_bound": _ratio(proposed, bound), "basis": basis, "proposal_source": bool(source)}


def sources(report: dict) -> list[dict]:
    """The rows of "where each number comes from" for a design report (module docstring)."""
    found = report["conditions"]
    joints = report["joints"]
    rows = []
    if "bound_13" in found:
        beta = found["gains"]["sliding_mode.beta"]
        used = "(15)" if all(math.isfinite(b) for b in found["bound_15"]) else "(13)"
        for j, joint in enumerate(joints):
            proposed = None if beta["proposed"] is None else beta["proposed"][j]
            for key, condition, basis in _TVSC:
                rows.append(_row("sliding_mode.beta", joint, condition, found[key][j], beta["current"][j],
                                 proposed, basis, source=condition == used and proposed is not None))
    else:
        names = {"ivsc.position_gain": ("(23a)", "theorem"), "ivsc.velocity_gain": ("(23b)", "theorem")}
        constant = found["gains"]["ivsc.constant_gain"]
        printed = constant["condition_23c"]
        from_printed = found.get("phi_from") == "23c"
        for j, joint in enumerate(joints):
            for name, (condition, basis) in names.items():
                row = found["gains"][name]
                rows.append(_row(name, joint, condition, row["bound"][j], row["current"][j],
                                 None if row["proposed"] is None else row["proposed"][j], basis,
                                 source=row["proposed"] is not None))
            at_proposed = printed.get("bound_at_proposed_psi_phi", printed["bound"])
            rows.append(_row("ivsc.constant_gain", joint, "(23c)", at_proposed[j], constant["current"][j],
                             None if printed["proposed"] is None else printed["proposed"][j], "theorem",
                             source=from_printed and printed["proposed"] is not None))
            rows.append(_row("ivsc.constant_gain", joint, "(8)", constant["bound"][j], constant["current"][j],
                             None if constant["proposed_from_8"] is None else constant["proposed_from_8"][j],
                             "proof", source=not from_printed and constant["proposed_from_8"] is not None))
    loop = report.get("sampled_loop") or {}
    if "bound_13" in found and loop.get("layer_limit") is not None:
        layer = report.get("layer")
        current = layer["current"] if layer else None
        for j, joint in enumerate(joints):
            rows.append(_row("sliding_mode.boundary_layer", joint, "lTs<2", loop["layer_limit"][j],
                             None if current is None else current[j],
                             None if layer is None else layer["proposed"][j], "sampled", source=layer is not None))
    return rows


def _number(value, fmt="{:.4g}") -> str:
    return "-" if value is None else fmt.format(value)


def format_sources(rows: list[dict], margin: float) -> list[str]:
    """The table of :func:`sources` as text lines."""
    lines = [f"where each number comes from (x/bound: |gain| over the bound; * = the condition the proposal is "
             f"margin {margin:g} x):",
             f"  {'gain':<28}{'joint':<13}{'cond.':<7}{'bound':>10}{'current':>10}{'x/bound':>9}"
             f"{'proposed':>10}{'x/bound':>9}  basis"]
    for r in rows:
        lines.append(f"  {r['gain']:<28}{r['joint']:<13}{r['condition'] + ('*' if r['proposal_source'] else ''):<7}"
                     f"{_number(r['bound']):>10}{_number(r['current']):>10}"
                     f"{_number(r['current_over_bound'], '{:.3g}'):>9}"
                     f"{_number(r['proposed']):>10}{_number(r['proposed_over_bound'], '{:.3g}'):>9}  {r['basis']}")
    if any(r["condition"] == "lTs<2" for r in rows):
        lines.append("  lTs<2: the boundary layer at which the sampled loop's lambda Ts = K_ii beta Ts / Phi reaches "
                     "its limit 2 with the proposed beta (a layer must exceed it); the proposed layer is sized for "
                     "--layer-target (default 1)")
    used = sorted({r["basis"] for r in rows})
    lines.append("  bases: " + "; ".join(f"{b}: {BASES[b]}" for b in used)
                 + f"; the proposal's factor {margin:g} over its bound is heuristic")
    return lines
