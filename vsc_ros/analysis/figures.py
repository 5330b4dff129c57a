"""PNG figures of one run (matplotlib, Agg; no display needed).

TVSC scenarios (controller ``tvsc`` or ``model_smc``), counterparts of paper 000 (Huang & Chang):
Fig. 2 joint angles with references (deg), Fig. 3 sliding variables with the +/- Phi band, Fig. 4
tau^ (signal ``table_torque``, N m), Fig. 5 angular errors (deg).

IVSC scenarios (``ivsc``), counterparts of paper 003 (Chern & Wu): Fig. 2 angle responses (rad) with
the ideal sliding-mode response c k / (s^2 + c s + c k) to a step reference overlaid, Figs. 4-6
control signal of each link (N m); plus the sliding variables with the boundary width
delta = delta_1 + delta_2 |e| of (19) (no paper figure).

Every scenario: applied effort, |error| (log scale, with the settling tolerance), and the
controller's compute time per step when the ``compute_time_us`` signal is there.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from vsc_ros.analysis.metrics import SETTLE_TOLERANCE_RAD

__all__ = ["write_figures", "ideal_step_response"]



def law_paper(kind: str) -> str | None:
    """The paper whose figure counterparts a run of controller ``kind`` gets (its law's ``PAPER``)."""
    from vsc_ros.core.control import registry

    try:
        return registry.law(kind).PAPER
    except KeyError:
        return None


def _signal_label(kind: str, signal: str, default: str) -> str:
    from vsc_ros.core.control import registry

    try:
        return registry.law(kind).SIGNALS.get(signal, default)
    except KeyError:
        return default
DPI = 100


def _figure(rows: int, cols: int = 1, width: float = 8.0, row_height: float = 2.4):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, 0.9 + row_height * rows), dpi=DPI, layout="constrained")
    axes = fig.subplots(rows, cols, sharex=True, squeeze=False)
    return fig, axes


def _save(fig, path: Path, out: list[Path]) -> None:
    from vsc_ros.core.output_files import staged_path

    with staged_path(path) as staged:   # never through a symlink or into a device planted at ``path``
        fig.savefig(staged, dpi=DPI)
    out.append(path)


def _title(fig, run, what: str) -> None:
    fig.suptitle(f"{what}\n{run.scenario} ({run.controller}, {_label(run)})", fontsize=10)
    _mark_parameter_changes(fig, run)


def _mark_parameter_changes(fig, run) -> None:
    """A vertical line on every time axis at each run-time parameter change (``vsc-ros analyze`` lists them)."""
    changes = getattr(run, "parameter_changes", None) or []
    if not changes:
        return
    timed = {sibling for ax in fig.axes if ax.get_xlabel() == "time (s)"
             for sibling in ax.get_shared_x_axes().get_siblings(ax)}
    for ax in timed:
        for change in changes:
            ax.axvline(change["t_s"], color="tab:purple", ls=":", lw=1.0)
    if timed:
        first = min(timed, key=lambda ax: fig.axes.index(ax))
        first.text(0.0, 1.0, "dotted: parameter changes (vsc-ros analyze lists them)", transform=first.transAxes,
                   fontsize=7, color="tab:purple", va="bottom")


def _label(run) -> str:
    src = run.source or "?"
    return os.path.basename(str(src).rstrip("/")) or src


def _joint_label(run, j: int) -> str:
    return f"link {j + 1} ({run.joint_names[j]})"


def ideal_step_response(run) -> np.ndarray | None:
    """theta/theta_d = c k / (s^2 + c s + c k) driven by the scenario's step, (N, n) rad; else ``None``."""
    from vsc_ros.scenarios.factories import ideal_response

    return ideal_response(run.params, run.t, run.n_joints)


# ------------------------------------------------------------------------------ single plots
def _angles(run, out_dir, out, name, what, unit="deg", ideal=None):
    scale = 180.0 / np.pi if unit == "deg" else 1.0
    n = run.n_joints
    fig, axes = _figure(n)
    for j in range(n):
        ax = axes[j, 0]
        ax.plot(run.t, run.q[:, j] * scale, label=f"q{j + 1}", lw=1.2)
        ax.plot(run.t, run.q_ref[:, j] * scale, "--", label=f"q{j + 1} reference", lw=1.0)
        if ideal is not None:
            ax.plot(run.t, ideal[:, j] * scale, ":", color="k", lw=1.2,
                    label="ideal c k/(s^2 + c s + c k)")
        ax.set_ylabel(f"{_joint_label(run, j)}\nangle ({unit})")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[-1, 0].set_xlabel("time (s)")
    _title(fig, run, what)
    _save(fig, out_dir / name, out)


