"""Figures of a Monte Carlo study (matplotlib, Agg): paper 003 Fig. 3's counterpart and the distributions.

* ``<scenario>_responses.png``: every sampled joint response overlaid on the reference and, where the
  scenario defines it, the ideal sliding-mode response (14) (dotted), as paper 003 Fig. 3 draws them
* ``<scenario>_distributions.png``: histogram of the study's metric per joint, the tolerance marked
* ``<scenario>_vs_parameters.png``: the metric against each varied parameter, one point per sample
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from vsc_ros.analysis.figures import _figure, _save


def _metric_values(study: dict, joint: int, metric: str) -> np.ndarray:
    return np.array([np.nan if r["joints"][joint][metric] is None else r["joints"][joint][metric]
                     for r in study["runs"]], dtype=float)


def write_study_figures(study: dict, out: Path) -> list[Path]:
    """The study's figures in ``out`` (the sampled trajectories, the metric's distribution, the metric
    against each varied parameter); the paths written. About 65 lines: three figures drawn one after
    another from the same caption and data, each block reading as the figure it draws."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    runs = study["runs"]
    names = [j["name"] for j in runs[0]["joints"]]
    summary = study["summary"]
    metric, tolerance = summary["metric"], summary["tolerance"]
    stem = study["scenario"]
    caption = (f"{stem} ({study['controller']}): {study['samples']} samples, seed {study['seed']}\n"
               f"{', '.join(study['vary'])}")

    data = study.get("figure_data")
    if data is not None:
        fig, axes = _figure(len(names), 1, width=8.0, row_height=2.2)
        drawn = [r for r in runs if "trajectory" in r]
        for j, name in enumerate(names):
            ax = axes[j, 0]
            for run in drawn:
                ax.plot(run["trajectory_t"], run["trajectory"][:, j], color="tab:blue", lw=0.6, alpha=0.35)
            ax.plot(data["t"], data["reference"][:, j], color="tab:gray", lw=1.0, ls="--", label="reference")
            if data["ideal"] is not None:
                ax.plot(data["t"], data["ideal"][:, j], color="black", lw=1.6, ls=":", label="ideal response (14)")
            ax.set_ylabel(f"{name}\nrad")
            ax.grid(alpha=0.3)
        axes[0, 0].legend(loc="lower right", fontsize=8)
        axes[-1, 0].set_xlabel("t (s)")
        fig.suptitle(f"Angular responses under random plant deviations (paper 003 Fig. 3 counterpart)\n{caption}"
                     + (f" (first {len(drawn)} drawn)" if len(drawn) < len(runs) else ""), fontsize=9)
        _save(fig, out / f"{stem}_responses.png", written)

    fig, axes = _figure(1, len(names), width=3.2 * len(names), row_height=2.6)
    for j, name in enumerate(names):
        ax = axes[0, j]
        values = _metric_values(study, j, metric)
        finite = values[np.isfinite(values)]
        if finite.size:
            ax.hist(finite, bins=min(40, max(5, finite.size // 5)), color="tab:blue", alpha=0.8)
        ax.axvline(tolerance, color="tab:red", ls="--", lw=1.0, label=f"tolerance {tolerance:g}")
        ax.set_xlabel(f"{metric}")
        ax.set_title(f"{name}: {summary['joints'][j]['success_fraction']:.0%} within", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("samples")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"Distribution of {metric}\n{caption}", fontsize=9)
    _save(fig, out / f"{stem}_distributions.png", written)

    parameters = list(runs[0]["parameters"])
    from matplotlib.figure import Figure
    fig = Figure(figsize=(3.2 * len(parameters) + 0.8, 0.9 + 2.3 * len(names)), dpi=100, layout="constrained")
    axes = fig.subplots(len(names), len(parameters), squeeze=False, sharex="col")
    for j, name in enumerate(names):
        values = _metric_values(study, j, metric)
        for p, parameter in enumerate(parameters):
            ax = axes[j, p]
            drawn_values = np.array([r["parameters"][parameter] for r in runs])
            ax.scatter(drawn_values, values, s=8, color="tab:blue", alpha=0.7)
            ax.axhline(tolerance, color="tab:red", ls="--", lw=0.8)
            ax.grid(alpha=0.3)
            if p == 0:
                ax.set_ylabel(f"{name}\n{metric}", fontsize=8)
            if j == len(names) - 1:
                ax.set_xlabel(parameter)
    fig.suptitle(f"{metric} against each varied parameter\n{caption}", fontsize=9)
    _save(fig, out / f"{stem}_vs_parameters.png", written)
    return written
