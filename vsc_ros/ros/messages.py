"""Messages in and out of the nodes: checks that turn a message's fields into numpy arrays (or say what
is wrong), stamps, joint order, and the counter of rejected messages.
"""
from __future__ import annotations

import math
import time
from collections import Counter

import numpy as np
from rclpy.node import Node


def ns_to_stamp(ns: int, stamp) -> None:
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)


def joint_order(model, names) -> np.ndarray | None:
    """Indices that put a message's joints in ``model``'s order; ``None`` when they already are.

    ValueError (from :meth:`ArmModel.joint_index`) names unknown, missing or duplicate joints.
    """
    names = list(names)
    return None if names == list(model.joint_names) else model.joint_index(names)


def finite_vector(values, expected: int, what: str) -> np.ndarray:
    """``values`` as a float array of length ``expected``; ValueError naming what is wrong.

    On the per-sample path: for a handful of joints, ``math.isfinite`` over the message's own sequence
    costs a fraction of numpy's reductions.
    """
    if len(values) != expected:
        raise ValueError(f"{what} has {len(values)} values, expected {expected}")
    try:
        finite = all(map(math.isfinite, values))
    except TypeError:
        raise ValueError(f"{what} is not a list of numbers: {list(values)!r}") from None
    if not finite:
        raise ValueError(f"{what} contains NaN or Inf: {list(values)}")
    return np.array(values, dtype=float)


def finite_matrix(rows, expected: int, what: str) -> np.ndarray:
    """A sequence of ``expected``-long rows (e.g. a trajectory's points) as a (len, expected) float array."""
    lengths = {len(row) for row in rows}
    if lengths != {expected}:
        bad = next(i for i, row in enumerate(rows) if len(row) != expected)
        raise ValueError(f"{what} of point {bad} has {len(rows[bad])} values, expected {expected}")
    array = np.array(rows, dtype=float).reshape(len(rows), expected)
    if not np.isfinite(array).all():
        bad = int(np.nonzero(~np.isfinite(array).all(axis=1))[0][0])
        raise ValueError(f"{what} of point {bad} contain NaN or Inf: {array[bad].tolist()}")
    return array


class RejectCounter:
    """Counts rejected messages by reason and logs them throttled (at most once a second per reason)."""

    def __init__(self, node: Node, period_s: float = 1.0):
        self.node = node
        self.counts: Counter = Counter()
        self._last_log: dict[str, float] = {}
        self._period = period_s

    def reject(self, topic: str, reason: str) -> None:
        key = f"{topic}: {reason.split(':')[0]}"
        self.counts[key] += 1
        now = time.monotonic()
        if now - self._last_log.get(key, -math.inf) >= self._period:
            self._last_log[key] = now
            self.node.get_logger().warning(f"rejected message on {topic}: {reason} "
                                           f"({self.counts[key]} so far)")

    @property
    def total(self) -> int:
        return sum(self.counts.values())
