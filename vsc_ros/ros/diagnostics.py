"""What a node tells about itself: /diagnostics at 1 Hz, step-duration statistics, the shutdown report,
throttled logging, and the check that no other graph shares the run's domain.
"""
from __future__ import annotations

import json
import math
import time
from collections import Counter

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from vsc_ros.core.statistics import summary
from vsc_ros.ros import protocol
from vsc_ros.ros.rclpy_compat import LoopLogger
from vsc_ros.ros.runtime import create_timer, steady_clock

#: a repeated log line (same place in the code) at most once per this many seconds (wall time); the
#: events themselves are counted in the node's diagnostics
LOG_THROTTLE_S = 1.0


class RejectCounter:
    """Counts rejected messages by reason and logs them throttled (at most once a second per reason)."""

    def __init__(self, node: Node, period_s: float = 1.0):
        self.node = node
        self.log = LoopLogger(node.get_logger())   # rejects come while the loop runs
        self.counts: Counter = Counter()
        self._last_log: dict[str, float] = {}
        self._period = period_s

    def reject(self, topic: str, reason: str) -> None:
        key = f"{topic}: {reason.split(':')[0]}"
        self.counts[key] += 1
        now = time.monotonic()
        if now - self._last_log.get(key, -math.inf) >= self._period:
            self._last_log[key] = now
            self.log.warning(f"rejected message on {topic}: {reason} "
                             f"({self.counts[key]} so far)")

    @property
    def total(self) -> int:
        return sum(self.counts.values())


class ExclusiveGraph:
    """Ends the node when another graph shares its ROS domain: a topic with more publishers than one run
    has (``limits``: topic -> publishers of one run). Two runs on one domain mix their messages (a
    plant taking another run's commands of the same stamp) into results that look plausible."""

    def __init__(self, node: Node, limits: dict[str, int], period_s: float = 1.0):
        self.node = node
        self.limits = {node.resolve_topic_name(topic): allowed for topic, allowed in limits.items()}
        self.period_s = period_s
        self._next = 0.0

    def check(self, force: bool = False) -> None:
        """SystemExit naming the foreign publishers; at most once per ``period_s`` unless ``force``."""
        now = time.monotonic()
        if not force and now < self._next:
            return
        self._next = now + self.period_s
        for topic, allowed in self.limits.items():
            if self.node.count_publishers(topic) > allowed:
                # rmw names a node it has not yet matched to its endpoints _NODE_NAME_UNKNOWN_
                names = sorted(info.node_name.replace("_NODE_NAME_UNKNOWN_", "a node not yet identified")
                               for info in self.node.get_publishers_info_by_topic(topic))
                raise SystemExit(
                    f"{self.node.get_name()}: another ROS graph shares domain {self.node.context.get_domain_id()}: "
                    f"{len(names)} publishers of {topic} ({', '.join(names)}) where one run has {allowed}; "
                    f"their messages would mix with this run's: give each run its own ROS_DOMAIN_ID")


