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

Plain text on stdout rather than a ROS topic: the reader must get it from a node that is shutting down
or has just died, and from processes of another domain.
"""
from __future__ import annotations

import json
import time

REPORT = "VSC_ROS_REPORT"
ACTIVE = "VSC_ROS_ACTIVE"
PROGRESS = "VSC_ROS_PROGRESS"
LOOP = "VSC_ROS_LOOP"
ROLE = "VSC_ROS_ROLE"
FAILSAFE = "VSC_ROS_FAILSAFE"


def _emit(mark: str, *fields) -> None:
    print(" ".join([mark, *map(str, fields)]), flush=True)


def write_report(record: dict) -> None:
    _emit(REPORT, json.dumps(record))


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
