"""What every ``vsc-ros`` command shares: the user-error type, warnings, the metrics table, output files.

Imported by every command group module (:mod:`vsc_ros.cli.simulate`, ``run``, ``bench``, ``analysis``,
``studies``) and by :mod:`vsc_ros.cli.main`; it imports none of them. Output files are checked before
the work that fills them starts, and written through a temporary file renamed into place, so a
failure never leaves a half-written file (:mod:`vsc_ros.core.output_files`: only a regular file or a new
one is replaced, never a device, a FIFO, a directory or a symlink).
"""
from __future__ import annotations

import argparse

import os
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path


class CliError(Exception):
    """An error the user can fix; printed as one line, exit status 2."""


#: the help of every ``--domain-id`` option
DOMAIN_HELP = ("0-232, reserved for the run (default: an exported ROS_DOMAIN_ID, else a free one; "
               "refused while another run holds it)")


def degraded_status(command: str, health, allowed: bool) -> int:
    """Exit status of a run or bag that got to its end: 0, or :data:`vsc_ros.ros.health.DEGRADED_EXIT` with
    one line on stderr naming why it was degraded (as a warning only, status 0, with ``--allow-degraded``)."""
    from vsc_ros.ros.health import DEGRADED_EXIT, degraded_line

    line = degraded_line(f"vsc-ros {command}", health)
    if line is None:
        return 0
    if allowed:
        print(f"vsc-ros {command}: warning: {line.split(': ', 1)[1].split(' (exit status')[0]} (allowed)",
              file=sys.stderr, flush=True)
        return 0
    print(line, file=sys.stderr, flush=True)
    return DEGRADED_EXIT


def warner(command: str):
    """A ``warn(text)`` callback that prints ``vsc-ros COMMAND: warning: text`` on stderr."""
    def warn(text: str) -> None:
        print(f"vsc-ros {command}: warning: {text}", file=sys.stderr, flush=True)
    return warn


def format_summary(title: str, joints: list[dict]) -> str:
    """The per-joint metrics table of ``simulate``, ``run`` and ``analyze``; ``-`` for a metric that
    does not exist (no boundary layer to reach, a joint that never settled)."""
    def cell(value, fmt):
        return "-" if value is None else format(value, fmt)

    lines = [title, f"{'joint':<14}{'reach s':>9}{'settle s':>10}{'final |e| rad':>15}{'rms e rad':>11}"
             f"{'peak |tau|':>12}{'tau TV':>11}"]
    for row in joints:
        lines.append(f"{row['name']:<14}{cell(row['reaching_time_s'], '.3f'):>9}"
                     f"{cell(row['settling_time_s'], '.3f'):>10}{row['final_abs_error_rad']:>15.2e}"
                     f"{row['rms_error_rad']:>11.2e}{row['peak_abs_effort']:>12.2f}"
                     f"{row['effort_total_variation']:>11.1f}")
    return "\n".join(lines)


def check_output_file(path: str, option: str) -> Path:
    """``path`` if a file can be written there (a regular file or a new one:
    :func:`vsc_ros.core.output_files.check_output_file`), else :class:`CliError` saying why."""
    from vsc_ros.core.output_files import OutputError, check_output_file as check

    try:
        return check(path, option)
    except OutputError as error:
        raise CliError(str(error)) from None


def check_output_dir(path: Path, option: str) -> Path:
    """``path`` if it is an empty directory (not a symlink to one) or can be created (its first existing
    ancestor is a directory this process can write: probed by making and removing a directory there), else
    :class:`CliError`."""
    from vsc_ros.core.output_files import OutputError, check_output_directory

    target = Path(path)
    try:
        check_output_directory(target, option)
    except OutputError as error:
        raise CliError(str(error)) from None
    ancestor = target if target.exists() else target.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise CliError(f"{option} {path}: {ancestor} is not a directory")
    try:
        os.rmdir(tempfile.mkdtemp(dir=ancestor, prefix=".probe-"))
    except OSError as error:
        raise CliError(f"{option} {path}: cannot create it in {ancestor} ({error.strerror or error})") from None
    return target


@contextmanager
def atomic_output(path: Path, mode: str = "w", option: str = "", **open_args):
    """An open temporary file next to ``path``, renamed to ``path`` when the block succeeds (removed when
    it fails): readers never see a half-written file, and nothing but a regular file is replaced
    (:func:`vsc_ros.core.output_files.output_file`; anything else: :class:`CliError`)."""
    from vsc_ros.core.output_files import OutputError, output_file

    try:
        with output_file(path, mode, option, **open_args) as handle:
            yield handle
    except OutputError as error:
        raise CliError(str(error)) from None


