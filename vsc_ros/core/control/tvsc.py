"""TVSC: table look-up variable structure control (Huang & Chang, paper 000).

Per sample k, with e = q - q_d and the joint velocity from backward differences by default:

    sigma   = C e + e_dot                                         (4), (21)
    tau^(k) = 1/2 (tau~(k) + tau~(k-1))                           (22)  buffer averaging
    tau     = tau^ + mu^ (C q_d_dot + q_d_ddot - beta sat(sigma/Phi))   (23)

where tau~ and mu^ are picked from the tables of tau* and mu* (:mod:`vsc_ros.core.control.tables`).
Law (23) prints "alpha x_d double-dot"; with x = [q, q_dot] the derivation (17) needs
alpha x_d-dot = C q_d_dot + q_d_ddot, which is what is implemented.
"""
from __future__ import annotations

import sys
import time

import numpy as np

from vsc_ros.core.control.base import (SLIDING_MODE_PARAMETERS, SLIDING_MODE_SIGNALS, ControlStep, VelocityEstimate,
                                       per_joint)
from vsc_ros.core.control.law import ControlLaw
from vsc_ros.core.control import table_cache
from vsc_ros.core.control.switching import saturation
from vsc_ros.core.control.table_joints import default_grids
from vsc_ros.core.control.tables import INTERPOLATIONS, TABLE_CELLS_MAX, TorqueTables, check_cells, grid_points
from vsc_ros.core.models.base import joint_columns, joint_stack, matrix_entries
from vsc_ros.core.parameters import ParameterSpec

#: the most table cells a running controller rebuilds when a parameter changes, which holds its loop meanwhile:
#: at the ~60,000 cells/s measured for the two-link arm about 0.7 s, inside the plant's 2 s command timeout (a
#: finer table: build it offline, ``vsc-ros table --out`` and ``table.file``)
LIVE_TABLE_CELLS_MAX = 40_000

#: the parameters the tables are built from (their change means new tables)
TABLE_PARAMETERS = ("sliding_mode.c", "table.step_deg", "table.min_deg", "table.max_deg", "table.mean_velocity",
                    "table.joints", "table.file", "table.dependence_tolerance")
#: with ``table.file`` the grid and the velocity come from the file (its c must equal sliding_mode.c)
FROM_TABLE_FILE = ("table.step_deg", "table.min_deg", "table.max_deg", "table.mean_velocity", "table.joints",
                   "table.dependence_tolerance")

PARAMETERS = SLIDING_MODE_PARAMETERS + (
    ParameterSpec("table.step_deg", "double", "table grid step", minimum=0.01, maximum=180.0, default=10.0,
                  unit="deg"),
    ParameterSpec("table.min_deg", "double", "table grid start", minimum=-360.0, maximum=360.0, default=-180.0,
                  unit="deg"),
    ParameterSpec("table.max_deg", "double", "table grid end", minimum=-360.0, maximum=360.0, default=180.0,
                  unit="deg"),
    ParameterSpec("table.mean_velocity", "double_array", "joint velocity x3, x4 the tables assume (paper 000: pi/2)",
                  default=[np.pi / 2], unit="rad/s"),
    ParameterSpec("table.interpolation", "string", "table pick-up", choices=INTERPOLATIONS, default="nearest"),
    ParameterSpec("table.averaging", "bool", "buffer averaging (22) of consecutive table torques", default=True),
    ParameterSpec("table.joints", "string_array", "joints the tables span (empty: those M and h + g depend on; arm "
                  "urdf: found from the model, table.dependence_tolerance)", read_only=True, default=[]),
    ParameterSpec("table.dependence_tolerance", "double", "arm urdf, table.joints empty: a joint is spanned when "
                  "moving it changes mu* or tau* by this share of their largest entry (table_joints.py)", minimum=0.0,
                  maximum=1.0, read_only=True, default=0.01),
    ParameterSpec("table.file", "string", "load tables from this .npz (vsc-ros table --out) instead of building "
                  "them (empty: build)", read_only=True, default=""),
)


