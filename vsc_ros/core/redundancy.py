"""Hot standby (issue 21): which of two controller processes commands the arm, and what the plant applies.

Two controllers of the same kind run on the same state and reference. Both run the law on every state, so
both hold current memory (velocity difference, sliding surface, integral); only the *active* one publishes.
Every command of such a pair names its sender and its *term* (:func:`command_tag`, ``<node>#<term>``: the
stamped command's ``header.frame_id``), so a takeover is visible in the command stream (and in a bag).

The rules (:class:`ControllerRole`, one per controller; :class:`CommandArbiter`, the plant's side):

1. **Start.** The primary (``redundancy: primary``) starts active in term 1 if its first state is one of the
   run's first ``JOIN_LISTEN_PERIODS`` periods (``t_0`` from ``run_info``; a restarted one comes back seconds
   later). Every other controller starts passive: the standby, and any controller that starts mid-run.
2. **Takeover.** A passive controller takes over when a state arrives ``takeover_periods`` (N) periods or
   more after the oldest state it received for which it has seen no command (for that state or a later
   one), and at least N states have come since that one with no command for any: it answers that state at
   once, in the next term above the highest it has seen (the primary's terms are odd, the standby's even, so
   no two controllers ever share one). Both counts matter: the stamps, because a dead controller answers no
   state however slowly they come; the states received, because after a plant loop that skipped periods or
   stalled (no states at all) the first state's stamp is far ahead of the last one while the active
   controller had no more states to answer than we had (with the stamps alone such a stall was a takeover).
   A
   controller that has not seen any command yet waits ``JOIN_LISTEN_PERIODS`` first (at the run's start
   the primary's first answer may be slow; a restarted one may discover the active one's commands a few
   ms after the state), and so does one that started mid-run even once it has seen commands (a restarted
   controller's command input may match only after its first states, and its cold law steps the effort), and
   up to
   ``DISCOVERY_WAIT_PERIODS`` while another publisher of the command topic is known (its commands come once
   discovery has matched it to us: seconds on a loaded machine). Where the
   node tells when each state arrived (its own monotonic clock), the N periods must also have passed on that
   clock since the oldest unanswered state arrived: a controller that wakes from a stop is handed the states
   it missed as a burst (the reliable input's repairs), ahead of the commands sent for them; counted by stamp
   alone, such a burst reads as dozens of periods without a command after 2 ms: a takeover from a stale view.
   (The incidents behind each clause: docs/measurements/README.md, "Incidents behind the code".)
2a. **A gone or stopped process.** Where the node can ask the kernel about the commanding controller's process
   (``peer_state``: :class:`vsc_ros.runtime.liveness.ProcessLiveness`, a lock it holds while it lives and its
   ``/proc`` stat; same host only), a passive controller that has seen that controller's commands asks on every
   state (a probe costs about 7 us) and takes over at the first state that finds the commander's process gone
   or stopped: no N periods, no listening, no hysteresis, and no unanswered state needed first. A controller
   SIGKILLed before a state came is thus replaced on that very state, one killed while it computed on the next:
   0 or 1 periods without a command, where waiting for an unanswered state first cost 1-5 (the kernel says the
   process is gone from the queued SIGKILL on). A stopped one
   (SIGSTOP, a tracer's stop) answers nothing until continued, then sees the newer term and yields (rule 3);
   its late commands are never applied (rule 4). A merely slow one runs and holds its lock: rule 2 decides, as
   for a controller of another host.
3. **Yield.** An active controller that sees a command of a higher term (or of its own term from a node whose
   name sorts first) becomes passive; a restarted primary therefore becomes the new standby. A controller
   that yielded takes over again only after ``RETAKE_PERIODS`` periods without a command (hysteresis: on a
   loaded machine both controllers are late by N periods now and then, and without it the pair swapped
   roles up to 200 times in an 8 s run with no fault, every swap an effort step).
4. **The plant applies the newest term only** (:class:`CommandArbiter`): a command of a lower term (a
   controller that woke from a stall and has not yet seen the takeover) is counted and never applied, so
   two controllers can never both drive the arm. Each change of term is logged as a takeover: when, from
   and to whom, the periods without a command and without a fresh one, the effort step, and the largest
   period-to-period change of the applied effort in the ``HISTORY_S`` before.

N (``takeover_periods``, default :data:`DEFAULT_TAKEOVER_PERIODS`): a controller that is alive but late by N
periods is, for the arm, no different from a dead one, and the other (warm) controller taking over then costs
nothing the late one would not have cost; so a "false" takeover is a swap between two equivalent controllers,
and N can be small. It must exceed the usual state-to-command time (about 0.5 ms here, so N >= 2), and
N + 1 (the first command of the new term may itself be a period late) must stay within the issue's 5
periods without a fresh command: N = 3.

ROS-free: stamps are integer nanoseconds, efforts numpy arrays.
"""
from __future__ import annotations

