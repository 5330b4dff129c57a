"""A gain design's report as text, its ``--set`` assignments, and the designed scenario file
(:mod:`vsc_ros.studies.design`)."""
from __future__ import annotations

import numpy as np

from vsc_ros.studies.design_box import layer_of, paper_of
from vsc_ros.studies.design_sources import format_sources


def gain_assignments(report: dict, which: str) -> list[str]:
    """``--set`` strings for the ``current`` or ``proposed`` gains of a report (empty when none proposed);
    the proposed ones include the widened boundary layer when the report has one."""
    out = []
    rows = dict(report["conditions"]["gains"])
    if which == "proposed" and report.get("layer"):
        rows[report["layer"]["name"]] = report["layer"]
    for name, row in rows.items():
        if row[which] is None:
            return []
        out.append(f"{name}=[{', '.join(repr(float(v)) for v in row[which])}]")
    return out


# --- output ---------------------------------------------------------------------------------------
def _cells(values, fmt="{:>11.4g}") -> str:
    return "".join("          -" if v is None else fmt.format(v) for v in values)


#: per-state helpers of a bound, not bounds themselves: left out of the convergence lines (in the JSON)
NOT_SHOWN = ("sliding_requirement", "sliding_requirement_with_margin", "layer_needed", "gain_diagonal")


def format_report(report: dict) -> str:
    """The text report: box, convergence of the sups, per gain the bound, current, satisfied, proposed."""
    joints = report["joints"]
    lines = [f"{report['scenario']} ({report['controller']}): box {', '.join(report['vary'])}; "
             f"{report['states']} states (reference path + tube |dq| <= {report['tube']['position_rad']:g} rad, "
             f"|dv| <= {report['tube']['velocity_rad_s']:g} rad/s, "
             f"{report['tube']['draws_per_instant']} draws per instant); "
             f"margin {report['margin']:g}",
             "sup estimate per joint as the points grow (corners, draws, then local search):"]
    for stage in report["convergence"]:
        shown = {q: v for q, v in stage["sup"].items() if np.ndim(v) == 1 and q not in NOT_SHOWN}
        lines.append(f"  {stage['points']:>5} points{' (search)' if stage.get('search') else ''}: " + "; ".join(
            f"{q} " + " ".join(f"{x:.4g}" for x in v) for q, v in shown.items()))
    found = report["conditions"]
    if "epsilon" in found:
        lines.append(f"(11): sup row sum {max(report['sup']['row_sum']):.4g} -> epsilon {found['epsilon']:.4g}"
                     f" ({'holds' if found['condition_11'] else 'FAILS'}); inf K_ii = "
                     + " ".join(f"{v:.4g}" for v in found["min_gain_diagonal"]))
        lines.append("(13) bound: " + " ".join(f"{v:.4g}" for v in found["bound_13"])
                     + "; per-joint bound of (15): " + " ".join(f"{v:.4g}" for v in found["bound_15"]))
        if "grid" in found:
            lines.append(found["grid"])
        if found.get("obstruction"):
            ob = found["obstruction"]
            def names(point):
                return ", ".join(f"{c} {v:.4g}" for c, v in point.items())

            lines.append(
                f"no table at all satisfies (11) on this box (any mu^, any grid step; nor the per-joint bound of (15)):"
                f" at q = ({', '.join(f'{v:.1f}' for v in ob['q_deg'])}) deg, plant A ({names(ob['plant_points'][0])})"
                f" and plant B ({names(ob['plant_points'][1])}), row {ob['joint'] + 1} of M_B^-1 M_A = ("
                + ", ".join(f"{v:.4g}" for v in ob["row"]) + "), sgn sigma = ("
                + ", ".join("+" if v > 0 else "-" for v in ob["signs"])
                + f"): a switching torque that moves every joint of A toward its plane moves joint {ob['joint'] + 1}"
                f" of B away from it ({ob['points_searched']} box points searched)")
        part = found.get("feasible_part")
        if part:
            lines.append(f"some beta satisfies (15) for {part['feasible_fraction']:.0%} of {part['draws']} "
                         "random plants"
                         + ("; margin x their largest bound: beta = " + " ".join(f"{v:.4g}" for v in part["proposed"])
                            + " (for that part of the box only; not proposed)" if part["proposed"] else ""))
    if "sliding_deficit" in found:
        for which, values in found["sliding_deficit"].items():
            if values is not None:
                lines.append(f"(8) with sign(sigma), {which} gains: sup deficit " + " ".join(f"{v:.4g}" for v in values)
                             + (" (> 0: the sliding condition fails somewhere in the box)" if max(values) > 0
                                else " (<= 0: holds at every point evaluated)"))
    lines.append(f"{'gain':<22}{'joint':<14}{'sup/bound':>11}{'current':>11}{'ok':>5}{'proposed':>11}")
    for name, row in found["gains"].items():
        for j, joint in enumerate(joints):
            proposed = None if row["proposed"] is None else row["proposed"][j]
            lines.append(f"{name:<22}{joint:<14}{_cells([row['bound'][j]])}{_cells([row['current'][j]])}"
                         f"{'yes' if row['satisfied'][j] else 'NO':>5}{_cells([proposed])}")
    if report.get("sources"):
        lines += format_sources(report["sources"], report["margin"])
    printed = found["gains"].get("ivsc.constant_gain", {}).get("condition_23c")
    if printed:
        lines.append("ivsc.constant_gain above: the smallest |phi| for (8) with the law (bound: margin 1; ok: (8)'s "
                     "deficit <= 0 with the current gains); (23c) as printed (g_i holds Delta i_ii Delta tau_i): "
                     "sup |g_i| " + " ".join(f"{v:.4g}" for v in printed["bound"]) + ", current phi "
                     + ("satisfies it" if all(printed["satisfied"]) else "does NOT satisfy it") + "; its phi "
                     + ("-" if printed["proposed"] is None else " ".join(f"{v:.4g}" for v in printed["proposed"])))
    for which, metrics in report["effort"].items():
        lines.append(f"nominal run, {which} gains: peak |tau| "
                     + " ".join(f"{m['peak_abs_effort']:.4g}" for m in metrics)
                     + "; tau TV " + " ".join(f"{m['effort_total_variation']:.4g}" for m in metrics)
                     + "; final |e| " + " ".join(f"{m['final_abs_error_rad']:.2e}" for m in metrics))
    loop = report["sampled_loop"]
    for which in ("current", "proposed"):
        if loop.get(which) is not None:
            lines.append(f"sampled loop (discrete limit, not a paper condition), sup lambda Ts with the {which} gains: "
                         + " ".join(f"{v:.3g} ({w})" for v, w in zip(loop[which], loop[f"{which}_verdict"]))
                         + f"  (stable inside the layer only below {loop['limit']:g}; sign kept up to "
                         f"{loop['target']:g})")
    if loop.get("layer_needed") is not None:
        name = layer_of(report)[1]
        layer = report.get("layer")
        lines.append(f"smallest {name} for lambda Ts <= {loop['target']:g} with the proposed gains: "
                     + " ".join(f"{v:.4g}" for v in loop["layer_needed"])
                     + (f" (applied: {layer['reason']})" if layer else " (not applied: the sampled loop holds the "
                        "proposed gain, or --keep-layer; --scale-layer applies it)"))
    if "proposed" not in report["effort"]:
        lines.append("no gain satisfies the conditions over this box: nothing proposed")
    return "\n".join(lines)


