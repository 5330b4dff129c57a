"""Look-up tables of tau* and mu* for TVSC (paper 000, Tables 1 and 2).

With the plant written as x_dot = A x + B tau + G, x = [q, q_dot], and alpha = [C I] (5):

    tau* = -(alpha B)^-1 (alpha A x + alpha G)       (9), Table 1
    mu*  =  (alpha B)^-1                            (9), Table 2

alpha B is the lower block of B, i.e. M(q)^-1, and alpha A x + alpha G = C q_dot - M^-1 (h + g), so

    mu*  = M(q)
    tau* = h(q, q_dot) + g(q) - M(q) C q_dot

evaluated offline on a joint-angle grid with q_dot fixed at the assumed mean joint velocity
(paper 000: pi/2 rad/s for both links). The table axes are the joints the dynamics depend on
(both joints of the two-link arm; q2, q3 of the PUMA 560, whose joint 1 turns about gravity).

A grid over the full circle wraps (190 deg is -170 deg). Any other grid clamps a joint angle outside
it to the nearest edge: the look-up then returns the edge's values (on a -90..90 deg two-link grid,
q1 = 100 deg is 4.1 N m off). That is counted in :attr:`TorqueTables.clamped_lookups` (for a
controller's diagnostics) and warned about once per table.
"""
from __future__ import annotations

import csv
import io
import json
import math
import warnings
from itertools import product
from pathlib import Path

import numpy as np

from vsc_ros.core.control.base import per_joint
from vsc_ros.core.models.base import ArmModel, clamp, joint_columns

INTERPOLATIONS = ("nearest", "linear")


#: the most cells :meth:`TorqueTables.build` tabulates (about 35 s at the ~60,000 cells/s measured for the
#: two-link arm; tau* and mu* of a 3-joint arm take 96 bytes a cell)
TABLE_CELLS_MAX = 2_000_000


def grid_points(step_deg: float, range_deg) -> int:
    """Grid points along one axis of a table every ``step_deg`` over ``range_deg``; ValueError when the
    step is not positive and finite or does not divide the range."""
    lo, hi = (float(v) for v in range_deg)
    if not (step_deg > 0 and math.isfinite(step_deg)):
        raise ValueError(f"table step must be > 0 degrees, got {step_deg}")
    if not hi > lo:
        raise ValueError(f"table range must have max > min, got [{lo}, {hi}] deg")
    cells = (hi - lo) / step_deg
    if not math.isfinite(cells) or abs(cells - round(cells)) > 1e-9:
        raise ValueError(f"table step {step_deg} deg does not divide the range [{lo}, {hi}] deg")
    return int(round(cells)) + 1


def check_cells(points: int, joints, n_joints: int, limit: int) -> None:
    """ValueError, with the figures, when a table of ``points`` per axis over ``joints`` exceeds ``limit`` cells."""
    cells = points ** len(joints)
    if cells > limit:
        size = cells * (n_joints + n_joints ** 2) * 8
        raise ValueError(f"{points}^{len(joints)} = {cells:.3g} table cells over joints {list(joints)} "
                         f"(about {size / 1e9:.3g} GB) is more than the {limit:,} allowed: span fewer joints "
                         "(table.joints: those the dynamics really depend on) or a coarser step")


#: the most bytes a table file may unpack to: the largest table :meth:`TorqueTables.build` makes (its
#: cell limit, a six-joint arm: 42 floats a cell) with room to spare
TABLE_FILE_BYTES_MAX = 1e9


def _check_file_size(path: Path) -> None:
    """ValueError when the arrays in the .npz ``path`` would unpack to more than :data:`TABLE_FILE_BYTES_MAX`
    (read from the zip directory, before anything is unpacked)."""
    import zipfile

    from vsc_ros.core.output_files import input_problem

    problem = input_problem(path)
    if problem:
        raise ValueError(problem)
    if not zipfile.is_zipfile(path):
        return   # np.load says what it is not
    with zipfile.ZipFile(path) as archive:
        size = sum(member.file_size for member in archive.infolist())
    if size > TABLE_FILE_BYTES_MAX:
        raise ValueError(f"its arrays unpack to {size / 1e9:.3g} GB, more than the {TABLE_FILE_BYTES_MAX / 1e9:g} GB "
                         f"a table takes")


