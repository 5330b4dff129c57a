"""The command stream of a recorded realtime run: which periods had a fresh command, who sent it, the gaps.

From the bag alone: the verdict per period is :func:`vsc_ros.analysis.fresh_periods.fresh_periods`'s (the one
rule ``vsc-ros run`` and ``vsc-ros analyze`` count by too): the plant puts into each state the effort it applied
over the period before, so the period that starts at state ``s`` had a *fresh* command when a command stamped
``s`` is in the bag and the next state's applied effort equals it (clipped to the effort limits as the plant
clips; where a held, braked or zeroed period would have applied the same, the recorder's receive order decides,
and a late zero command to a braked or zeroed period that the recorder heard in time still counts: ``zero_fresh``
counts the fresh periods at zero). Periods the plant's loop skipped (no state: an overrun) had none. Over a run
the periods without a fresh command are therefore the plant's deadline misses plus its skipped periods
(``test/test_bench_faults.py`` holds the two to each other). A hot standby's commands carry ``<node>#<term>``
(:mod:`vsc_ros.core.redundancy`); the stream's senders and terms come with them.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vsc_ros.analysis.fresh_periods import fresh_periods
from vsc_ros.analysis.recorded import (AnalysisError, joint_names_of, pick_topic, read_messages, required_topics,
                                       run_params)
from vsc_ros.core.redundancy import parse_tag
from vsc_ros.ros import interface as T


@dataclass
class CommandStream:
    period_ns: int
    first_stamp_ns: int               # t_0: period 0's start (the run's first state)
    fresh: np.ndarray                 # (P,) bool per period of the run
    senders: dict[int, str] = field(default_factory=dict)   # term -> sender (tagged commands only)
    commands: int = 0
    duplicate_stamps: int = 0         # stamps with more than one command (a superseded one among them)
    #: fresh periods whose command and applied effort are both zero: a zero command that came late to a braked
    #: (or zeroed) period looks the same, so these may be misses the plant counted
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
    """The :class:`CommandStream` of a recorded run (states, commands and the last applied effort);
    :class:`vsc_ros.analysis.recorded.AnalysisError` for a bag without the run's ``run_info`` t_0."""
    from vsc_ros.bag.reader import open_bag

    bag = open_bag(bag_path)
    warnings: list[str] = []
    roles = required_topics(bag, warnings)
    roles[T.EFFORT_COMMAND] = pick_topic(bag.topics, command_topic, warnings)
    roles[T.DIAGNOSTICS] = roles["signals"] = None   # the stream needs states, commands and applied efforts only
    params = run_params(bag, roles[T.RUN_INFO], warnings)
    recorded = read_messages(bag, roles, warnings, reference=False)
    verdict = fresh_periods(recorded, params, joint_names_of(recorded.states[min(recorded.states)]))
    if verdict is None:
        raise AnalysisError(f"{bag.path}: run_info has no control_period, duration and start_time_ns")
    senders: dict[int, str] = {}
    for commands in recorded.commands.values():
        for command, _ in commands:
            tag = parse_tag(command.header.frame_id)
            if tag is not None:
                senders.setdefault(tag[1], tag[0])
    return CommandStream(verdict.period_ns, verdict.start_ns, verdict.fresh, senders,
                         sum(len(c) for c in recorded.commands.values()),
                         sum(len(c) > 1 for c in recorded.commands.values()), verdict.zero_fresh)