def tables_from_parameters(params: dict, model, progress=None, read_cache: bool = True) -> TorqueTables:
    """The TVSC tables of a scenario: loaded from ``table.file`` when set, else from the cache or built from the
    nominal model (Tables 1-2, eqs. 7-11; :mod:`vsc_ros.core.control.table_cache`). ``table.joints`` empty on a
    URDF arm: the representation of :func:`vsc_ros.core.control.table_joints.default_grids`. The result's
    ``build_info`` says where the tables came from, how long that took and what they span. ``read_cache``
    false: built even when cached (and stored again). ValueError saying why not."""
    value = TVSC.parameter
    start = time.perf_counter()
    if value(params, "table.file"):
        tables = _tables_from_file(params, model)
        tables.build_info = _info(tables, "file", start, None)
        return tables
    c, velocity = value(params, "sliding_mode.c"), value(params, "table.mean_velocity")
    step, span = value(params, "table.step_deg"), (value(params, "table.min_deg"), value(params, "table.max_deg"))
    chosen = None
    joints = value(params, "table.joints")
    try:
        if joints:
            try:
                axes = [model.joint_names.index(j) for j in joints]
            except ValueError:
                raise ValueError(f"table.joints {joints} are not all joints of the arm "
                                 f"{list(model.joint_names)}") from None
        elif params.get("arm") == "urdf":
            grid_points(step, span)
            axes, grids, chosen = default_grids(model, per_joint(c, model.n_joints, "sliding_mode.c", positive=True),
                                                per_joint(velocity, model.n_joints, "table.mean_velocity"), step,
                                                span, value(params, "table.dependence_tolerance"))
        else:
            axes = model.configuration_joints
        if chosen is None:
            points = grid_points(step, span)
            check_cells(points, [model.joint_names[a] for a in axes], model.n_joints, TABLE_CELLS_MAX)
            grids = [np.radians(span[0] + step * np.arange(points))] * len(axes)
        n = model.n_joints
        c, velocity = per_joint(c, n, "sliding_mode.c", positive=True), per_joint(velocity, n, "table.mean_velocity")
        cells = int(np.prod([len(g) for g in grids]))
        key = table_cache.cache_key(model, axes, grids, c, velocity) if cells >= table_cache.CACHE_MIN_CELLS else None
        tables = (None if key is None or not read_cache
                  else table_cache.cached_tables(key, model, axes, grids, c, velocity))
        if tables is not None:
            tables.build_info = _info(tables, "cache", start, chosen)
            return tables
        tables = TorqueTables.build(model, c=c, mean_velocity=velocity, axes=axes, grids=grids,
                                    progress=progress if progress is not None else _stderr_progress(start))
    except ValueError as error:
        raise ValueError(f"table: {error}") from None
    stored = None if key is None else table_cache.store(key, tables)
    tables.build_info = _info(tables, "built", start, chosen, stored)
    return tables


def _tables_from_file(params: dict, model) -> TorqueTables:
    path = params["table.file"]
    tables = TorqueTables.load(path)
    if tables.joint_names != model.joint_names:
        raise ValueError(f"table file {path} is for joints {list(tables.joint_names)},"
                         f" not {list(model.joint_names)}")
    # tau* of (9) depends on c, and TVSC's sliding surface uses the tables' c: a different
    # sliding_mode.c would be silently ignored
    if "sliding_mode.c" in params:
        wanted = np.resize(np.asarray(params["sliding_mode.c"], dtype=float), len(tables.c))
        if not np.allclose(wanted, tables.c, rtol=1e-12, atol=0.0):
            raise ValueError(f"table file {path} was built with c = {tables.c.tolist()}, but sliding_mode.c = "
                             f"{list(params['sliding_mode.c'])}: set sliding_mode.c to the file's c or rebuild "
                             "the file (vsc-ros table --c ...)")
    return tables


