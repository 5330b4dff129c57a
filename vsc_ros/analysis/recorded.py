"""The messages of a recorded run read back from its bag, by role (:mod:`vsc_ros.ros.interface`'s topics).

:func:`read_messages` takes one pass over the bag (:func:`vsc_ros.bag.reader.open_bag`; mcap-ros2-support decodes
the CDR): states, applied efforts and signals by header stamp, every command of each stamp with its receive time,
the reference chunks in recorded order, the diagnostics' numbers. Topic names are matched with or without a
namespace: ``/joint_states`` and ``/robot1/joint_states`` both match ``joint_states`` (with several candidates the
one with the most messages is used and a warning says so). :mod:`vsc_ros.analysis.run_data` joins them into
arrays; :mod:`vsc_ros.analysis.fresh_periods` says which periods had a fresh command.
"""
from __future__ import annotations

import json
import math
from bisect import bisect_left
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vsc_ros.ros import interface as T
from vsc_ros.ros.messages import joint_order

REQUIRED = (T.JOINT_STATES, T.REFERENCE)


class AnalysisError(ValueError):
    """A bag (or run) that cannot be analysed; the message is one line saying why."""


def flatten_params(tree: Any) -> dict:
    """Nested dicts to dotted names; a ``{"/**": {"ros__parameters": ...}}`` wrapper is unwrapped."""
    from vsc_ros.scenarios.files import flatten

    if not isinstance(tree, dict):
        return {}
    if len(tree) == 1:
        (only,) = tree.values()
        if isinstance(only, dict) and "ros__parameters" in only:
            tree = only["ros__parameters"]
    return flatten(tree)


def match_topic(bag_topics: dict, relative: str) -> list[str]:
    rel = relative.strip("/")
    return [name for name in bag_topics
            if name.strip("/") == rel or name.endswith("/" + rel)]


def pick_topic(bag_topics: dict, relative: str, warnings: list[str]) -> str | None:
    cands = match_topic(bag_topics, relative)
    if not cands:
        return None
    if len(cands) > 1:
        cands.sort(key=lambda n: (-bag_topics[n].count, len(n)))
        warnings.append(f"several topics match {relative!r} ({', '.join(cands)}); using {cands[0]}")
    return cands[0]


def in_order(names, values, joint_names, what: str) -> np.ndarray:
    """``values`` (one per name) in ``joint_names`` order; without names, taken as already ordered."""
    values = np.asarray(values, dtype=float)
    names = list(names)
    if names:
        try:
            order = joint_order(joint_names, names)
        except ValueError as error:
            raise AnalysisError(f"{what}: {error} (joint_states' names)") from None
        if values.size != len(names):
            raise AnalysisError(f"{what}: {values.size} values for {len(names)} joints")
        return values if order is None else values[order]
    if values.size < len(joint_names):
        raise AnalysisError(f"{what}: {values.size} values for {len(joint_names)} joints")
    return values[:len(joint_names)]


def not_closed_warning(bag) -> str:
    why = []
    if not bag.metadata_closed:
        why.append("metadata.yaml says the recording was not closed")
    for f in bag.files:
        if not f.indexed:
            why.append(f"{f.path.name} has no summary/footer (read up to byte {f.readable_bytes}: "
                       f"{f.stop_reason or 'unknown'})")
    return ("bag was not closed (recorder stopped early?): " + "; ".join(why)
            + f"; analysing the {bag.message_count} readable messages")


def required_topics(bag, warnings: list[str]) -> dict[str, str | None]:
    """Role (relative topic name) -> the bag's topic; AnalysisError when a required one is missing."""
    roles = {rel: pick_topic(bag.topics, rel, warnings) for rel in REQUIRED}
    missing = [rel for rel, name in roles.items() if name is None]
    if missing:
        raise AnalysisError(f"{bag.path}: bag lacks the topic(s) {', '.join(missing)} "
                            f"(has: {', '.join(sorted(bag.topics)) or 'none'})")
    for optional in (T.APPLIED_EFFORT, T.RUN_INFO, T.DIAGNOSTICS, T.EFFORT_COMMAND):
        roles[optional] = pick_topic(bag.topics, optional, warnings)
    return roles


def run_params(bag, run_info_topic: str | None, warnings: list[str]) -> dict:
    """The scenario parameters of the last ``run_info`` message (it says which controller ran)."""
    if run_info_topic is None:
        warnings.append("no run_info topic: scenario parameters unknown "
                        "(no boundary layer, no paper-specific figures)")
        return {}
    params: dict = {}
    for _topic, _lt, msg in bag.messages([run_info_topic]):
        try:
            doc = json.loads(msg.data)
        except (json.JSONDecodeError, TypeError) as exc:
            warnings.append(f"{run_info_topic}: not JSON ({exc}); parameters unknown")
            continue
        params = flatten_params(doc) if isinstance(doc, dict) else {}
    if not params:
        warnings.append(f"{run_info_topic} has no message: scenario parameters unknown")
    return params


