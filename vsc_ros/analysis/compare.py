"""Several runs side by side: overlaid figures and a metrics table (Markdown + CSV).

``compare_runs(runs, labels, out_dir)`` overlays joint angles, errors and applied effort of the runs
(e.g. nominal vs loaded, TVSC vs full-model SMC, continuous vs sign switching) and tabulates the
per-joint metrics of :func:`vsc_ros.analysis.metrics.joint_metrics`: one row per (metric, joint), one
column per run. Runs are matched joint by joint, so they must have the same joints (one arm).
"""
from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from vsc_ros.analysis.run_data import AnalysisError
from vsc_ros.core import output_files

__all__ = ["compare_runs", "metrics_table", "METRICS"]

METRICS = ("reaching_time_s", "settling_time_s", "final_abs_error_rad", "rms_error_rad",
           "peak_abs_effort", "effort_total_variation")


def _unique_labels(runs, labels) -> list[str]:
    if labels is None or len(labels) == 0:
        labels = [r.scenario for r in runs]
    if len(labels) != len(runs):
        raise AnalysisError(f"{len(labels)} label(s) for {len(runs)} run(s)")
    out, seen = [], {}
    for label in labels:
        label = str(label)
        if label in seen:
            seen[label] += 1
            label = f"{label} ({seen[label]})"
        else:
            seen[label] = 1
        out.append(label)
    return out


def _check_same_joints(runs, labels) -> None:
    """AnalysisError unless every run has the first one's joints: runs are compared joint by joint."""
    first = list(runs[0].joint_names)
    for run, label in zip(runs[1:], labels[1:]):
        if list(run.joint_names) != first:
            raise AnalysisError(f"{label} has joints {', '.join(run.joint_names)} and {labels[0]} has "
                                f"{', '.join(first)}: runs are compared joint by joint, so only runs of one arm")


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def metrics_table(runs, labels) -> tuple[list[str], list[list]]:
    """Header and rows (metric, joint, value per run; ``None`` where a run lacks the joint/metric)."""
    n = max(r.n_joints for r in runs)
    all_metrics = [r.metrics() for r in runs]
    names = list(runs[0].joint_names) + [f"joint{j + 1}" for j in range(runs[0].n_joints, n)]
    header = ["metric", "joint"] + list(labels)
    rows = []
    for metric in METRICS:
        for j in range(n):
            row = [metric, names[j]]
            for m in all_metrics:
                row.append(m[j][metric] if j < len(m) else None)
            rows.append(row)
    return header, rows


def _markdown(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |",
             "| " + " | ".join(["---"] * 2 + ["---:"] * (len(header) - 2)) + " |"]
    for row in rows:
        lines.append("| " + " | ".join(_fmt(v) for v in row) + " |")
    return "\n".join(lines)


def _overlay(runs, labels, out_dir: Path, name: str, what: str, series, ylabel: str,
             reference=None) -> Path:
    from matplotlib.figure import Figure

    n = max(r.n_joints for r in runs)
    fig = Figure(figsize=(9.0, 0.9 + 2.4 * n), dpi=100, layout="constrained")
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)
    for j in range(n):
        ax = axes[j, 0]
        for i, (run, label) in enumerate(zip(runs, labels)):
            if j >= run.n_joints:
                continue
            ax.plot(run.t, series(run)[:, j], lw=1.1, label=label, color=f"C{i % 10}")
        if reference is not None and j < runs[0].n_joints:
            ax.plot(runs[0].t, reference(runs[0])[:, j], "--", color="k", lw=0.9,
                    label=f"reference ({labels[0]})")
        ax.axhline(0.0, color="k", lw=0.4)
        jn = runs[0].joint_names[j] if j < runs[0].n_joints else f"joint{j + 1}"
        ax.set_ylabel(f"link {j + 1} ({jn})\n{ylabel}")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(f"{what}: " + " vs ".join(labels), fontsize=10)
    path = out_dir / name
    with output_files.staged_path(path) as staged:
        fig.savefig(staged, dpi=100)
    return path


def compare_runs(runs, labels=None, out_dir: str | os.PathLike = "compare"):
    """Overlay figures and a metrics table of ``runs`` (:class:`RunData`).

    Returns ``(markdown_table, csv_path, md_path, figure_paths)``.
    """
    runs = list(runs)
    if not runs:
        raise AnalysisError("no runs to compare")
    labels = _unique_labels(runs, labels)
    _check_same_joints(runs, labels)
    out_dir = output_files.check_output_directory(out_dir, empty=False)   # a symlink or a file: OutputError
    out_dir.mkdir(parents=True, exist_ok=True)

    header, rows = metrics_table(runs, labels)
    table = _markdown(header, rows)
    csv_path = out_dir / "metrics.csv"
    with output_files.output_file(csv_path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        for row in rows:
            writer.writerow(["" if v is None else (repr(v) if isinstance(v, float) else v) for v in row])
    md_path = out_dir / "metrics.md"
    intro = ["# Run comparison", ""]
    for label, run in zip(labels, runs):
        closed = "" if run.closed else " (bag not closed)"
        intro.append(f"- **{label}**: scenario `{run.scenario}`, controller `{run.controller}`, "
                     f"{len(run.t)} samples, {run.source or '?'}{closed}")
    with output_files.output_file(md_path) as handle:
        handle.write("\n".join(intro) + "\n\n" + table + "\n")

    from vsc_ros.analysis.figures import law_paper

    # paper 003's figures are in rad, paper 000's in degrees
    in_radians = all(law_paper(r.controller) == "003" for r in runs)
    unit, scale = ("rad", 1.0) if in_radians else ("deg", 180.0 / np.pi)
    figures = [
        _overlay(runs, labels, out_dir, "compare_joint_angles.png", "joint angles",
                 lambda r: r.q * scale, f"angle ({unit})", reference=lambda r: r.q_ref * scale),
        _overlay(runs, labels, out_dir, "compare_errors.png", "angular errors e = q - q_d",
                 lambda r: r.error * scale, f"error ({unit})"),
        _overlay(runs, labels, out_dir, "compare_effort.png", "applied effort",
                 lambda r: r.effort, "effort (N m)"),
    ]
    return table, csv_path, md_path, figures
