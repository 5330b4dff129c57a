"""Every error of a scenario in one refusal: the range errors of its values and the length errors of its
per-joint arrays, each naming its full parameter name (``sliding_mode.c``, not ``c`` or ``table: c``).

A user with a six-joint arm should not fix a file one error at a time: :func:`joint_array_errors` lists every
array that acts on the run and has neither one value nor one per joint; :func:`refusal` makes of all the errors
found one line, ``ur5.yaml: 3 errors: sliding_mode.c needs 6 values (one per joint) or one, got 2; ...`` (a
single error is its message alone).
"""
from __future__ import annotations

import numpy as np

from vsc_ros.scenarios.schema import PARAMETERS, inert_reason, value

__all__ = ["NOT_PER_JOINT", "joint_array_errors", "joint_count", "refusal"]

#: number arrays that are not one value per joint (a point, a body's moments, one per locked joint)
NOT_PER_JOINT = ("plant.payload_position", "plant.payload_inertia", "urdf.locked_positions")


def joint_array_errors(params: dict, n: int) -> list[str]:
    """One message per per-joint array acting on a run of ``params`` whose length is neither 1 nor ``n``."""
    errors = []
    for name, spec in PARAMETERS.items():
        if spec.kind != "double_array" or name in NOT_PER_JOINT or inert_reason(name, params) is not None:
            continue
        if name not in params and spec.default is None:
            continue   # absent and required: the builder names it (the scenario lacks it)
        size = np.asarray(value(params, name), dtype=float).size
        if size not in (1, n):
            errors.append(f"{name} needs {n} values (one per joint) or one, got {size}")
    return errors


def joint_count(params: dict) -> int:
    """The joints of the scenario's arm (its model built as the factories build it; ValueError if it cannot be)."""
    from vsc_ros.core.models import make_arm

    arm = params["arm"]
    options = {} if arm != "urdf" else {"path": value(params, "urdf_file"),
                                        "locked_joints": value(params, "urdf.locked_joints"),
                                        "locked_positions": value(params, "urdf.locked_positions")}
    return make_arm(arm, **options).n_joints


def refusal(where: str, errors: list[str]) -> str:
    """All ``errors`` as one line (one error: its message alone)."""
    if len(errors) == 1:
        return errors[0]
    return f"{where}: {len(errors)} errors: " + "; ".join(errors)