def _finite(t, values):
    """The samples that have a value: a controller publishes its signals every N-th sample
    (``signals_every``), so the rest are NaN, and a line through NaN draws nothing."""
    ok = np.isfinite(values)
    return t[ok], values[ok]


def _sliding(run, out_dir, out, name, what, band):
    """Full range (left) and zoom on the band (right); ``band`` is (N, n) or (n,) or None."""
    sigma = run.signals["sliding_surface"]
    n = run.n_joints
    fig, axes = _figure(n, 2, width=11.0)
    for j in range(n):
        b = None if band is None else (band[:, j] if np.ndim(band) == 2 else np.full(len(run.t), band[j]))
        for col in range(2):
            ax = axes[j, col]
            ax.plot(*_finite(run.t, sigma[:, j]), lw=1.0, label=f"sigma{j + 1}")
            if b is not None:
                tb, bb = _finite(run.t, b)
                ax.fill_between(tb, -bb, bb, color="tab:orange", alpha=0.25, lw=0,
                                label="+/- boundary layer")
            ax.axhline(0.0, color="k", lw=0.5)
            ax.grid(alpha=0.3)
            if col == 1 and b is not None and np.all(np.isfinite(b)):
                lim = 4.0 * float(np.nanmin(b))  # the narrowest band (delta of (19) varies)
                ax.set_ylim(-lim, lim)
                ax.set_title("zoom on the boundary layer", fontsize=8)
        axes[j, 0].set_ylabel(f"{_joint_label(run, j)}\nsigma (rad/s)")
        axes[j, 0].legend(loc="best", fontsize=8)
    axes[-1, 0].set_xlabel("time (s)")
    axes[-1, 1].set_xlabel("time (s)")
    _title(fig, run, what)
    _save(fig, out_dir / name, out)


def _per_joint(run, out_dir, out, name, what, data, ylabel, scale=1.0, titles=None):
    n = run.n_joints
    fig, axes = _figure(n)
    for j in range(n):
        ax = axes[j, 0]
        ax.plot(*_finite(run.t, data[:, j] * scale), lw=1.0)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(f"{_joint_label(run, j)}\n{ylabel}")
        ax.grid(alpha=0.3)
        if titles:
            ax.set_title(titles[j], fontsize=9)
    axes[-1, 0].set_xlabel("time (s)")
    _title(fig, run, what)
    _save(fig, out_dir / name, out)


def _abs_error(run, out_dir, out):
    n = run.n_joints
    fig, axes = _figure(1)
    ax = axes[0, 0]
    err = np.abs(run.error)
    for j in range(n):
        ax.semilogy(run.t, np.maximum(err[:, j], 1e-12), lw=1.0, label=_joint_label(run, j))
    ax.axhline(SETTLE_TOLERANCE_RAD, color="k", ls="--", lw=0.8,
               label=f"settling tolerance {SETTLE_TOLERANCE_RAD} rad")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("|q - q_ref| (rad)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="best", fontsize=8)
    _title(fig, run, "tracking error |e| (log scale)")
    _save(fig, out_dir / "error.png", out)


def _timing(run, out_dir, out):
    ct = run.signals.get("compute_time_us")
    if ct is None or not np.any(np.isfinite(ct)):
        return
    ok = np.isfinite(ct)
    stats = run.timing() or {}
    period_us = run.control_period * 1e6
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 3.6), dpi=DPI, layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    ax1.plot(run.t[ok], ct[ok], ".", ms=1.5)
    ax1.set_xlabel("time (s)")
    ax1.set_ylabel("compute time per step (us)")
    ax1.grid(alpha=0.3)
    ax2.hist(ct[ok], bins=60, color="tab:blue", alpha=0.8)
    ax2.set_xlabel("compute time per step (us)")
    ax2.set_ylabel("samples")
    ax2.grid(alpha=0.3)
    for ax, vertical in ((ax1, False), (ax2, True)):
        if period_us > 0 and np.nanmax(ct) > 0.5 * period_us:
            (ax.axvline if vertical else ax.axhline)(period_us, color="r", ls="--", lw=0.8,
                                                      label=f"control period {period_us:g} us")
            ax.legend(loc="best", fontsize=8)
    if stats:
        ax2.set_title(f"median {stats['median_us']:.1f} us, p99 {stats['p99_us']:.1f} us, "
                      f"max {stats['max_us']:.1f} us", fontsize=9)
    periods = getattr(run, "periods", None)
    if periods is not None:   # realtime: what the arm got, from the bag (vsc_ros.ros.health.period_counts)
        ax1.set_title(f"{periods['steps']} periods: fresh commands {periods['fresh_command_ratio']:.2%}, "
                      f"stale {periods['deadline_miss_ratio']:.2%}, skipped {periods['skipped_ratio']:.2%}",
                      fontsize=9)
    _title(fig, run, "controller compute time per step")
    _save(fig, out_dir / "timing.png", out)