class DurationStats:
    """Per-step durations (microseconds) in an ``array('d')`` (appending is cheap, no list of floats):
    statistics over the last ``window`` for diagnostics, or over everything kept for the shutdown report.
    A 1 Hz diagnostics call over 100,000 values took milliseconds inside the control loop; over the last
    2,000 it takes tens of microseconds. At most ``keep`` values are kept (then the older half goes), so a
    run of hours holds about 1 MB per statistic, and its report covers its last 60,000-120,000 samples
    (measured: keeping all of a 10-minute run grew the controller by 9.6 MB, two statistics of 600,000)."""

    WINDOW = 2000

    def __init__(self, keep: int = 120_000):
        from array import array

        # numpy imports a module on the first percentile (18 ms, measured): at start-up, not in the loop
        summary(np.zeros(2))
        self._values = array("d")
        self.keep = keep
        self.count = 0

    @property
    def values(self) -> np.ndarray:
        return np.frombuffer(self._values, dtype=float) if len(self._values) else np.empty(0)

    def add(self, value_us: float) -> None:
        self.count += 1
        self._values.append(value_us)
        if len(self._values) > self.keep:   # a long run: keep the newest half
            del self._values[: self.keep // 2]

    def summary(self, window: int | None = WINDOW) -> dict:
        """mean, p50, p99, max over the last ``window`` values (``None``: all of them)."""
        data = self.values if window is None else self.values[-window:]
        return summary(data, (50, 99), mean=True, suffix="_us") if data.size else {}


#: REP-107 levels as ``diagnostic_msgs/DiagnosticStatus`` holds them: one byte (rclpy's ``level`` is ``bytes``; an
#: int put there is serialised as whatever byte its C conversion makes of it, which monitors show as '@' or '<')
LEVELS = {"OK": DiagnosticStatus.OK, "WARN": DiagnosticStatus.WARN, "ERROR": DiagnosticStatus.ERROR,
          "STALE": DiagnosticStatus.STALE}
LEVEL_NAMES = {value: name for name, value in LEVELS.items()}


def as_level(level) -> bytes:
    """A REP-107 level as its byte: ``DiagnosticStatus.OK`` ... (bytes), 0-3 (int) or 'OK' ... (str)."""
    if isinstance(level, str):
        level = LEVELS.get(level.upper())
    elif isinstance(level, int) and not isinstance(level, bool) and 0 <= level <= 3:
        level = bytes([level])
    if level not in LEVEL_NAMES:
        raise ValueError(f"not a diagnostics level (OK, WARN, ERROR, STALE): {level!r}")
    return level


def hardware_id_of(node: Node) -> str:
    """The status's ``hardware_id``: the arm the node serves (its ``arm`` parameter), else its scenario."""
    for name in ("arm", "scenario"):
        if node.has_parameter(name):
            value = node.get_parameter(name).value
            if isinstance(value, str) and value:
                return value
    return "vsc_ros"


class DiagnosticsPublisher:
    """Publishes one DiagnosticStatus for the node on /diagnostics at 1 Hz (wall time), per REP-107: ``name``
    the node's fully qualified name, ``hardware_id`` the arm (:func:`hardware_id_of`), ``level`` one byte
    (:func:`as_level`). ``collect`` returns (level, message, dict of key -> value); a status names what is
    wrong *now* (WARN/ERROR/STALE), the values hold the run's counts so far."""

    def __init__(self, node: Node, collect, period_s: float = 1.0, hardware_id: str | None = None):
        self.node = node
        self.collect = collect
        self.hardware_id = hardware_id or hardware_id_of(node)
        self.publisher = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.published = 0
        self._seen: dict[str, float] = {}
        # the first conversion of a DiagnosticArray loads its type support (about 9 ms, measured): do it
        # now, not one second into the run
        from rclpy.serialization import serialize_message

        serialize_message(DiagnosticArray(status=[DiagnosticStatus(values=[KeyValue(key="k", value="v")])]))
        self.timer = create_timer(node, period_s, self.publish, clock=steady_clock())

    def new_since_last(self, key: str, count: float) -> float:
        """How much a running count grew since the previous status (a status reports what happens now)."""
        seen = self._seen.get(key, 0)
        grown = count - seen if count >= seen else count   # counts reset (a new run): all of it is new
        self._seen[key] = count
        return grown

    def publish(self) -> None:
        level, message, values = self.collect()
        status = DiagnosticStatus(level=as_level(level), name=f"{self.node.get_fully_qualified_name()}",
                                  message=message, hardware_id=self.hardware_id)
        status.values = [KeyValue(key=str(k), value=_format_value(v)) for k, v in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.node.get_clock().now().to_msg()
        self.publisher.publish(array)
        self.published += 1


def _format_value(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, dict):
        return json.dumps(value)
    return str(value)


def report_counts(node_name: str, published: dict, received: dict | None = None, extra: dict | None = None):
    """The shutdown report: one JSON line on stdout that ``vsc-ros run`` collects."""
    record = {"node": node_name, "published": published, "received": received or {}}
    if extra:
        record.update(extra)
    protocol.write_report(record)
