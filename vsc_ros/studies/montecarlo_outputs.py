"""What ``vsc-ros montecarlo`` writes and prints of a study (:func:`vsc_ros.studies.montecarlo.run_study`): one row
per sample (Parquet or CSV), the study's JSON and figures, written whole or not at all (a staging folder beside
``--out``, renamed into place; a killed writer's staging folder is removed by the next), and the text summary or
the controllers side by side (Markdown).
"""
from __future__ import annotations

import json
import math
import os
import re
import shutil
import tempfile
from pathlib import Path

from vsc_ros.studies.montecarlo import QUANTILES, StudyError


def without_trajectories(study: dict) -> dict:
    study = {k: v for k, v in study.items() if k != "figure_data"}
    return dict(study, runs=[{k: v for k, v in run.items() if not k.startswith("trajectory")}
                             for run in study["runs"]])


# --- output -------------------------------------------------------------------------------------
def rows_table(study: dict) -> dict[str, list]:
    """One row per sample: drawn parameters, divergence time, every metric as ``<joint>.<metric>``."""
    runs = study["runs"]
    table: dict[str, list] = {"sample": [r["sample"] for r in runs]}
    for name in runs[0]["parameters"]:
        table[name] = [r["parameters"][name] for r in runs]
    table["diverged_at_s"] = [r["diverged_at_s"] for r in runs]
    for j, joint in enumerate(runs[0]["joints"]):
        for metric in joint:
            if metric != "name":
                table[f"{joint['name']}.{metric}"] = [r["joints"][j][metric] for r in runs]
    return table


def write_table(table: dict[str, list], path: Path) -> None:
    import pyarrow as pa

    arrow = pa.table({name: pa.array(values, type=pa.int64() if name == "sample" else pa.float64())
                      for name, values in table.items()})
    if path.suffix == ".csv":
        import pyarrow.csv as pacsv
        pacsv.write_csv(arrow, path)
    else:
        import pyarrow.parquet as pq
        pq.write_table(arrow, path)


#: in a staging folder's name, before the writing process's pid: ``.<out>-staging-<pid>-<random>``
_STAGING = "-staging-"
_STAGING_NAME = re.compile(r"^\..+" + _STAGING + r"(\d+)-[^/]+$")


def remove_dead_staging(parent: Path) -> list[Path]:
    """Remove the staging folders in ``parent`` of studies whose process is gone (killed while writing,
    SIGKILL leaves no chance to clean up); a live process's are kept. Returns what was removed."""
    import psutil

    removed = []
    for entry in parent.iterdir():
        match = _STAGING_NAME.match(entry.name)
        if match and entry.is_dir() and not entry.is_symlink() and not psutil.pid_exists(int(match.group(1))):
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
    return removed


def write_outputs(studies: list[dict], out: Path, table_format: str = "parquet", figures: bool = True) -> list[Path]:
    """Rows (Parquet or CSV), the JSON and the figures of every study, written whole or not at all.

    Everything goes to a temporary directory beside ``out``, renamed into place at the end.
    """
    from vsc_ros.core.output_files import OutputError, check_output_directory

    out = Path(out)
    try:
        check_output_directory(out, "--out")   # a symlink to a directory is refused, not followed
    except OutputError as error:
        raise StudyError(str(error)) from None
    out.parent.mkdir(parents=True, exist_ok=True)
    remove_dead_staging(out.parent)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}{_STAGING}{os.getpid()}-", dir=out.parent))
    try:
        written = []
        for study in studies:
            stem = study["scenario"]
            path = staging / f"{stem}_runs.{'csv' if table_format == 'csv' else 'parquet'}"
            write_table(rows_table(study), path)
            written.append(path)
            json_path = staging / f"{stem}.json"
            json_path.write_text(json.dumps(without_trajectories(study)))
            written.append(json_path)
            if figures:
                from vsc_ros.studies.montecarlo_figures import write_study_figures
                written += write_study_figures(study, staging / "figures")
        if len(studies) > 1:
            (staging / "comparison.md").write_text(format_comparison(studies) + "\n")
            written.append(staging / "comparison.md")
            from vsc_ros.studies.montecarlo_comparison import write_comparison
            written += write_comparison(studies, staging, figures)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(staging, 0o777 & ~umask)  # as mkdir would have made it (a run folder), not mkdtemp's 0700
        check_output_directory(out, "--out")   # planted meanwhile: refused (OutputError), the staging removed
        if out.exists():
            out.rmdir()
        os.replace(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return [out / p.relative_to(staging) for p in written]


# --- text ---------------------------------------------------------------------------------------
def format_study(study: dict) -> str:
    summary = study["summary"]
    metric = summary["metric"]
    lines = [f"{study['scenario']}: {study['samples']} samples (seed {study['seed']}; {', '.join(study['vary'])}), "
             f"{study['samples'] * study['duration_s']:g} simulated s in {study['wall_s']:.1f} s wall on "
             f"{study['workers']} worker(s) = {study['simulated_s_per_wall_s']:.0f} simulated s per wall s",
             f"{metric} (rad) per joint; success = {metric} <= {summary['tolerance']:g}"
             + (f"; {summary['diverged']} diverged" if summary["diverged"] else ""),
             f"{'joint':<14}{'min':>10}{'p05':>10}{'p50':>10}{'p95':>10}{'max':>10}{'success':>9}  worst sample"]
    for joint in summary["joints"]:
        q = joint["quantiles"][metric]
        cells = "".join("         -" if q[k] is None else f"{q[k]:>10.4f}" for k in QUANTILES)
        lines.append(f"{joint['name']:<14}{cells}{joint['success_fraction']:>9.1%}  {joint['worst']['sample']}")
    lines.append(f"all joints: {summary['success_fraction']:.1%} of samples succeed")
    worst = max(summary["joints"], key=lambda j: -math.inf if j["worst"]["value"] is None else j["worst"]["value"])
    lines.append(f"rerun the worst ({worst['name']}, sample {worst['worst']['sample']}): {worst['worst']['command']}")
    return "\n".join(lines)


def format_comparison(studies: list[dict]) -> str:
    """Markdown: success fractions and quantiles of each study's metric, controllers side by side."""
    metric = studies[0]["summary"]["metric"]
    lines = [f"{studies[0]['samples']} samples, seed {studies[0]['seed']}, {', '.join(studies[0]['vary'])}; "
             f"metric {metric}, success = <= {studies[0]['summary']['tolerance']:g}", "",
             "| controller | joint | success | p05 | p50 | p95 | max |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for study in studies:
        for joint in study["summary"]["joints"]:
            q = joint["quantiles"][metric]
            cells = " | ".join("-" if q[k] is None else f"{q[k]:.3g}" for k in ("p05", "p50", "p95", "max"))
            lines.append(f"| {study['controller']} | {joint['name']} | {joint['success_fraction']:.0%} | {cells} |")
    return "\n".join(lines)
