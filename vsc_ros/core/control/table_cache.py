"""TVSC tables cached on disk, so a second run of a big arm starts at once.

A built :class:`~vsc_ros.core.control.tables.TorqueTables` of a Pinocchio arm is kept as an ``.npz`` under
``$XDG_CACHE_HOME/vsc_ros/tables`` (default ``~/.cache/vsc_ros/tables``; ``VSC_ROS_TABLE_CACHE`` names another
directory, ``off`` turns the cache off). Its name is the SHA-256 of what the tables are a function of: the
nominal model as Pinocchio serialises it (every inertia, joint placement, axis, armature and gravity: a URDF
changed in its dynamics, other locked joints or positions give another model), the axes, their grids, c and
the mean velocity. A file is written to a temporary name in the same directory and renamed (atomic: a reader
never sees half a file); one that is not a regular file is not read; one that cannot be read or does not hold
these tables is rebuilt with a warning. Tables of fewer than :data:`CACHE_MIN_CELLS` cells are not cached
(they build in well under a second).
"""
from __future__ import annotations

import hashlib
import os
import stat
import tempfile
import warnings
from pathlib import Path

import numpy as np

__all__ = ["CACHE_MIN_CELLS", "cache_dir", "cache_key", "cached_tables", "store"]

CACHE_MIN_CELLS = 10_000
FORMAT = "vsc_ros tables 1"


def cache_dir() -> Path | None:
    """Where tables are cached, or None when the cache is off."""
    chosen = os.environ.get("VSC_ROS_TABLE_CACHE", "")
    if chosen.lower() in ("off", "0", "none"):
        return None
    if chosen:
        return Path(chosen)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "vsc_ros" / "tables"


def cache_key(model, axes, grids, c, mean_velocity) -> str | None:
    """The tables' SHA-256 name, or None for a model Pinocchio cannot serialise (a closed form)."""
    pin_model = getattr(model, "model", None)
    if pin_model is None or not hasattr(pin_model, "saveToString"):
        return None
    digest = hashlib.sha256(FORMAT.encode())
    digest.update(pin_model.saveToString().encode())
    for part in (np.asarray(axes, dtype=np.int64), *[np.asarray(g, dtype=float) for g in grids],
                 np.asarray(c, dtype=float), np.asarray(mean_velocity, dtype=float)):
        digest.update(repr(part.shape).encode())
        digest.update(np.ascontiguousarray(part).tobytes())
    return digest.hexdigest()


def _matches(tables, model, axes, grids, c, mean_velocity) -> bool:
    return (tables.joint_names == tuple(model.joint_names) and tables.axes == tuple(axes)
            and len(tables.grid) == len(grids)
            and all(np.array_equal(a, np.asarray(b, dtype=float)) for a, b in zip(tables.grid, grids))
            and np.array_equal(tables.c, np.broadcast_to(np.asarray(c, dtype=float), tables.c.shape))
            and np.array_equal(tables.mean_velocity,
                               np.broadcast_to(np.asarray(mean_velocity, dtype=float), tables.mean_velocity.shape)))


def cached_tables(key: str, model, axes, grids, c, mean_velocity):
    """The cached tables of ``key``, or None (none yet, the cache off, or a bad file: warned, to be rebuilt)."""
    from vsc_ros.core.control.tables import TorqueTables

    directory = cache_dir()
    if directory is None:
        return None
    path = directory / f"{key}.npz"
    try:
        mode = os.lstat(path).st_mode
    except OSError:
        return None
    if not stat.S_ISREG(mode):
        warnings.warn(f"table cache {path} is not a regular file: not read, the tables are built", stacklevel=2)
        return None
    try:
        tables = TorqueTables.load(path)
    except ValueError as error:
        warnings.warn(f"table cache {path} is unreadable ({error}): rebuilt", stacklevel=2)
        return None
    if not _matches(tables, model, axes, grids, c, mean_velocity):
        warnings.warn(f"table cache {path} holds other tables than its name says: rebuilt", stacklevel=2)
        return None
    return tables


def store(key: str, tables) -> Path | None:
    """Write ``tables`` under ``key`` atomically; None (and a warning) when the cache directory is not writable."""
    directory = cache_dir()
    if directory is None:
        return None
    path = directory / f"{key}.npz"
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=directory, prefix=f".{key}.", suffix=".tmp", delete=False) as handle:
            temporary = Path(handle.name)
            try:
                tables.save(handle)
                handle.flush()
                os.fsync(handle.fileno())
            except BaseException:
                temporary.unlink(missing_ok=True)
                raise
        os.replace(temporary, path)
    except OSError as error:
        warnings.warn(f"table cache {directory} not writable ({error}): the tables are not kept", stacklevel=2)
        return None
    return path