class TorqueTables:
    """tau* and mu* on a regular grid over ``axes`` (joint indices), in radians inside."""

    def __init__(self, axes, grid, tau, mu, joint_names, c, mean_velocity):
        self.axes = tuple(int(a) for a in axes)
        self.grid = [np.asarray(g, dtype=float) for g in grid]
        self.tau = np.asarray(tau, dtype=float)
        self.mu = np.asarray(mu, dtype=float)
        self.joint_names = tuple(joint_names)
        self.c = np.asarray(c, dtype=float)
        self.mean_velocity = np.asarray(mean_velocity, dtype=float)
        n = len(self.joint_names)
        shape = tuple(len(g) for g in self.grid)
        for name, values in (("tau", self.tau), ("mu", self.mu), ("c", self.c), ("mean_velocity", self.mean_velocity),
                             *(("grid", g) for g in self.grid)):
            if not np.all(np.isfinite(values)):
                raise ValueError(f"table {name} holds NaN or Inf: every entry must be finite")
        if self.tau.shape != shape + (n,) or self.mu.shape != shape + (n, n):
            raise ValueError(f"table shapes {self.tau.shape}, {self.mu.shape} do not fit grid {shape}"
                             f" and {n} joints")
        self._lower = np.array([g[0] for g in self.grid])
        self._step = np.array([g[1] - g[0] if len(g) > 1 else 1.0 for g in self.grid])
        self._size = np.array(shape)
        # A grid spanning the full circle wraps; any other range clamps at its ends.
        self._wraps = [len(g) > 1 and math.isclose(g[-1] - g[0], 2 * math.pi, abs_tol=1e-9)
                       for g in self.grid]
        self._axis_info = [(axis, float(g[0]), float(step), len(g), wraps) for axis, g, step, wraps
                           in zip(self.axes, self.grid, self._step, self._wraps)]
        #: look-ups with a joint angle outside a grid that does not wrap (answered from the edge)
        self.clamped_lookups = 0
        self._warned_clamp = False

    # --- building ------------------------------------------------------------------------------
    @classmethod
    def build(cls, model: ArmModel, c, mean_velocity=math.pi / 2, step_deg: float = 10.0,
              range_deg=(-180.0, 180.0), axes=None, grids=None, progress=None) -> "TorqueTables":
        """Tabulate tau* and mu* of ``model`` (paper 000 (9)) every ``step_deg`` over ``range_deg``, or over
        ``grids`` (one radian array per axis: a step and range per joint). ``progress(done, total)`` is called
        every 4096 cells."""
        n = model.n_joints
        c = per_joint(c, n, "c", positive=True)
        mean_velocity = per_joint(mean_velocity, n, "mean_velocity")
        lo, hi = (float(v) for v in range_deg)
        axes = tuple(model.configuration_joints if axes is None else axes)
        if any(not 0 <= a < n for a in axes) or len(set(axes)) != len(axes):
            raise ValueError(f"table axes {axes} must be distinct joint indices below {n}")
        if grids is None:
            points = grid_points(step_deg, (lo, hi))
            check_cells(points, [model.joint_names[a] for a in axes], n, TABLE_CELLS_MAX)   # before any allocation
            grid = [np.radians(lo + step_deg * np.arange(points))] * len(axes)
        else:
            grid = [np.asarray(g, dtype=float) for g in grids]
            if len(grid) != len(axes) or math.prod(len(g) for g in grid) > TABLE_CELLS_MAX:
                raise ValueError(f"table grids {[len(g) for g in grid]} do not fit axes {axes} within "
                                 f"{TABLE_CELLS_MAX:,} cells")
        shape = tuple(len(g) for g in grid)
        tau = np.empty(shape + (n,))
        mu = np.empty(shape + (n, n))
        q = np.zeros(n)
        total = math.prod(shape)
        for done, cell in enumerate(product(*(range(s) for s in shape))):
            if progress is not None and done % 4096 == 0:
                progress(done, total)
            for i, (axis, index) in enumerate(zip(axes, cell)):
                q[axis] = grid[i][index]
            inertia = model.mass_matrix(q)
            mu[cell] = inertia                                                   # (9): mu* = (alpha B)^-1
            tau[cell] = model.bias(q, mean_velocity) - inertia @ (c * mean_velocity)  # (9): tau*
        return cls(axes, grid, tau, mu, model.joint_names, c, mean_velocity)

    # --- pick-up at run time -------------------------------------------------------------------
    def _fractional_index(self, q: np.ndarray) -> list:
        """Grid coordinates of q along each axis, wrapped (full circle) or clamped to the grid.

        Floats for one state (this runs every control step, where numpy's per-call overhead on two
        or three numbers would cost more than the arithmetic), (B,) arrays for a batch of states.
        """
        columns = joint_columns(q)
        index = []
        clamped = False
        for axis, lower, step, size, wraps in self._axis_info:
            offset = columns[axis] - lower
            if wraps:
                offset %= 2 * math.pi
            position = offset / step
            if (position < -1e-9 or position > size - 1 + 1e-9) if isinstance(position, float) \
                    else bool(np.any((position < -1e-9) | (position > size - 1 + 1e-9))):
                clamped = True
            index.append(clamp(position, 0.0, size - 1.0))
        if clamped:
            self._count_clamped(q)
        return index

    def _count_clamped(self, q) -> None:
        self.clamped_lookups += 1
        if not self._warned_clamp:
            if np.ndim(q) == 2:  # a batch: the first row outside the grid
                q = next(row for row in q if any(
                    not lower - 1e-9 <= float(row[axis]) <= lower + step * (size - 1) + 1e-9
                    for axis, lower, step, size, _ in self._axis_info))
            self._warned_clamp = True
            outside = [f"{self.joint_names[axis]} = {math.degrees(float(q[axis])):.1f} deg"
                       for axis, lower, step, size, _ in self._axis_info
                       if not lower - 1e-9 <= float(q[axis]) <= lower + step * (size - 1) + 1e-9]
            ranges = ", ".join(f"{self.joint_names[a]} [{g[0]:g}, {g[-1]:g}] deg"
                               for a, g in zip(self.axes, self.grid_deg()))
            warnings.warn(f"table look-up outside the grid ({', '.join(outside)}; grid {ranges}): the edge "
                          "value is used; further clamped look-ups are only counted (clamped_lookups)",
                          UserWarning, stacklevel=4)

    def nearest(self, q: np.ndarray):
        """(tau~, mu^) of the nearest grid cell, as paper 000 picks them. Views: do not modify."""
        cell = tuple(int(i + 0.5) if isinstance(i, float) else (i + 0.5).astype(np.intp)
                     for i in self._fractional_index(q))
        return self.tau[cell], self.mu[cell]

    def linear(self, q: np.ndarray):
        """(tau~, mu^) multilinearly interpolated between the surrounding grid points."""
        index = np.array(self._fractional_index(q))                    # (axes,) or (axes, B)
        size = self._size.reshape((-1,) + (1,) * (index.ndim - 1))
        base = np.minimum(np.floor(index).astype(int), size - 2).clip(0)
        weight = index - base
        tau = np.zeros(index.shape[1:] + self.tau.shape[-1:])
        mu = np.zeros(index.shape[1:] + self.mu.shape[-2:])
        for corner in product((0, 1), repeat=len(self.axes)):
            w = 1.0
            for frac, bit in zip(weight, corner):
                w = w * (frac if bit else 1.0 - frac)
            if np.ndim(w) == 0 and w == 0.0:
                continue
            cell = tuple(b + bit for b, bit in zip(base, corner))
            w = np.asarray(w)[..., None]
            tau += w * self.tau[cell]
            mu += w[..., None] * self.mu[cell]
        return tau, mu

    def lookup(self, q: np.ndarray, interpolation: str = "nearest"):
        if interpolation == "nearest":
            return self.nearest(q)
        if interpolation == "linear":
            return self.linear(q)
        raise ValueError(f"interpolation must be one of {INTERPOLATIONS}, got {interpolation!r}")

    # --- files -----------------------------------------------------------------------------------
    def save(self, path) -> None:
        """Write an ``.npz`` file (``path``: a file name or an open binary file) that :meth:`load` reads back."""
        # one (axes, points) array when every axis has as many points, else one array per axis (a step per joint)
        grids = ({"grid": np.array(self.grid)} if len({len(g) for g in self.grid}) <= 1
                 else {f"grid_{i}": g for i, g in enumerate(self.grid)})
        np.savez(path, axes=np.array(self.axes), tau=self.tau, mu=self.mu, joint_names=np.array(self.joint_names),
                 c=self.c, mean_velocity=self.mean_velocity, **grids)

    @classmethod
    def load(cls, path) -> "TorqueTables":
        path = Path(path)
        try:
            _check_file_size(path)
            with np.load(path, allow_pickle=False) as data:
                grid = (list(data["grid"]) if "grid" in data.files
                        else [data[f"grid_{i}"] for i in range(len(data["axes"]))])
                return cls(data["axes"], grid, data["tau"], data["mu"],
                           [str(n) for n in data["joint_names"]], data["c"], data["mean_velocity"])
        except FileNotFoundError:
            raise ValueError(f"table file {path} does not exist") from None
        except (OSError, KeyError, ValueError) as error:
            raise ValueError(f"table file {path} is not a vsc_ros table (.npz): {error}") from None

    # --- shown to people (degrees) ---------------------------------------------------------------
    def grid_deg(self) -> list[list[float]]:
        return [[round(float(v), 6) for v in np.degrees(g)] for g in self.grid]

    def to_json_dict(self) -> dict:
        return {
            "joints": list(self.joint_names),
            "axes": [self.joint_names[a] for a in self.axes],
            "c": self.c.tolist(),
            "mean_velocity": self.mean_velocity.tolist(),
            "grid_deg": self.grid_deg(),
            "tau": self.tau.tolist(),
            "mu": self.mu.tolist(),
        }

    def to_json(self) -> str:
        return json.dumps(self.to_json_dict())

    def to_csv(self) -> str:
        """One row per grid cell: axis angles (deg), tau per joint, mu row-major."""
        out = io.StringIO()
        writer = csv.writer(out)
        n = len(self.joint_names)
        writer.writerow([f"{self.joint_names[a]}_deg" for a in self.axes]
                        + [f"tau.{j}" for j in self.joint_names]
                        + [f"mu.{r}{c}" for r in range(1, n + 1) for c in range(1, n + 1)])
        degrees = self.grid_deg()
        for cell in product(*(range(len(g)) for g in self.grid)):
            writer.writerow([degrees[i][k] for i, k in enumerate(cell)]
                            + [f"{v:.6g}" for v in self.tau[cell]]
                            + [f"{v:.6g}" for v in self.mu[cell].ravel()])
        return out.getvalue()

    def to_text(self, max_columns: int = 3) -> str:
        """Tables 1 and 2 in the paper's layout (rows: first axis, columns: second axis, degrees).

        Shows the first ``max_columns - 1`` columns and the last one, as the paper does; for a one-axis
        table rows are the grid, for more than two axes the remaining axes are held at their first value.
        """
        degrees = self.grid_deg()
        rows = degrees[0]
        columns = degrees[1] if len(degrees) > 1 else [None]
        shown = list(range(len(columns)))
        if len(shown) > max_columns:
            shown = shown[: max_columns - 1] + [shown[-1]]
        row_shown = list(range(len(rows)))
        if len(row_shown) > max_columns:
            row_shown = row_shown[: max_columns - 1] + [row_shown[-1]]
        n = len(self.joint_names)
        head_row = self.joint_names[self.axes[0]]
        head_col = self.joint_names[self.axes[1]] if len(self.axes) > 1 else ""

        def cell_of(i, j):
            cell = [i] + ([j] if len(self.axes) > 1 else []) + [0] * max(0, len(self.axes) - 2)
            return tuple(cell)

        lines = [f"Table 1: tau* (N m) at q_dot = {self.mean_velocity.tolist()} rad/s, c = {self.c.tolist()}",
                 f"{head_row} \\ {head_col}".ljust(12) + "".join(
                     f"{columns[j]:>{9 * n}.0f}" if columns[j] is not None else " " * 9 * n for j in shown)]
        for i in row_shown:
            lines.append(f"{rows[i]:>8.0f}    " + "".join(
                "".join(f"{v:9.2f}" for v in self.tau[cell_of(i, j)]) for j in shown))
        lines += ["", "Table 2: mu* = M(q) (kg m^2)",
                  f"{head_row} \\ {head_col}".ljust(12) + "".join(
                      f"{columns[j]:>{9 * n}.0f}" if columns[j] is not None else " " * 9 * n for j in shown)]
        for i in row_shown:
            for r in range(n):
                label = f"{rows[i]:>8.0f}    " if r == 0 else " " * 12
                lines.append(label + "".join(
                    "".join(f"{v:9.2f}" for v in self.mu[cell_of(i, j)][r]) for j in shown))
        return "\n".join(lines)