from collections import deque
from collections.abc import Callable

import numpy as np

TAG_SEPARATOR = "#"
#: the default N of rule 2 (see the module docstring)
DEFAULT_TAKEOVER_PERIODS = 3
#: a controller that starts mid-run listens this many periods before it may take over (rule 2)
JOIN_LISTEN_PERIODS = 100
#: ... and at most this long while another command publisher is known but none of its commands came yet
DISCOVERY_WAIT_PERIODS = 2000
#: after yielding, a controller waits this many periods without a command before it takes over again (rule 3);
#: below the plant's brake_timeout_periods (50), so the arm is taken over before it brakes
RETAKE_PERIODS = 25
#: the window before a takeover whose largest period-to-period effort change the takeover's step is set against
HISTORY_S = 0.1
#: takeovers kept in full per run (later ones are counted only)
MAX_LOGGED_TAKEOVERS = 200
REDUNDANCY = ("none", "primary", "standby")
#: what the kernel says of a peer controller's process (rule 2a; vsc_ros.runtime.liveness): it runs, it is stopped
#: (SIGSTOP or a tracer: it answers nothing until continued), it has ended or begun to
ALIVE, STOPPED, GONE = "alive", "stopped", "gone"


def command_tag(node: str, term: int) -> str:
    """``<node>#<term>``: who sent a command, in which term."""
    return f"{node}{TAG_SEPARATOR}{term}"


def parse_tag(tag: str) -> tuple[str, int] | None:
    """(sender, term) of a command tag; ``None`` for an untagged command (a controller without a standby)."""
    if not tag:
        return None
    sender, separator, term = tag.rpartition(TAG_SEPARATOR)
    if not separator or not term.isdigit():
        return None
    return sender, int(term)


def _outranks(term: int, sender: str, other_term: int, other_sender: str) -> bool:
    """Whether (term, sender) wins over (other_term, other_sender): the higher term, then the name sorting first."""
    return term > other_term or (term == other_term and sender < other_sender)


