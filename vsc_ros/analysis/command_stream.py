"""The command stream of a recorded realtime run: which periods had a fresh command, who sent it, the gaps.

From the bag alone (:func:`vsc_ros.bag.reader.open_bag`): the plant puts into each state the effort it applied
over the period before, so the period that starts at state ``s`` had a *fresh* command exactly when a command
stamped ``s`` is in the bag and the next state's applied effort equals it (the plant applies a fresh command as
it came; a held, braked or zeroed period applies something else, except that a late zero command to a braked
or zeroed period cannot be told from a fresh one: ``zero_fresh`` counts those periods). Periods the plant's loop skipped
(no state: an overrun) had none. Over a run the periods without a fresh command are therefore the plant's deadline
misses plus its skipped periods (``test/test_bench_faults.py`` holds the two to each other). A hot standby's commands
carry ``<node>#<term>`` (:mod:`vsc_ros.core.redundancy`); the stream's senders and terms come with them.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from vsc_ros.core.redundancy import parse_tag
from vsc_ros.ros import interface as T


@dataclass
class CommandStream:
    period_ns: int
    first_stamp_ns: int
    fresh: np.ndarray                 # (P,) bool per period of the run, from its first state on
    senders: dict[int, str] = field(default_factory=dict)   # term -> sender (tagged commands only)
    commands: int = 0
    duplicate_stamps: int = 0         # stamps with more than one command (a superseded one among them)
    #: periods called fresh whose command and applied effort are both zero: a zero command that came late to
    #: a braked (or zeroed) period looks the same, so these may be misses the plant counted
    zero_fresh: int = 0

    def t_s(self, period_index: int) -> float:
        return period_index * self.period_ns / 1e9

    @property
    def without_fresh(self) -> int:
        return int(np.count_nonzero(~self.fresh))

    def streaks(self) -> list[tuple[int, int]]:
        """(first period index, length) of every run of periods without a fresh command."""
        missing = np.concatenate([[False], ~self.fresh, [False]])
        edges = np.flatnonzero(np.diff(missing.astype(np.int8)))
        return [(int(a), int(b - a)) for a, b in zip(edges[0::2], edges[1::2])]

    def outage(self, t_from_s: float, t_to_s: float) -> tuple[int, int]:
        """The longest run without a fresh command that overlaps [t_from_s, t_to_s] (s since the first state),
        as (first period index, length); (index of t_from_s, 0) when every period there had one."""
        lo, hi = int(t_from_s * 1e9 // self.period_ns), int(t_to_s * 1e9 // self.period_ns)
        best = (max(0, lo), 0)
        for start, length in self.streaks():
            if start <= hi and start + length > lo and length > best[1]:
                best = (start, length)
        return best


def read_command_stream(bag_path, command_topic: str = T.EFFORT_COMMAND) -> CommandStream:
    """The :class:`CommandStream` of a recorded run (states, commands and the last applied effort)."""
    from vsc_ros.bag.reader import open_bag

    bag = open_bag(bag_path)
    states: dict[int, np.ndarray] = {}
    applied_last: dict[int, np.ndarray] = {}
    commands: dict[int, list[np.ndarray]] = {}
    senders: dict[int, str] = {}
    count = zero_both = 0
    wanted = ["/" + T.JOINT_STATES, "/" + command_topic, "/" + T.APPLIED_EFFORT]
    info = json.loads([m for _, _, m in bag.messages(["/" + T.RUN_INFO])][-1].data)
    period_ns = int(round(float(info["control_period"]) * 1e9))
    steps = int(round(float(info["duration"]) * 1e9 / period_ns))
    for topic, _, msg in bag.messages(wanted):
        stamp = T.stamp_to_ns(msg.header.stamp)
        effort = np.asarray(msg.effort, dtype=float)
        if topic == wanted[0]:
            states[stamp] = effort
        elif topic == wanted[1]:
            count += 1
            commands.setdefault(stamp, []).append(effort)
            tag = parse_tag(msg.header.frame_id)
            if tag is not None:
                senders.setdefault(tag[1], tag[0])
        else:
            applied_last[stamp] = effort
    stamps = sorted(states)
    first, last = stamps[0], stamps[-1]
    # every period of the run: those after the last state went by skipped (a stalled plant at the end)
    fresh = np.zeros(max(steps, (last - first) // period_ns + 1), dtype=bool)
    for index, stamp in enumerate(stamps):
        applied = states[stamps[index + 1]] if index + 1 < len(stamps) else applied_last.get(stamp)
        if applied is None:
            continue
        if any(np.array_equal(command, applied) for command in commands.get(stamp, ())):
            fresh[(stamp - first) // period_ns] = True
            zero_both += not np.any(applied)
    return CommandStream(period_ns, first, fresh, senders, count,
                         sum(len(c) > 1 for c in commands.values()), zero_both)