def _info(tables: TorqueTables, origin: str, start: float, chosen: dict | None, cache_file=None) -> dict:
    """Where the tables came from (built, cache, file), in how long, over which joints and steps."""
    return {"origin": origin, "seconds": time.perf_counter() - start,
            "cells": int(np.prod([len(g) for g in tables.grid])),
            "joints": [tables.joint_names[a] for a in tables.axes],
            "steps_deg": [float(np.degrees(g[1] - g[0])) if len(g) > 1 else 0.0 for g in tables.grid],
            "from_model": chosen is not None,
            "left_out": None if chosen is None else {tables.joint_names[j]: chosen["influence"][j]
                                                     for j in chosen["left_out"]},
            "cache_file": None if cache_file is None else str(cache_file)}


#: a build longer than this shows its progress on stderr, once per this many seconds
PROGRESS_AFTER_S = 2.0


def _stderr_progress(start: float):
    """A ``progress(done, total)`` that writes one stderr line every :data:`PROGRESS_AFTER_S` of a long build."""
    shown = [start]

    def progress(done: int, total: int) -> None:
        now = time.perf_counter()
        if now - shown[0] >= PROGRESS_AFTER_S:
            shown[0] = now
            print(f"TVSC tables: {100 * done / total:.0f}% ({done:,} of {total:,} cells, {now - start:.0f} s)",
                  file=sys.stderr, flush=True)
    return progress


def _table_key(params: dict) -> tuple:
    return tuple(repr(params.get(name)) for name in TABLE_PARAMETERS)


