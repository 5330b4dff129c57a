"""A recorded run read back from its bag: samples joined by header stamp into arrays.

``load_run(bag)`` reads the topics of :mod:`vsc_ros.ros.interface` with :func:`vsc_ros.bag.reader.open_bag`
(mcap-ros2-support decodes the CDR). The samples are the ``joint_states`` (header stamp, integer
nanoseconds). The reference at each is sampled, as the controller samples it, from the ``reference``
chunks spliced in the order recorded (:class:`vsc_ros.core.reference.SampledTrajectory`; a bag of one-point
references per sample reads the same way). The applied effort of sample k is the
``plant_sim/applied_effort`` message of that stamp where there is one, else the ``effort`` field of the
next state (the plant puts the effort applied over the period before into each state).
``<controller_node>/signals`` (optional, possibly every N-th sample) joins on the stamp. States the
reference does not cover, or without a known applied effort, are dropped; that and anything else
(duplicates, a bag that was not closed, no ``run_info``) is reported in ``RunData.warnings``. ``RunData.metrics()``
gives the per-joint dicts of ``vsc-ros simulate --json``.

The messages come from :func:`vsc_ros.analysis.recorded.read_messages` (topic names matched with or without a
namespace); a realtime run's fresh, stale and skipped periods (``RunData.periods``) from
:func:`vsc_ros.analysis.fresh_periods.fresh_periods`.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vsc_ros.analysis.fresh_periods import fresh_periods
from vsc_ros.analysis.metrics import joint_metrics
from vsc_ros.analysis.miss_causes import miss_causes
from vsc_ros.analysis.parameter_changes import read_parameter_changes
from vsc_ros.analysis.run_length import short_bag, short_bag_text
from vsc_ros.analysis.recorded import (AnalysisError, Recorded, flatten_params, in_order, joint_names_of,
                                       not_closed_warning, read_messages, required_topics, run_params,
                                       signals_topic, status_problems)
from vsc_ros.core.reference import SampledTrajectory
from vsc_ros.core.statistics import summary
from vsc_ros.ros import interface as T
from vsc_ros.ros.health import RunHealth
from vsc_ros.ros.messages import trajectory_from_message

__all__ = ["AnalysisError", "RunData", "load_run", "boundary_layer_from_params", "flatten_params"]

COMPUTE_TIME = "compute_time_us"


@dataclass
class RunData:
    """One run as arrays, one row per control sample k (joined on the header stamp t_k).

    ``effort`` is the effort applied over [t_k, t_k+1) (``plant_sim/applied_effort``), ``signals``
    maps a controller signal name to an (N, n) array (NaN where a sample had no signals message)
    and ``compute_time_us`` to an (N,) array. ``boundary_layer`` is the width used for the reaching
    time (``sliding_mode.boundary_layer`` or ``ivsc.delta_constant``), ``None`` for computed torque.
    """

    joint_names: tuple[str, ...]
    t: np.ndarray
    q: np.ndarray
    q_dot: np.ndarray
    q_ref: np.ndarray
    q_ref_dot: np.ndarray
    effort: np.ndarray
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)
    boundary_layer: np.ndarray | None = None
    closed: bool = True
    warnings: list[str] = field(default_factory=list)
    source: str = ""
    stamps_ns: np.ndarray | None = None
    q_ref_ddot: np.ndarray | None = None
    topics: dict[str, str] = field(default_factory=dict)  # role -> topic name used
    diagnostics: dict[str, dict[str, dict[str, float]]] = field(default_factory=dict)
    uncovered_states: int = 0   # recorded states the reference did not cover (dropped from the arrays)
    periods: dict | None = None   # realtime: health.period_counts from the bag alone (None: not derivable)
    miss_causes: dict | None = None   # realtime: where the missed periods went (analysis.miss_causes)
    parameter_changes: list[dict] = field(default_factory=list)   # analysis.parameter_changes, in received order
    #: /diagnostics: levels counted per node, and the non-OK statuses (node, time_s, level, message)
    status_levels: dict[str, dict[str, int]] = field(default_factory=dict)
    status_problems: list[dict] = field(default_factory=list)
    short: dict | None = None   # the bag ends before the run's last period (analysis.run_length.short_bag)

    # ------------------------------------------------------------------ convenience
    @property
    def scenario(self) -> str:
        return str(self.params.get("scenario", "?"))

    @property
    def controller(self) -> str:
        return str(self.params.get("controller", "?"))

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def error(self) -> np.ndarray:
        return self.q - self.q_ref

    @property
    def control_period(self) -> float:
        if "control_period" in self.params:
            return float(self.params["control_period"])
        return float(np.median(np.diff(self.t))) if len(self.t) > 1 else 0.0

    def metrics(self) -> list[dict]:
        """Per-joint metrics in the ``vsc-ros simulate --json`` schema."""
        return joint_metrics(self.joint_names, self.t, self.q, self.q_ref, self.effort,
                             self.signals.get("sliding_surface"), self.boundary_layer)

    def timing(self) -> dict | None:
        """Statistics of the controller's compute time per step (us), or ``None``."""
        ct = self.signals.get(COMPUTE_TIME)
        if ct is None:
            return None
        ct = np.asarray(ct, dtype=float)
        ct = ct[np.isfinite(ct)]
        if ct.size == 0:
            return None
        period_us = self.control_period * 1e6
        stats = summary(ct, (50, 99), mean=True, suffix="_us")
        return {
            "samples": int(ct.size),
            "median_us": stats["p50_us"],
            "p99_us": stats["p99_us"],
            "max_us": stats["max_us"],
            "mean_us": stats["mean_us"],
            "over_period": int(np.count_nonzero(ct > period_us)) if period_us > 0 else 0,
        }

    def health(self) -> RunHealth:
        """Whether the run was controlled (:mod:`vsc_ros.ros.health`), from the bag: states the reference
        did not cover, samples at zero effort on every joint after the first non-zero one (no command for
        the plant's command timeout), and the fresh periods (:attr:`periods`, from the stamps and efforts)."""
        active = np.flatnonzero(np.any(self.effort != 0.0, axis=1))
        zeroed = 0 if active.size == 0 else int(np.count_nonzero(~np.any(self.effort[active[0]:] != 0.0, axis=1)))
        ended = short_bag_text(self.short) if self.short else None
        if self.periods is not None:
            return RunHealth(self.periods["steps"], self.uncovered_states, zeroed, self.periods["fresh_periods"],
                             ended_early=ended)
        return RunHealth(len(self.t), self.uncovered_states, zeroed, None, ended_early=ended)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_simulation(cls, result, params: dict | None = None, source: str = "simulation") -> "RunData":
        """The same arrays from a :class:`vsc_ros.core.simulation.SimulationResult` (no bag)."""
        params = dict(params or {})
        n = len(result.joint_names)
        bl = result.boundary_layer
        if bl is None:
            bl = boundary_layer_from_params(params, n)
        return cls(
            joint_names=tuple(result.joint_names),
            t=np.asarray(result.t, dtype=float),
            q=np.asarray(result.q, dtype=float),
            q_dot=np.asarray(result.q_dot, dtype=float),
            q_ref=np.asarray(result.q_ref, dtype=float),
            q_ref_dot=np.asarray(result.q_ref_dot, dtype=float),
            effort=np.asarray(result.effort, dtype=float),
            signals={k: np.asarray(v, dtype=float) for k, v in result.signals.items()},
            params=params,
            boundary_layer=None if bl is None else np.asarray(bl, dtype=float),
            closed=True,
            warnings=[],
            source=source,
        )


