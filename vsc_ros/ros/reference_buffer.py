"""The reference a controller holds, built from the chunks it receives (no rclpy: bytes in, samples out).

The reference is not on the loop: it arrives in chunks of points (``reference``, transient local), each
queued as its CDR bytes on arrival (:meth:`ReferenceBuffer.queue`) and taken in later, off the
state-to-command path (:meth:`ReferenceBuffer.take`: decoded by :func:`~vsc_ros.ros.messages.decode_joint_trajectory`,
checked by :func:`~vsc_ros.ros.messages.trajectory_from_message`, spliced). The chunks make one
:class:`vsc_ros.core.reference.SampledTrajectory` (a newer chunk replaces it from its own first point on; points
before the last state answered are dropped), sampled at each state's stamp: the point itself at a control
sample, interpolated between points. A state it does not cover is counted by why (:attr:`uncovered`).
A chunk that is not a valid trajectory is rejected (``reject(text)``) and never reaches the law; each new time
origin (the chunks' ``header.stamp``) is announced (``announce(origin_ns)``: the controller's ``~/ready``).
"""
from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from vsc_ros.core.reference import SampledTrajectory
from vsc_ros.ros.interface import stamp_to_ns
from vsc_ros.ros.messages import decode_joint_trajectory, trajectory_from_message


class ReferenceBuffer:
    """Queued chunks (bytes) and the trajectory spliced from those taken in, for the joints ``joint_names``."""

    def __init__(self, joint_names: Sequence[str], reject: Callable[[str], None],
                 announce: Callable[[int], None] = lambda origin_ns: None):
        self.joint_names = tuple(joint_names)
        self.reject, self.announce = reject, announce
        self.trajectory: SampledTrajectory | None = None
        self.uncovered = {"before_start": 0, "after_end": 0, "none_yet": 0}   # states the reference missed
        self.origin: int | None = None   # the time origin of the chunks taken in (ns), as last announced
        self._chunks: list[bytes] = []

    @property
    def pending(self) -> bool:
        """Chunks queued and not taken in yet."""
        return bool(self._chunks)

    def queue(self, data: bytes) -> None:
        """A chunk's CDR bytes, as received: only queued (taken in by :meth:`take`)."""
        self._chunks.append(data)

    def take(self, answered_ns: int = -1) -> None:
        """Take in the chunks queued since the last call, in the order they came; points before
        ``answered_ns`` (the last state answered; -1: none yet) are dropped."""
        while self._chunks:
            try:
                msg = decode_joint_trajectory(self._chunks.pop(0))
            except ValueError as error:
                self.reject(str(error))
                continue
            self.take_message(msg, answered_ns)

    def take_for(self, stamp: int, answered_ns: int = -1) -> None:
        """Take in the queued chunks now if the held trajectory does not cover ``stamp``: they may."""
        if self._chunks and (self.trajectory is None or not self.trajectory.covers(stamp)):
            self.take(answered_ns)

    def take_message(self, msg, answered_ns: int = -1) -> None:
        """A chunk of reference points (a JointTrajectory-shaped message): checked, then it replaces the held
        trajectory from its first point."""
        try:
            chunk = trajectory_from_message(msg, self.joint_names)
            trajectory = chunk if self.trajectory is None else self.trajectory.spliced(chunk)
        except ValueError as error:
            self.reject(str(error))
            return
        if answered_ns >= 0:
            trajectory = trajectory.dropped_before(answered_ns)
        self.trajectory = trajectory
        origin = stamp_to_ns(msg.header.stamp)
        if origin != self.origin:
            self.origin = origin
            self.announce(origin)

    def sample(self, stamp: int):
        """The held trajectory at ``stamp`` (q_d, q_d_dot, q_d_ddot), or None (not covered, or none held);
        nothing counted."""
        return None if self.trajectory is None else self.trajectory.sample(stamp)

    def reference_for(self, stamp: int, answered_ns: int = -1):
        """(the reference at ``stamp``, None) after taking in what may cover it; (None, why) when the held
        trajectory misses it, counted in :attr:`uncovered` by why."""
        self.take_for(stamp, answered_ns)
        if self.trajectory is None:
            self.uncovered["none_yet"] += 1
            return None, "no reference received yet"
        reference = self.trajectory.sample(stamp)
        if reference is None:
            before = stamp < self.trajectory.start_ns
            self.uncovered["before_start" if before else "after_end"] += 1
            return None, f"the reference covers {self.span()} s"
        return reference, None

    def held_at_end(self, stamp: int):
        """The reference held at the held trajectory's end nearest ``stamp``: its position at rest."""
        index = 0 if stamp < self.trajectory.start_ns else len(self.trajectory) - 1
        position = self.trajectory.point(index)[0]
        n = len(self.joint_names)
        return position, np.zeros(n), np.zeros(n)

    def span(self) -> str | None:
        """``start-end`` (s) of the held trajectory (None: none held)."""
        if self.trajectory is None:
            return None
        return f"{self.trajectory.start_ns / 1e9:.3f}-{self.trajectory.end_ns / 1e9:.3f}"
