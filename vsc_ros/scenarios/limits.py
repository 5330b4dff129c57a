"""A scenario's joint limits: what its plant applies (effort) and what its run is checked against (velocity,
position), from the parameters alone, so that ``simulate``, the ROS plant and ``analyze`` of a bag (its
``run_info``) take the same limits.

* ``arm: urdf``: the URDF's ``<limit>`` of every joint left after ``urdf.locked_joints``; its effort limits are
  applied by the plant (a driver's saturation) unless ``plant.urdf_effort_limits`` is false;
* the papers' arms (two_link, puma560, ...): none (the papers assume "a huge torque can be supplied"; the
  shipped URDFs' position limits are placeholders);
* ``plant.effort_limit`` > 0 replaces the effort limit of its joint on either.
"""
from __future__ import annotations

import functools
import os

import numpy as np

from vsc_ros.core.limits import JointLimits
from vsc_ros.scenarios.schema import value

__all__ = ["effort_limits", "scenario_limits"]


@functools.lru_cache(maxsize=16)
def _urdf_limits(path: str, mtime_ns: int, locked: tuple[str, ...], positions: tuple[float, ...]) -> JointLimits:
    """The URDF's limits (cached per file version: the plant asks again at every run-time change)."""
    import pinocchio as pin

    from vsc_ros.core.models.locked_joints import reduce_model

    model = reduce_model(pin.buildModelFromUrdf(path), list(locked), list(positions))
    return JointLimits.of_model(model, source=f"the URDF's <limit> of {os.path.basename(path)}")


def _urdf_path(params: dict) -> str:
    from vsc_ros.core.models import urdf_path

    path = value(params, "urdf_file")
    return str(path if os.path.isfile(path) or os.sep in path else urdf_path(path))


def scenario_limits(params: dict, n: int) -> JointLimits:
    """The limits of a run of ``params`` on ``n`` joints (effort as the plant applies it)."""
    if params.get("arm") == "urdf":
        path = _urdf_path(params)
        limits = _urdf_limits(path, os.stat(path).st_mtime_ns, tuple(value(params, "urdf.locked_joints")),
                              tuple(value(params, "urdf.locked_positions")))
        if len(limits.effort) != n:
            raise ValueError(f"{path} has {len(limits.effort)} joints, the run {n}")
        if not value(params, "plant.urdf_effort_limits"):
            limits = limits.with_effort(np.full(n, np.inf))
            limits = JointLimits(limits.effort, limits.velocity, limits.lower, limits.upper,
                                 limits.source + " (effort not applied: plant.urdf_effort_limits false)")
    else:
        limits = JointLimits.none(n, f"arm {params.get('arm')}: the paper's model has none")
    own = np.asarray(value(params, "plant.effort_limit"), dtype=float)
    own = np.full(n, own[0]) if own.size == 1 else own
    if own.shape != (n,):
        raise ValueError(f"plant.effort_limit needs {n} values (one per joint), got {own.size}")
    if np.any(own > 0):
        effort = np.where(own > 0, own, limits.effort)
        source = "plant.effort_limit" if not limits.any else f"{limits.source}, plant.effort_limit where > 0"
        limits = JointLimits(effort, limits.velocity, limits.lower, limits.upper, source)
    return limits


def effort_limits(params: dict, n: int) -> np.ndarray:
    """The effort limits the plant applies (N m, inf: none)."""
    return scenario_limits(params, n).effort


def run_limit_report(params: dict, joint_names, t, q, q_dot, effort) -> dict:
    """:func:`vsc_ros.core.limits.limit_report` of a run of ``params`` (a simulation, or a bag's ``run_info``);
    limits that cannot be known here (the URDF not on this machine) are said so, not guessed."""
    from vsc_ros.core.limits import limit_report

    n = len(joint_names)
    try:
        limits = scenario_limits(params, n)
    except (ValueError, TypeError, KeyError, OSError) as error:   # a bag's run_info naming a URDF not here
        limits = JointLimits.none(n, f"not known here: {error}")
    return limit_report(joint_names, t, q, q_dot, effort, limits)