class ControllerRole:
    """One controller's role in a hot-standby pair (rules 1-3 of the module docstring)."""

    def __init__(self, node: str, redundancy: str, takeover_periods: int, period_ns: int,
                 peer_state: Callable[[str], str | None] | None = None):
        """``peer_state(name)``: what the kernel says of the named controller's process: :data:`ALIVE`,
        :data:`STOPPED`, :data:`GONE`, or None (unknown); rule 2a. Without it only the missing commands tell
        (rule 2)."""
        if redundancy not in ("primary", "standby"):
            raise ValueError(f"redundancy must be 'primary' or 'standby' for a role, got {redundancy!r}")
        if takeover_periods < 1:
            raise ValueError(f"takeover_periods must be >= 1, got {takeover_periods}")
        self.node = node
        self.redundancy = redundancy
        self.takeover_periods = takeover_periods   # rule 2's N: as a count of states, and as time below
        self.takeover_ns = takeover_periods * period_ns
        self.parity = 1 if redundancy == "primary" else 0   # of its terms: no two controllers share one
        self.period_ns = period_ns
        self.peer_state = peer_state
        self.start_ns: int | None = None    # t_0 of the run (run_info), once known
        self.active = False
        self.term = 0                        # of this controller's commands while active
        self.seen = (0, "")                  # the highest (term, sender) seen from another controller
        self.last_command_ns: int | None = None   # newest stamp another controller commanded
        self.first_state_ns: int | None = None
        self.listen_until_ns: int | None = None
        self.joined_mid_run = False          # its first state came after the run's first JOIN_LISTEN_PERIODS
        self.yielded = False                 # superseded once: takes over again only after RETAKE_PERIODS
        self._unanswered: deque[int] = deque()   # received state stamps with no command seen for them (or later)
        self._arrived: deque[int | None] = deque()   # when each of them arrived (the node's monotonic ns), if told
        self.events: list[dict] = []         # role changes: {"stamp_ns", "active", "term", "why"}

    @property
    def tag(self) -> str:
        return command_tag(self.node, self.term)

    def _change(self, stamp_ns: int, active: bool, why: str) -> None:
        self.active = active
        self.events.append({"stamp_ns": stamp_ns, "active": active, "term": self.term, "why": why})

    @property
    def listening(self) -> bool:
        """Passive, and no command of another controller seen yet."""
        return not self.active and self.last_command_ns is None

    def on_state(self, stamp_ns: int, other_publishers: bool = False, arrived_ns: int | None = None) -> bool:
        """A state arrived: whether this controller publishes its answer to it. ``other_publishers``: another
        publisher of the command topic is known (asked only while :attr:`listening`). ``arrived_ns``: when it
        arrived, on the node's monotonic clock (rule 2's wait on that clock; None: by stamp alone)."""
        if self.first_state_ns is None:
            self.first_state_ns = stamp_ns
            at_start = (self.start_ns is not None
                        and stamp_ns - self.start_ns < JOIN_LISTEN_PERIODS * self.period_ns)
            self.listen_until_ns = stamp_ns + JOIN_LISTEN_PERIODS * self.period_ns
            if self.redundancy == "primary" and at_start:
                self.term = self._next_term()
                self._change(stamp_ns, True, "primary, at the run's start")
                return True
            self.joined_mid_run = not at_start
            self._change(stamp_ns, False, "standby" if at_start else "started mid-run: standby")
        if self.active:
            return True
        self._remember(stamp_ns, arrived_ns)
        commander = self.seen[1]
        if self.peer_state is not None and commander:
            state = self.peer_state(commander)
            if state in (GONE, STOPPED):   # rule 2a
                return self._take_over(stamp_ns, f"{commander}'s process is {state}, no command for")
        threshold = max(self.takeover_ns, RETAKE_PERIODS * self.period_ns) if self.yielded else self.takeover_ns
        if stamp_ns - self._unanswered[0] < threshold or len(self._unanswered) <= self.takeover_periods:
            return False   # rule 2: N periods by stamp, and N states since the oldest unanswered one
        first_arrived = self._arrived[0]
        if arrived_ns is not None and first_arrived is not None and arrived_ns - first_arrived < threshold:
            return False   # ... and N periods on our own clock: not a burst of missed states handed over at once
        if stamp_ns < self.listen_until_ns and (self.last_command_ns is None or self.joined_mid_run):
            return False   # no command seen yet, or started mid-run: listen first
        if self.last_command_ns is None and other_publishers and \
                stamp_ns < self.first_state_ns + DISCOVERY_WAIT_PERIODS * self.period_ns:
            return False   # another command publisher is known: its commands come once it is matched
        return self._take_over(stamp_ns, "no command for")

    def observe(self, stamp_ns: int, arrived_ns: int | None = None) -> None:
        """A state that arrived behind a newer one (the node caught up on it, answering only the newer): it
        counts as received and unanswered for rule 2, and decides nothing."""
        if not self.active and self.first_state_ns is not None:
            self._remember(stamp_ns, arrived_ns)

    def _remember(self, stamp_ns: int, arrived_ns: int | None) -> None:
        self._unanswered.append(stamp_ns)
        self._arrived.append(arrived_ns)

    def _forget_unanswered(self) -> None:
        self._unanswered.clear()
        self._arrived.clear()

    def _take_over(self, stamp_ns: int, why: str) -> bool:
        """Active from this state on, in the next term; ``why`` ends with the missing periods' count."""
        missing = (stamp_ns - self._unanswered[0]) // self.period_ns
        self.term = self._next_term()
        self._forget_unanswered()
        self._change(stamp_ns, True, f"{why} {missing} periods")
        return True

    def _next_term(self) -> int:
        term = self.seen[0] + 1
        return term if term % 2 == self.parity else term + 1

    def on_command(self, stamp_ns: int, sender: str, term: int) -> bool:
        """A command on the command topic (its stamp and tag); True if this controller yielded because of it."""
        if sender == self.node:
            return False   # our own, heard back
        if _outranks(term, sender, *self.seen):
            self.seen = (term, sender)
        if self.last_command_ns is None or stamp_ns > self.last_command_ns:
            self.last_command_ns = stamp_ns
        unanswered = self._unanswered
        while unanswered and unanswered[0] <= stamp_ns:
            unanswered.popleft()
            self._arrived.popleft()
        if self.active and _outranks(term, sender, self.term, self.node):
            self._forget_unanswered()
            self.yielded = True
            self._change(stamp_ns, False, f"{sender} commands in term {term}")
            return True
        return False