# ---------------------------------------------------------------------------------- helpers
def boundary_layer_from_params(params: dict, n: int) -> np.ndarray | None:
    """The reaching-time band of the scenario's controller per joint: the parameter its law declares as
    ``REACHING_BAND`` (``None`` for a law without one, or one not registered here)."""
    from vsc_ros.core.control import registry

    try:
        law = registry.law(params.get("controller"))
    except KeyError:
        return None
    return law.reaching_band_from(params, n)


# ---------------------------------------------------------------------------------- loading
def load_run(bag_path: str | os.PathLike) -> RunData:
    """Read a recorded run. Raises :class:`AnalysisError` or :class:`vsc_ros.bag.reader.BagError`."""
    from vsc_ros.bag.reader import open_bag

    bag = open_bag(bag_path)
    warnings: list[str] = []
    if not bag.closed:
        warnings.append(not_closed_warning(bag))
    roles = required_topics(bag, warnings)
    params = run_params(bag, roles[T.RUN_INFO], warnings)
    roles["signals"] = signals_topic(bag, params.get("controller"), warnings)
    recorded = read_messages(bag, roles, warnings)
    short = short_bag(list(recorded.states), params) if params else None
    if short:
        warnings.append(short_bag_text(short))
    joint_names = joint_names_of(recorded.states[min(recorded.states)])
    trajectory = _spliced_reference(recorded.references, joint_names, roles[T.REFERENCE])
    joined = _join_on_states(recorded, trajectory, joint_names, roles, warnings)
    if not joined:
        raise AnalysisError(f"{bag.path}: no state is covered by the reference and has a known applied "
                            f"effort (no samples to analyse)")
    run = _run_data(bag, recorded, joined, trajectory, joint_names, roles, params, warnings)
    t0_ns = int(run.stamps_ns[0]) - round(float(run.t[0]) * 1e9)
    run.parameter_changes = read_parameter_changes(bag, params, t0_ns, roles[T.JOINT_STATES])
    run.short = short
    return run


