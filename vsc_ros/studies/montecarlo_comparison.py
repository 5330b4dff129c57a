"""What a ``vsc-ros montecarlo --controllers`` study writes beside the per-study outputs: the laws side by side
against the first varied parameter (e.g. the UR5 payload study, ``plant.payload_mass``).

* ``comparison_vs_<parameter>.png``: per law, the worst joint's value of the headline metric, one point per
  sample, against the first varied parameter (left), and the worst joint's final error (right);
* ``comparison_vs_<parameter>.md``: the same as a table, the samples binned in equal-width bins of that
  parameter (edges rounded to the draws' order of magnitude): per law and bin, the median and the largest
  worst-joint value.

The headline metric of a law is its largest deviation from the ideal response (paper 003 eq. (14), the
counterpart of its Fig. 3) where the law's scenario defines one, else its RMS tracking error: the laws do not
share an ideal response, so each is measured against what it promises. Every point is the maximum over the
joints (the worst joint of that sample).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

#: bins of the table (equal width)
TABLE_BINS = 5
FINAL = "final_abs_error_rad"


def headline_metric(study: dict) -> str:
    """``max_ideal_deviation_rad`` where every run of the study has it, else ``rms_error_rad``."""
    joints = [j for run in study["runs"] for j in run["joints"]]
    if joints and all(j.get("max_ideal_deviation_rad") is not None for j in joints):
        return "max_ideal_deviation_rad"
    return "rms_error_rad"


def worst_joint(study: dict, metric: str) -> np.ndarray:
    """Per sample, the maximum over the joints of ``metric`` (NaN for a diverged sample)."""
    def value(joint):
        return np.nan if joint.get(metric) is None else float(joint[metric])
    return np.array([np.nanmax([value(j) for j in run["joints"]]) if run["joints"] else np.nan
                     for run in study["runs"]])


def drawn(study: dict, parameter: str) -> np.ndarray:
    return np.array([run["parameters"][parameter] for run in study["runs"]], dtype=float)


def comparison_table(studies: list[dict], parameter: str, bins: int = TABLE_BINS) -> str:
    """Markdown: per law and bin of ``parameter``, the median and max of the worst joint's headline metric
    and final error."""
    values = np.concatenate([drawn(s, parameter) for s in studies])
    unit = 10.0 ** np.floor(np.log10(max(float(np.ptp(values)), 1e-300)))   # round edges: 0-5 kg, not 0.08-4.9
    edges = np.linspace(np.floor(values.min() / unit) * unit, np.ceil(values.max() / unit) * unit, bins + 1)
    lines = [f"| controller (metric) | {parameter} bin | samples | median | max | final error median | "
             "final error max |", "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for study in studies:
        metric, x = headline_metric(study), drawn(study, parameter)
        head, final = worst_joint(study, metric), worst_joint(study, FINAL)
        for b in range(bins):
            inside = (x >= edges[b]) & ((x < edges[b + 1]) if b < bins - 1 else (x <= edges[b + 1]))
            label = f"{study['controller']} ({metric})" if b == 0 else ""
            if not np.any(inside):
                lines.append(f"| {label} | {edges[b]:.3g}-{edges[b + 1]:.3g} | 0 | | | | |")
                continue
            lines.append(f"| {label} | {edges[b]:.3g}-{edges[b + 1]:.3g} | {int(inside.sum())} | "
                         f"{np.nanmedian(head[inside]):.3g} | {np.nanmax(head[inside]):.3g} | "
                         f"{np.nanmedian(final[inside]):.3g} | {np.nanmax(final[inside]):.3g} |")
    return "\n".join(lines)


def write_comparison(studies: list[dict], out: Path, figures: bool = True) -> list[Path]:
    """The table (always) and the figure (``figures``) of the laws against the first varied parameter."""
    parameter = next(iter(studies[0]["runs"][0]["parameters"]))
    stem = "comparison_vs_" + parameter.replace("plant.", "").replace("[", "").replace("]", "")
    written = []
    table = out / f"{stem}.md"
    table.write_text(comparison_table(studies, parameter) + "\n")
    written.append(table)
    if not figures:
        return written
    from matplotlib.figure import Figure
    fig = Figure(figsize=(10, 4), dpi=100, layout="constrained")
    left, right = fig.subplots(1, 2)
    for index, study in enumerate(studies):
        metric, x = headline_metric(study), drawn(study, parameter)
        colour = f"C{index}"
        left.scatter(x, worst_joint(study, metric), s=10, color=colour, label=f"{study['controller']} ({metric})")
        right.scatter(x, worst_joint(study, FINAL), s=10, color=colour, label=study["controller"])
    for ax, label in ((left, "worst joint: ideal deviation (IVSC) or RMS error, rad"),
                      (right, f"worst joint: {FINAL}")):
        ax.set_xlabel(parameter)
        ax.set_ylabel(label, fontsize=8)
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    tolerance = studies[0]["summary"]["tolerance"]
    right.axhline(tolerance, color="tab:red", ls="--", lw=0.8)
    vary = ", ".join(studies[0]["vary"])
    fig.suptitle(f"{studies[0]['samples']} plants per law (seed {studies[0]['seed']}): {vary}", fontsize=9)
    (out / "figures").mkdir(exist_ok=True)
    path = out / "figures" / f"{stem}.png"
    fig.savefig(path)
    written.append(path)
    return written