class CommandArbiter:
    """The plant's side of a hot-standby pair: applies the newest term only and logs each takeover.

    :meth:`admit` is called for every stamped command (its tag); :meth:`on_fresh` at every tick that applies
    a fresh command, with the periods since the previous fresh one, so a takeover's record is completed by
    the first fresh command of the new term. ``history`` holds the efforts applied over the last
    ``HISTORY_S`` (the plant appends each period's).
    """

    def __init__(self, period_ns: int, start_ns: int = 0):
        self.period_ns = period_ns
        self.start_ns = start_ns
        self.current: tuple[int, str] | None = None   # (term, sender) applied
        self.first: tuple[int, str] | None = None     # the first (term, sender) applied
        self.last_stamp_ns: int | None = None          # newest stamp admitted in the current term
        self.superseded = 0                            # commands of an older term, not applied
        self.takeovers: list[dict] = []
        self.takeover_count = 0
        self._open: dict | None = None                 # a takeover waiting for its first fresh command
        self.history: deque = deque(maxlen=max(2, int(round(HISTORY_S * 1e9 / period_ns)) + 1))

    def admit(self, stamp_ns: int, tag: str) -> tuple[bool, bool]:
        """(apply it, it opened a new term) for a command stamped ``stamp_ns`` with ``tag``."""
        parsed = parse_tag(tag)
        if parsed is None:
            return True, False
        sender, term = parsed
        if self.current is None:
            self.current, self.last_stamp_ns = (term, sender), stamp_ns
            self.first = (term, sender)
            return True, False
        current_term, current_sender = self.current
        if (term, sender) == self.current:
            if stamp_ns > self.last_stamp_ns:
                self.last_stamp_ns = stamp_ns
            return True, False
        if not _outranks(term, sender, current_term, current_sender):
            self.superseded += 1
            return False, False
        self.takeover_count += 1
        record = {"t_s": round((stamp_ns - self.start_ns) / 1e9, 6), "from": current_sender, "to": sender,
                  "term": term, "last_command_t_s": round((self.last_stamp_ns - self.start_ns) / 1e9, 6),
                  "periods_without_command": max(0, (stamp_ns - self.last_stamp_ns) // self.period_ns - 1)}
        if len(self.takeovers) < MAX_LOGGED_TAKEOVERS:
            self.takeovers.append(record)
            self._open = record
        self.current, self.last_stamp_ns = (term, sender), stamp_ns
        return True, True

    @property
    def awaiting_fresh(self) -> bool:
        """A takeover is waiting for the first fresh command of its term."""
        return self._open is not None

    def on_fresh(self, missed_in_a_row: int, applied_now: np.ndarray, applied_before: np.ndarray,
                 stamp_ns: int | None = None) -> None:
        """A tick applied a fresh command (``applied_now``, after limits; for the period of the state stamped
        ``stamp_ns``) after ``missed_in_a_row`` periods without one; ``applied_before`` is what the period
        before had. Completes an open takeover."""
        record = self._open
        if record is None:
            return
        self._open = None
        record["periods_without_fresh_command"] = int(missed_in_a_row)
        if stamp_ns is not None:
            record["fresh_t_s"] = round((stamp_ns - self.start_ns) / 1e9, 6)
        record["effort_step_nm"] = np.abs(applied_now - applied_before).tolist()
        history = np.asarray(self.history)
        steps = (np.max(np.abs(np.diff(history, axis=0)), axis=0) if len(history) > 1
                 else np.zeros_like(applied_now))
        record["largest_step_before_nm"] = steps.tolist()
        record["step_within_history"] = bool(np.all(np.abs(applied_now - applied_before) <= steps))

    def report(self) -> dict:
        return {"takeovers": self.takeovers, "takeover_count": self.takeover_count,
                "superseded_commands": self.superseded,
                "first_term": None if self.first is None else self.first[0],
                "term": None if self.current is None else self.current[0],
                "commanding": None if self.current is None else self.current[1]}