def _join_on_states(recorded: Recorded, trajectory, joint_names, roles: dict, warnings: list[str]) -> dict:
    """Stamp -> (reference sample, applied effort) for each state the reference covers and whose applied
    effort is known (its ``applied_effort`` message, else the next state's ``effort``)."""
    states, applied = recorded.states, recorded.applied
    stamps = sorted(states)
    joined: dict[int, tuple] = {}
    uncovered = no_effort = 0
    for index, s in enumerate(stamps):
        reference = trajectory.sample(s)
        if reference is None:
            uncovered += 1
        elif s in applied:
            joined[s] = (reference, in_order(applied[s].name, applied[s].effort, joint_names,
                                              roles[T.APPLIED_EFFORT]))
        elif index + 1 < len(stamps) and len(states[stamps[index + 1]].effort):
            after = states[stamps[index + 1]]
            joined[s] = (reference, in_order(after.name, after.effort, joint_names,
                                              f"{roles[T.JOINT_STATES]} effort"))
        else:
            no_effort += 1
    recorded.uncovered = uncovered
    if uncovered:
        warnings.append(f"{roles[T.JOINT_STATES]}: {uncovered} state(s) outside the reference "
                        f"({trajectory.start_ns / 1e9:.3f}-{trajectory.end_ns / 1e9:.3f} s) dropped")
    if no_effort:
        warnings.append(f"{roles[T.JOINT_STATES]}: {no_effort} state(s) without a known applied effort "
                        f"(no applied_effort message, no next state) dropped")
    return joined


def _state_arrays(recorded: Recorded, joined: dict, order, joint_names, topic: str) -> dict[str, np.ndarray]:
    """q, q_dot (NaN where a state has no velocity), the reference and the applied effort, (N, n) each."""
    N, n = len(order), len(joint_names)
    out = {name: np.empty((N, n)) for name in ("q", "q_dot", "q_ref", "q_ref_dot", "q_ref_ddot", "effort")}
    for k, s in enumerate(order.tolist()):
        m = recorded.states[s]
        out["q"][k] = in_order(m.name, m.position, joint_names, f"{topic} position")
        out["q_dot"][k] = (in_order(m.name, m.velocity, joint_names, f"{topic} velocity")
                           if len(m.velocity) else np.nan)
        (out["q_ref"][k], out["q_ref_dot"][k], out["q_ref_ddot"][k]), out["effort"][k] = joined[s]
    return out


def _run_data(bag, recorded: Recorded, joined: dict, trajectory, joint_names, roles: dict, params: dict,
              warnings: list[str]) -> RunData:
    """The joined samples as :class:`RunData` (warnings for missing signals and gaps added)."""
    order = np.array(sorted(joined), dtype=np.int64)
    signals_topic = roles["signals"]
    if signals_topic is not None:
        lacking = len(set(joined) - set(recorded.signals))
        if lacking:
            warnings.append(f"{signals_topic}: {lacking} of {len(joined)} samples have no signals message "
                            f"(NaN there; a controller publishes every signals_every-th)")
    arrays = _state_arrays(recorded, joined, order, joint_names, roles[T.JOINT_STATES])
    signals = _signals_arrays(recorded.signals, order, joint_names, warnings, signals_topic)
    if "control_period" in params and len(order) > 1:
        gaps = int(np.count_nonzero(np.diff(order) > 1.5 * float(params["control_period"]) * 1e9))
        if gaps:
            warnings.append(f"{gaps} gap(s) in the joined samples longer than 1.5 control periods")
    t0 = 0 if order[0] < 86_400 * 1_000_000_000 else int(order[0])  # sim time as is, wall time relative
    have_ddot = trajectory.accelerations is not None
    return RunData(
        joint_names=joint_names,
        t=(order - t0).astype(float) / 1e9,  # division: correctly rounded (k Ts exact)
        q=arrays["q"], q_dot=arrays["q_dot"], q_ref=arrays["q_ref"], q_ref_dot=arrays["q_ref_dot"],
        effort=arrays["effort"], signals=signals, params=params,
        boundary_layer=boundary_layer_from_params(params, len(joint_names)),
        closed=bool(bag.closed), warnings=warnings, source=str(bag.path),
        stamps_ns=order, q_ref_ddot=arrays["q_ref_ddot"] if have_ddot else None,
        topics={"joint_states": roles[T.JOINT_STATES], "reference": roles[T.REFERENCE],
                "applied_effort": roles[T.APPLIED_EFFORT] or "", "signals": signals_topic or "",
                "run_info": roles[T.RUN_INFO] or "", "diagnostics": roles[T.DIAGNOSTICS] or ""},
        diagnostics=recorded.diagnostics, uncovered_states=recorded.uncovered,
        **_period_verdicts(recorded, params, joint_names),
        status_levels=recorded.levels, status_problems=status_problems(recorded, t0),
    )