def announced_start(msg) -> int | None:
    """The t_0 (``start_time_ns``) a ``run_info`` message announces, or None."""
    try:
        doc = json.loads(msg.data)
    except (json.JSONDecodeError, TypeError):
        return None
    start = flatten_params(doc).get("start_time_ns") if isinstance(doc, dict) else None
    return start if isinstance(start, int) else None


def check_one_run(bag, run_info_topic: str | None, starts: list[int], states: dict) -> None:
    """AnalysisError when the bag holds more than one realtime run: states stamped from two announced t_0.

    A t_0 that no state is stamped from (up to the next announced one) is not a run: the plant announces a
    later t_0 when a controller does not hold the reference by the first one
    (:meth:`vsc_ros.ros.plant_start.PlantStart.announce_t0`), so one run may announce several."""
    bounds = sorted(set(starts))
    stamps = sorted(states)
    ran = []
    for start, end in zip(bounds, bounds[1:] + [None]):
        first = bisect_left(stamps, start)   # the first state stamped at or after this t_0
        if first < len(stamps) and (end is None or stamps[first] < end):
            ran.append(start)
    if len(ran) > 1:
        raise AnalysisError(f"{bag.path}: holds {len(ran)} runs ({run_info_topic} with t_0 = "
                            f"{', '.join(str(s) for s in ran)} ns, states stamped from each): "
                            f"analyse a bag of one run")


def signals_topic(bag, controller, warnings: list[str]) -> str | None:
    """The controller's ``signals`` topic; if its node is unknown or renamed, any ``*/signals`` topic."""
    expected = T.signals_topic(T.CONTROLLER_NODES[controller]) if controller in T.CONTROLLER_NODES else None
    topic = pick_topic(bag.topics, expected, warnings) if expected else None
    if topic is None:
        cands = sorted((n for n in bag.topics if n.endswith("/signals")), key=lambda n: -bag.topics[n].count)
        if cands:
            topic = cands[0]
            if expected:
                warnings.append(f"no {expected} topic; using {topic}")
    if topic is None:
        warnings.append("no controller signals topic: no sliding variables, no reaching time")
    return topic


@dataclass
class Recorded:
    """The messages of one run, by role: stamp (ns) -> message, the reference chunks in recorded order."""

    states: dict[int, Any] = field(default_factory=dict)
    applied: dict[int, Any] = field(default_factory=dict)
    signals: dict[int, Any] = field(default_factory=dict)
    references: list = field(default_factory=list)
    #: effort_command by stamp: every command of the stamp, in recorded order, with the recorder's receive time
    commands: dict[int, list[tuple[Any, int]]] = field(default_factory=dict)
    state_log_ns: dict[int, int] = field(default_factory=dict)   # state stamp -> the recorder's receive time
    diagnostics: dict[str, dict[str, dict[str, float]]] = field(default_factory=dict)
    uncovered: int = 0   # states the spliced reference does not cover
    #: /diagnostics: every status's level counted per node, and the non-OK ones (log time, status)
    levels: dict[str, dict[str, int]] = field(default_factory=dict)
    problems: list = field(default_factory=list)


#: joint_states stamps that go back by more than this (in recorded order) are a second run in the bag (a lifecycle
#: restart from t = 0); one publisher's samples arrive in order, so a reordering this large is no accident
STAMPS_BACK_NS = 1_000_000_000


def read_messages(bag, roles: dict, warnings: list[str], reference: bool = True) -> Recorded:
    """One pass over the bag; stamped messages by stamp (the last of duplicates, with a warning); without
    ``reference`` the reference chunks are not read (nor required)."""
    recorded = Recorded()
    by_stamp = {roles[T.JOINT_STATES]: recorded.states, roles[T.APPLIED_EFFORT]: recorded.applied,
                roles["signals"]: recorded.signals}
    by_stamp.pop(None, None)
    diag_topic = roles[T.DIAGNOSTICS]
    duplicates: dict[str, int] = {}
    newest_state = -STAMPS_BACK_NS
    command_topic = roles.get(T.EFFORT_COMMAND)
    info_topic = roles.get(T.RUN_INFO)
    starts: list[int] = []   # every t_0 announced in run_info, in recorded order
    wanted = (list(by_stamp) + ([roles[T.REFERENCE]] if reference else []) + ([diag_topic] if diag_topic else [])
              + ([command_topic] if command_topic else []) + ([info_topic] if info_topic else []))
    for topic, log_time, msg in bag.messages(wanted):
        if topic == info_topic:
            start = announced_start(msg)
            if start is not None:
                starts.append(start)
        elif topic == command_topic:
            # every command of a stamp: the answer, a re-send, the controller's stale-state effort, or the other
            # controller of a hot-standby pair's answer
            recorded.commands.setdefault(T.stamp_to_ns(msg.header.stamp), []).append((msg, log_time))
        elif topic == diag_topic:
            collect_diagnostics(msg, recorded.diagnostics)
            collect_levels(msg, log_time, recorded)
        elif reference and topic == roles[T.REFERENCE]:
            recorded.references.append(msg)
        elif topic in by_stamp:
            target = by_stamp[topic]
            stamp = T.stamp_to_ns(msg.header.stamp)
            if target is recorded.states:
                recorded.state_log_ns[stamp] = log_time
                if stamp < newest_state - STAMPS_BACK_NS:
                    raise AnalysisError(f"{bag.path}: holds more than one run ({topic} stamps go back from "
                                        f"{newest_state / 1e9:.3f} s to {stamp / 1e9:.3f} s): analyse a bag of one run")
                newest_state = max(newest_state, stamp)
            if stamp in target:
                duplicates[topic] = duplicates.get(topic, 0) + 1
            target[stamp] = msg
    for topic, count in duplicates.items():
        warnings.append(f"{topic}: {count} duplicate stamp(s); the last message of each was used")
    if not recorded.states:
        raise AnalysisError(f"{bag.path}: no samples on {roles[T.JOINT_STATES]}")
    check_one_run(bag, info_topic, starts, recorded.states)
    if reference and not recorded.references:
        raise AnalysisError(f"{bag.path}: no samples on {roles[T.REFERENCE]}")
    return recorded