def write_or_print(text: str, out: Path | None, shown: str, what: str = "tables") -> None:
    """``text`` (one final newline) into ``out`` (:func:`atomic_output`) with a line saying so, or to stdout."""
    if out is None:
        print(text)
        return
    with atomic_output(out, "w", "--out") as handle:
        handle.write(text if text.endswith("\n") else text + "\n")
    print(f"{what} written to {shown}")


def periods_text(timing: dict) -> str:
    """``fresh commands 97.12 % (stale 2.50 %, skipped 0.38 %, 12 overruns)``:
    :func:`vsc_ros.ros.health.period_counts`."""
    if "fresh_periods" not in timing:
        return f"deadline misses {timing.get('deadline_miss_ratio', 0):.2%}"
    text = (f"fresh commands {timing['fresh_command_ratio']:.2%} (stale {timing['deadline_miss_ratio']:.2%}, "
            f"skipped {timing['skipped_ratio']:.2%}")
    return text + (f", {timing['overruns']} overruns)" if "overruns" in timing else ")")


def add_scheduling_options(parser) -> None:
    """``--realtime-priority ROLE=P``, ``--cpu-affinity ROLE=CPU``, ``--lock-memory`` (``vsc-ros run``, ``bench
    ros``)."""
    parser.add_argument("--realtime-priority", action="append", default=[], metavar="ROLE=P",
                        help="realtime: SCHED_FIFO priority 1-99 of the plant's or the controller's loop threads "
                             "(their thread_priority; ROLE plant or controller; default plant=60, controller=50; "
                             "0: normal scheduling, e.g. plant=0)")
    parser.add_argument("--cpu-affinity", action="append", default=[], metavar="ROLE=CPU",
                        help="realtime: pin the plant's or the controller's loop thread to one CPU (-1: any)")
    parser.add_argument("--lock-memory", action=argparse.BooleanOptionalAction, default=None,
                        help="realtime: mlockall in the plant and the controller (default: on; --no-lock-memory: off)")
    parser.add_argument("--cpu-dma-latency", type=int, default=None, metavar="US",
                        help="realtime: the idle CPUs' longest wake-up (us) the plant and the controller hold while "
                             "they run (default 0: idle CPUs poll; -1: the machine's own)")


def scheduling_from_args(args, mode: str | None = None) -> dict | None:
    """The ``scheduling`` of :func:`vsc_ros.orchestration.plan.node_parameters` the options ask for (None: the
    defaults); CliError naming a malformed one, a priority outside 0-99, a CPU this process may not run on, or
    any of them with ``mode`` lockstep (they act in realtime only: lockstep waits for every command)."""
    from vsc_ros.orchestration.plan import DEFAULT_SCHEDULING
    from vsc_ros.runtime.scheduling import check_cpu_affinity

    latency = getattr(args, "cpu_dma_latency", None)
    if not (args.realtime_priority or args.cpu_affinity or args.lock_memory is not None or latency is not None):
        return None
    if mode == "lockstep":
        given = next((flag for flag, value in (("--realtime-priority", args.realtime_priority),
                                               ("--cpu-affinity", args.cpu_affinity),
                                               ("--lock-memory", args.lock_memory),
                                               ("--cpu-dma-latency", latency is not None)) if value), None)
        if given is None:   # --no-lock-memory alone: nothing to turn off in lockstep
            return None
        raise CliError(f"{given} acts in realtime runs only (--mode realtime): lockstep waits for every command, "
                       f"there is no deadline to schedule for")
    scheduling = {role: dict(values) for role, values in DEFAULT_SCHEDULING.items()}
    # --realtime-priority sets the nodes' thread_priority (ros2_control's name for it)
    for option, flag, key in ((args.realtime_priority, "--realtime-priority", "thread_priority"),
                              (args.cpu_affinity, "--cpu-affinity", "cpu_affinity")):
        for item in option:
            role, _, value = item.partition("=")
            if role not in ("plant", "controller") or not value.lstrip("-").isdigit():
                raise CliError(f"{flag} {item!r}: give ROLE=INTEGER, ROLE plant or controller")
            number = int(value)
            if key == "thread_priority" and not 0 <= number <= 99:
                raise CliError(f"{flag} {item!r}: a SCHED_FIFO priority is 1-99 (0: normal scheduling)")
            if key == "cpu_affinity":
                try:
                    check_cpu_affinity(number)
                except ValueError as error:
                    raise CliError(f"{flag} {item!r}: {error}") from None
            scheduling.setdefault(role, {})[key] = number
    if args.lock_memory is not None:
        for role in ("plant", "controller"):
            scheduling.setdefault(role, {})["lock_memory"] = args.lock_memory
    if latency is not None:
        if latency < -1:
            raise CliError(f"--cpu-dma-latency {latency}: give -1 (the machine's own) or microseconds >= 0")
        for role in ("plant", "controller"):
            scheduling.setdefault(role, {})["cpu_dma_latency"] = latency
    return scheduling