def _period_verdicts(recorded: Recorded, params: dict, joint_names) -> dict:
    """``periods``, :func:`vsc_ros.ros.health.period_counts` of a realtime run from its bag alone
    (:func:`vsc_ros.analysis.fresh_periods.fresh_periods`), and ``miss_causes``
    (:func:`vsc_ros.analysis.miss_causes.miss_causes`); both None in lockstep, without a ``run_info`` t_0 or
    without stamped ``effort_command``s."""
    if params.get("mode") != "realtime" or params.get("start_time_ns") is None or not recorded.commands:
        return {"periods": None, "miss_causes": None}
    verdict = fresh_periods(recorded, params, joint_names)
    if verdict is None:
        return {"periods": None, "miss_causes": None}
    return {"periods": verdict.counts(), "miss_causes": miss_causes(recorded, verdict)}


def _spliced_reference(messages, joint_names, topic: str) -> SampledTrajectory:
    """The recorded reference chunks, spliced in order as the controller splices them.

    Each chunk becomes a trajectory by :func:`vsc_ros.ros.messages.trajectory_from_message` (the
    controller's own conversion); AnalysisError for one that is not a valid trajectory.
    """
    chunks = []
    for index, msg in enumerate(messages):
        try:
            chunks.append(trajectory_from_message(msg, joint_names))
        except ValueError as error:
            raise AnalysisError(f"{topic}: message {index}: {error}") from None
    return splice_in_order(chunks)


def splice_in_order(chunks: list[SampledTrajectory]) -> SampledTrajectory:
    """``chunks[0].spliced(chunks[1]).spliced(chunks[2])...``, computed pairwise.

    Splicing keeps the points of a chunk that come before every later chunk's first point, so it is
    associative in the points it keeps: pairing neighbours costs n log n copies where the left fold
    costs n^2 (30,000 chunks in a 600 s run). Derivatives are dropped where either side of a splice
    lacks them, as in :meth:`SampledTrajectory.spliced`.
    """
    if not chunks:
        raise ValueError("no trajectory to splice")
    while len(chunks) > 1:
        paired = [older.spliced(newer) for older, newer in zip(chunks[0::2], chunks[1::2])]
        chunks = paired + chunks[len(paired) * 2:]
    return chunks[0]


def _signals_arrays(sig: dict, order: np.ndarray, joint_names, warnings, topic) -> dict[str, np.ndarray]:
    """``<signal>.<joint>`` names -> (N, n) arrays; ``compute_time_us`` -> (N,)."""
    if not sig:
        return {}
    N, n = len(order), len(joint_names)
    jindex = {j: i for i, j in enumerate(joint_names)}
    layout_cache: dict[tuple, list] = {}
    out: dict[str, np.ndarray] = {}
    unknown: set[str] = set()
    for k, s in enumerate(order.tolist()):
        m = sig.get(s)
        if m is None:
            continue
        names = tuple(m.name)
        layout = layout_cache.get(names)
        if layout is None:
            layout = []
            for i, full in enumerate(names):
                if full == COMPUTE_TIME:
                    layout.append((i, COMPUTE_TIME, None))
                    continue
                signal, dot, joint = full.partition(".")
                if not dot or joint not in jindex:
                    unknown.add(full)
                    continue
                layout.append((i, signal, jindex[joint]))
            layout_cache[names] = layout
        values = m.position
        for i, signal, j in layout:
            arr = out.get(signal)
            if arr is None:
                arr = np.full((N,) if j is None else (N, n), np.nan)
                out[signal] = arr
            if i < len(values):
                if j is None:
                    arr[k] = values[i]
                else:
                    arr[k, j] = values[i]
    if unknown:
        shown = sorted(unknown)[:5]
        warnings.append(f"{topic}: ignored {len(unknown)} signal name(s) not of the form "
                        f"<signal>.<joint> ({', '.join(shown)})")
    return out


def default_figures_dir(bag_path: str | os.PathLike) -> Path:
    """``<BAG>/figures`` for a bag directory, ``<stem>_figures`` next to a single .mcap file."""
    p = Path(bag_path)
    return p / "figures" if p.is_dir() else p.with_name(p.stem + "_figures")