def joint_names_of(first_state) -> tuple[str, ...]:
    """The joints of the run: the first state's names (``joint1`` ... when it has none)."""
    if len(first_state.name):
        return tuple(first_state.name)
    return tuple(f"joint{i + 1}" for i in range(len(first_state.position)))


def collect_diagnostics(msg, diag: dict) -> None:
    """Numeric key/values of a DiagnosticArray: status name -> key -> {last, min, max, count}."""
    for status in getattr(msg, "status", ()) or ():
        entry = diag.setdefault(str(status.name), {})
        for kv in status.values or ():
            for key, value in _numeric_items(str(kv.key), kv.value):
                stats = entry.get(key)
                if stats is None:
                    entry[key] = {"last": value, "min": value, "max": value, "count": 1}
                else:
                    stats["last"] = value
                    stats["min"] = min(stats["min"], value)
                    stats["max"] = max(stats["max"], value)
                    stats["count"] += 1


#: REP-107 levels (diagnostic_msgs/DiagnosticStatus: OK 0, WARN 1, ERROR 2, STALE 3)
LEVEL_NAMES = ("OK", "WARN", "ERROR", "STALE")


def level_name(level) -> str:
    """The name of a status's level as a reader gives it (rosbags: an int; mcap-ros2 or rclpy: one byte)."""
    if isinstance(level, (bytes, bytearray)) and len(level) == 1:
        level = level[0]
    if isinstance(level, int) and 0 <= level < len(LEVEL_NAMES):
        return LEVEL_NAMES[level]
    return f"invalid level {level!r}"


def collect_levels(msg, log_time: int, recorded: Recorded) -> None:
    for status in getattr(msg, "status", ()) or ():
        name, level = str(status.name), level_name(status.level)
        counts = recorded.levels.setdefault(name, {})
        counts[level] = counts.get(level, 0) + 1
        if level != "OK":
            recorded.problems.append((log_time, name, level, str(status.message), str(status.hardware_id)))


def status_problems(recorded: Recorded, t0_ns: int) -> list[dict]:
    """The non-OK statuses with the run's time: that of the newest state recorded by then (the arm's time when
    the status came; before the first state: the wall seconds before it, negative)."""
    if not recorded.problems:
        return []
    stamps = np.array(sorted(recorded.state_log_ns), dtype=np.int64)
    logs = np.maximum.accumulate(np.array([recorded.state_log_ns[s] for s in stamps], dtype=np.int64))
    rows = []
    for log_time, name, level, message, hardware_id in recorded.problems:
        i = int(np.searchsorted(logs, log_time, side="right")) - 1
        t = (stamps[i] - t0_ns) / 1e9 if i >= 0 else (log_time - logs[0]) / 1e9 + (stamps[0] - t0_ns) / 1e9
        rows.append({"node": name, "time_s": round(float(t), 3), "level": level, "message": message,
                     "hardware_id": hardware_id})
    return rows


def _numeric_items(key: str, text):
    """A number, or the numbers of a JSON object (``compute_time`` -> ``compute_time.p99_us``)."""
    try:
        value = float(text)
        if math.isfinite(value):
            yield key, value
        return
    except (TypeError, ValueError):
        pass
    if not isinstance(text, str) or not text.startswith("{"):
        return
    try:
        doc = json.loads(text)
    except json.JSONDecodeError:
        return
    from vsc_ros.scenarios.files import flatten

    for sub, value in (flatten(doc, key + ".") if isinstance(doc, dict) else {}).items():
        if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
            yield sub, float(value)