# ------------------------------------------------------------------------------ entry point
def write_figures(run, out_dir: str | os.PathLike) -> list[Path]:
    """Write every figure that the run's data supports into ``out_dir``; return their paths."""
    from vsc_ros.core.output_files import check_output_directory

    out_dir = check_output_directory(out_dir, empty=False)   # a symlink or a file there: OutputError
    out_dir.mkdir(parents=True, exist_ok=True)
    out: list[Path] = []
    kind = run.controller
    paper = law_paper(kind)
    deg = 180.0 / np.pi
    if paper == "000":
        _angles(run, out_dir, out, "paper000_fig2_joint_angles.png",
                "counterpart of paper 000 Fig. 2: joint angles q1, q2 and their references")
        if "sliding_surface" in run.signals:
            _sliding(run, out_dir, out, "paper000_fig3_sliding_variables.png",
                     "counterpart of paper 000 Fig. 3: sliding variables sigma = c e + e_dot "
                     "(band: +/- Phi)", run.boundary_layer)
        if "table_torque" in run.signals:
            # the law's SIGNALS entry: "symbol: what it is (unit)"
            symbol, _, meaning = _signal_label(kind, "table_torque", "tau: table torque (N m)").partition(": ")
            what, _, unit = meaning.rpartition(" (")
            _per_joint(run, out_dir, out, "paper000_fig4_table_torque.png",
                       f"counterpart of paper 000 Fig. 4: {what}", run.signals["table_torque"],
                       f"{symbol} ({unit}")
        _per_joint(run, out_dir, out, "paper000_fig5_angular_errors.png",
                   "counterpart of paper 000 Fig. 5: angular errors e = q - q_d", run.error,
                   "error (deg)", scale=deg)
    elif paper == "003":
        _angles(run, out_dir, out, "paper003_fig2_angle_responses.png",
                "counterpart of paper 003 Fig. 2: angle responses (dotted: ideal sliding-mode "
                "response)" if run.params.get("reference.type") == "step" else
                "counterpart of paper 003 Fig. 2: angle responses", unit="rad",
                ideal=ideal_step_response(run))
        figs = [f"paper 003 Fig. {4 + j}: control signal of link-{j + 1}" if j < 3 else f"link {j + 1}"
                for j in range(run.n_joints)]
        _per_joint(run, out_dir, out, "paper003_fig4-6_control_signals.png",
                   "counterpart of paper 003 Figs. 4-6: control signal u of each link (applied effort)",
                   run.effort, "u (N m)", titles=figs)
        if "sliding_surface" in run.signals:
            band = None
            p = run.params
            if "ivsc.delta_constant" in p and "ivsc.delta_error_gain" in p:
                n = run.n_joints
                d1 = np.resize(np.asarray(p["ivsc.delta_constant"], dtype=float), n)
                d2 = np.resize(np.asarray(p["ivsc.delta_error_gain"], dtype=float), n)
                band = d1 + d2 * np.abs(run.error)
            elif run.boundary_layer is not None:
                band = run.boundary_layer
            _sliding(run, out_dir, out, "ivsc_sliding_variables.png",
                     "IVSC sliding variables sigma = c (theta - k z) + theta_dot (band: +/- delta of (19); "
                     "no paper figure)", band)
    else:
        _angles(run, out_dir, out, "joint_angles.png", "joint angles and references")
        if "sliding_surface" in run.signals:
            _sliding(run, out_dir, out, "sliding_variables.png", "sliding variables",
                     run.boundary_layer)

    _per_joint(run, out_dir, out, "effort.png", "applied effort (after limits)", run.effort,
                   "effort (N m)")
    _abs_error(run, out_dir, out)
    _timing(run, out_dir, out)
    return out