class TVSC(ControlLaw):
    """Table look-up sliding-mode controller over prebuilt :class:`TorqueTables`."""

    MEMORY = ("_previous_table_torque",)
    PARAMETERS = PARAMETERS
    REACHING_BAND = "sliding_mode.boundary_layer"
    SWITCHING_GAINS = ("sliding_mode.beta",)
    PAPER = "000"
    SIGNALS = {**SLIDING_MODE_SIGNALS,
               "table_torque": "tau^: the value of tau^ (table torque after averaging (22)) (N m)"}

    @classmethod
    def from_parameters(cls, params: dict, model, previous=None) -> "TVSC":
        """TVSC of a scenario; the tables of ``previous`` (a TVSC) are kept when none of
        :data:`TABLE_PARAMETERS` changed (a gain changed at run time needs no new tables)."""
        key = _table_key(params)
        if isinstance(previous, TVSC) and previous.table_key == key:
            tables = previous.tables
        else:
            tables = tables_from_parameters(params, model)
        value = cls.parameter
        law = cls(tables, beta=value(params, "sliding_mode.beta"),
                  boundary_layer=value(params, "sliding_mode.boundary_layer"),
                  control_period=params["control_period"], interpolation=value(params, "table.interpolation"),
                  averaging=value(params, "table.averaging"),
                  velocity_source=value(params, "sliding_mode.velocity_source"))
        law.table_key = key
        return law

    @classmethod
    def live_change_error(cls, params: dict, model, previous=None) -> str | None:
        """Why a run-time change to ``params`` is refused: new tables of more than :data:`LIVE_TABLE_CELLS_MAX`
        cells (the rebuild holds the node's loop)."""
        if (isinstance(previous, TVSC) and previous.table_key == _table_key(params)) or params.get("table.file"):
            return None
        joints = params.get("table.joints") or [model.joint_names[a] for a in model.configuration_joints]
        value = cls.parameter
        try:
            points = grid_points(value(params, "table.step_deg"),
                                 (value(params, "table.min_deg"), value(params, "table.max_deg")))
            check_cells(points, joints, model.n_joints, LIVE_TABLE_CELLS_MAX)
        except ValueError as error:
            return str(error)
        return None

    @classmethod
    def inert_reason(cls, name: str, params: dict) -> str | None:
        if name in FROM_TABLE_FILE and params.get("table.file"):
            return f"the tables come from table.file {params['table.file']}"
        return None

    def __init__(self, tables: TorqueTables, beta=45.0, boundary_layer=0.05, control_period=1e-3,
                 interpolation: str = "nearest", averaging: bool = True,
                 velocity_source: str = "difference"):
        n = len(tables.joint_names)
        self.tables = tables
        self.c = tables.c  # the sliding surface must use the c the tables were built with
        self.beta = per_joint(beta, n, "beta", positive=True)
        self.boundary_layer = per_joint(boundary_layer, n, "boundary_layer", positive=True)
        if interpolation not in INTERPOLATIONS:
            raise ValueError(f"interpolation must be one of {INTERPOLATIONS}, got {interpolation!r}")
        self.interpolation = interpolation
        self.averaging = bool(averaging)
        self.velocity = VelocityEstimate(velocity_source, control_period)
        self._joint_gains = list(zip(self.c.tolist(), self.beta.tolist(), self.boundary_layer.tolist()))
        self.table_key = None   # from_parameters: what the tables were built from
        self.reset()

    def reset(self) -> None:
        self.velocity.reset()
        self._previous_table_torque = None

    def equivalent_control_estimate(self, q, q_dot):
        """(tau^, mu^): the tables' estimates of tau* and mu* = M(q) at the states ``q`` (paper 000 (10)-(11);
        ``q_dot`` is not needed: the tables assume ``table.mean_velocity``)."""
        return self.tables.lookup(q, self.interpolation)

    def update(self, q, q_dot_measured, q_ref, q_ref_dot, q_ref_ddot, elapsed=None) -> ControlStep:
        """One sample; ``elapsed`` is the time since the previous one when it is not one period.

        Written per joint on :func:`~vsc_ros.core.models.base.joint_columns` (Python floats for one state,
        (B,) columns for a batch): the same operations either way, so a batch row equals the single run bit
        for bit, and one state costs no numpy call per term (the realtime loop runs this every period).
        """
        q_dot = self.velocity(q, q_dot_measured, elapsed)
        table_torque, table_inertia = self.tables.lookup(q, self.interpolation)
        previous, self._previous_table_torque = self._previous_table_torque, table_torque
        before = joint_columns(previous) if self.averaging and previous is not None else None
        position, velocity = joint_columns(q), joint_columns(q_dot)
        reference, reference_rate, reference_acceleration = (joint_columns(q_ref), joint_columns(q_ref_dot),
                                                              joint_columns(q_ref_ddot))
        torque = joint_columns(table_torque)
        inertia = matrix_entries(table_inertia)
        error, error_rate, sliding_surface, switching, averaged_torque, correction = [], [], [], [], [], []
        for i, (c, beta, phi) in enumerate(self._joint_gains):
            e = position[i] - reference[i]
            e_dot = velocity[i] - reference_rate[i]
            sigma = c * e + e_dot                                               # (21)
            sat = saturation(sigma, phi)
            error.append(e)
            error_rate.append(e_dot)
            sliding_surface.append(sigma)
            switching.append(sat)
            averaged_torque.append(torque[i] if before is None else 0.5 * (torque[i] + before[i]))   # (22)
            correction.append(c * reference_rate[i] + reference_acceleration[i] - beta * sat)
        effort = []
        for i, row in enumerate(inertia):
            weighted = row[0] * correction[0]
            for j in range(1, len(row)):
                weighted = weighted + row[j] * correction[j]
            effort.append(averaged_torque[i] + weighted)                      # (23)
        # the signals stacked only when read: the node reads them every signals_every-th sample
        return ControlStep(joint_stack(effort), lambda: {
            "sliding_surface": joint_stack(sliding_surface),
            "error": joint_stack(error),
            "error_rate": joint_stack(error_rate),
            "table_torque": joint_stack(averaged_torque),
            "switching": joint_stack(switching),
        })