def designed_scenario(path, report: dict) -> str:
    """The scenario file at ``path`` with the proposed gains (a ROS 2 parameter file, YAML text)."""
    import yaml

    document = yaml.safe_load(open(path).read())
    tree = document["/**"]["ros__parameters"]
    for assignment in gain_assignments(report, "proposed"):
        name, value = assignment.split("=", 1)
        group, key = name.split(".")
        tree[group][key] = yaml.safe_load(value)
    robust = report.get("robust_tables")
    if robust and robust.get("file"):
        tree.setdefault("table", {})["file"] = robust["file"]
    tree["scenario"] = f"{tree.get('scenario', 'scenario')}_designed"
    if paper_of(report) == "003":
        source = f"003 (23a-b), phi from ({report['conditions'].get('phi_from', '8')})"
    else:
        source = "000 (15) per joint" if all(r["condition"] != "(13)" for r in report.get("sources", [])
                                             if r["proposal_source"]) else "000 (13)"
    layer = (f"; {report['layer']['name']} for the sampled loop (lambda Ts <= {report['sampled_loop']['target']:g})"
             if report.get("layer") else "")
    if robust and robust.get("file"):
        layer += "; robust tables (table.file)"
    header = (f"# Gains designed by vsc-ros design {report['scenario']} (box {', '.join(report['vary'])}, "
              f"margin {report['margin']:g}) from paper {source}{layer}\n")
    return header + yaml.safe_dump(document, sort_keys=False)
