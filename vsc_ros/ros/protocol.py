"""The lines a node process writes on stdout for the process that started it (``vsc-ros run``, the bench).

One definition of each marker, written here and parsed here, so the writer (a node) and the reader (the
bring-up, :mod:`vsc_ros.orchestration.bringup`; the ping-pong bench) cannot drift apart. Every line is
``<MARK> <fields...>``, space separated, flushed at once:

* ``VSC_ROS_REPORT <json>``: the node's shutdown report (published / received counts, timing);
* ``VSC_ROS_ACTIVE <monotonic s>``: the node's first output (times a restart);
* ``VSC_ROS_PROGRESS <simulated s> <total s>``: the loop driver's progress;
* ``VSC_ROS_LOOP <start|end> <process CPU s> <monotonic s>``: the loop driver's start and end;
* ``VSC_ROS_ROLE <active|passive> <term> <monotonic s>``: a controller of a hot-standby pair changed its role.
* ``VSC_ROS_FAILSAFE <zero|hold|brake> <simulated s> <monotonic s>``: the plant entered its command-timeout
  action (once per outage).

Plain text rather than a ROS topic: the reader must get it from a node that is shutting down or has just
died, and from processes of another domain. Where the lines go is the starter's choice, :data:`VARIABLE` in the
node's environment: ``stdout`` (``vsc-ros run`` and the benches, which read them there); a file path (appended:
``ros2 launch`` of a recorded run puts them in ``<bag_dir>/log/protocol.txt``); unset or empty (a person at
``ros2 run``): none, and the shutdown report as one human line on stdout instead (:func:`human_report`).
"""
from __future__ import annotations

import json
import os
import time

REPORT = "VSC_ROS_REPORT"
ACTIVE = "VSC_ROS_ACTIVE"
PROGRESS = "VSC_ROS_PROGRESS"
LOOP = "VSC_ROS_LOOP"
ROLE = "VSC_ROS_ROLE"
FAILSAFE = "VSC_ROS_FAILSAFE"
#: the environment variable that says where the lines go: ``stdout``, a file path, or nowhere (unset / empty)
VARIABLE = "VSC_ROS_PROTOCOL"
STDOUT = "stdout"


def destination() -> str:
    return os.environ.get(VARIABLE, "").strip()


def _emit(mark: str, *fields) -> None:
    line = " ".join([mark, *map(str, fields)])
    where = destination()
    if where == STDOUT:
        print(line, flush=True)
    elif where:
        try:
            with open(where, "a") as file:   # one write per line: the nodes of a launch share the file
                file.write(line + "\n")
        except OSError:
            pass   # a protocol file that cannot be written costs the starter its figures, not the node its run


def write_report(record: dict) -> None:
    _emit(REPORT, json.dumps(record))
    if destination() != STDOUT:
        print(human_report(record), flush=True)


def human_report(record: dict) -> str:
    """A shutdown report as one line for a person: ``plant_sim: done; 500 periods, fresh commands 100.00 %;
    published joint_states 500, clock 50``."""
    parts = [f"{record['status']}"] if record.get("status") else []
    timing = record.get("timing") or {}
    if timing.get("steps") is not None:
        fresh = timing.get("fresh_command_ratio")
        parts.append(f"{timing['steps']} periods" + (f", fresh commands {fresh:.2%}" if fresh is not None else ""))
    for key in ("published", "received"):
        counts = {name: count for name, count in (record.get(key) or {}).items() if count}
        if counts:
            parts.append(f"{key} " + ", ".join(f"{name.lstrip('/')} {count}" for name, count in counts.items()))
    rejected = sum((record.get("rejected") or {}).values()) if isinstance(record.get("rejected"), dict) else 0
    if rejected:
        parts.append(f"rejected {rejected}")
    return f"{record.get('node', '?')}: " + "; ".join(parts)


def write_active() -> None:
    """Called by a node at its first output: lets the bring-up time a restart."""
    _emit(ACTIVE, f"{time.monotonic():.6f}")


def write_progress(simulated_s: float, total_s: float) -> None:
    _emit(PROGRESS, f"{simulated_s:.3f}", f"{total_s:.3f}")


def write_loop(event: str, cpu_s: float, monotonic_s: float) -> None:
    _emit(LOOP, event, f"{cpu_s:.6f}", f"{monotonic_s:.6f}")


def write_failsafe(action: str, simulated_s: float) -> None:
    _emit(FAILSAFE, action, f"{simulated_s:.3f}", f"{time.monotonic():.6f}")


def write_role(role: str, term: int) -> None:
    _emit(ROLE, role, term, f"{time.monotonic():.6f}")


def roles(text: str) -> list[tuple[str, int, float]]:
    """(active | passive, term, monotonic s) of every role line of ``text``, in order."""
    return [(role, int(term), float(at)) for role, term, at in fields(text, ROLE)]


def fields(text: str, mark: str) -> list[list[str]]:
    """The fields of every ``mark`` line of ``text``, in order."""
    prefix = mark + " "
    return [line[len(prefix):].split() for line in text.splitlines() if line.startswith(prefix)]


def reports(text: str) -> list[dict]:
    """Every shutdown report in ``text`` (a node's stdout)."""
    prefix = REPORT + " "
    return [json.loads(line[len(prefix):]) for line in text.splitlines() if line.startswith(prefix)]
