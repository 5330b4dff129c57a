#!/usr/bin/env python3
"""Stop ``vsc-ros run`` by signal, over and over, in every mode and layout, and say how each stop went.

For each combination of mode (lockstep, realtime), layout (separate, --compose, --manager) and signal (SIGINT,
SIGTERM), ``--repeat`` times: start ``vsc-ros run tvsc_two_link`` (recording, into a temporary directory), wait
until its loop runs (the driver's ``VSC_ROS_LOOP start`` line in the run's node logs), wait ``--after`` s more,
send the signal to ``vsc-ros`` and time until it exits. Each stop is good when it exits 130 within ``--limit`` s,
its bag is closed (``vsc_ros.bag.reader.open_bag``) and none of its processes is left (those it had when the
signal went). Optionally beside ``--busy K`` busy loops (``python -c 'while True: pass'``), started here and ended
here by pid. Prints one line per stop, then the count, the exit statuses, the slowest stop and the bags closed;
exits 0 when every stop was good, 1 otherwise.

Layout ``launch``: ``ros2 launch vsc_ros tvsc_two_link.launch.py`` of a colcon install (``--install``, its
``local_setup.sh`` sourced; ``ros2`` from ``PATH``), the signal sent to its whole process group as a terminal's
Ctrl-C is (each node gets it, and launch's own SIGINT after; a SIGTERM sent to launch alone ended launch at once
and left its nodes running). The loop is taken as running at the controller's first command
(``VSC_ROS_ACTIVE`` in the bag's ``log/protocol.txt``); the stop lasts until the last of the processes has ended.
Good: launch exits 0 (SIGINT) or by the SIGTERM, within the limit, the bag closed, nothing left, and no node's
teardown dump in the output (``runtime.bounded_teardown``: a node whose rclpy teardown hangs prints every thread's
stack after 3 s).

    PYTHONPATH=. python scripts/stop_stress.py --repeat 2 --busy 2
    PYTHONPATH=. python scripts/stop_stress.py --layouts launch --install ~/ws/install --repeat 25 --busy 2
"""
from __future__ import annotations

import argparse
import collections
import itertools
import os
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

LAYOUTS = {"separate": [], "compose": ["--compose"], "manager": ["--manager"], "launch": None}
#: what faulthandler prints first when a node's teardown outlives its bound (runtime.bounded_teardown)
TEARDOWN_DUMP = "Timeout ("
MODES = ("lockstep", "realtime")
SIGNALS = ("SIGINT", "SIGTERM")


def _loop_started(log: Path) -> bool:
    return log.is_dir() and any("VSC_ROS_LOOP start" in p.read_text(errors="replace") for p in log.glob("*.out"))


def one_stop(mode: str, layout: str, signame: str, after: float, duration: float, work: Path,
             start_timeout: float = 120.0, install: Path | None = None) -> dict:
    """One run stopped by ``signame`` ``after`` s into its loop: exit status, stop time, bag closed, leftovers."""
    from vsc_ros.bag.reader import BagError, open_bag

    bag = work / f"{mode}-{layout}-{signame}-{time.monotonic_ns()}"
    output = work / f"{bag.name}.out"
    launched = layout == "launch"
    if launched:
        command = ["bash", "-c", f"source {shlex.quote(str(install / 'local_setup.sh'))} && exec ros2 launch vsc_ros "
                   f"tvsc_two_link.launch.py mode:={mode} duration:={duration} bag_dir:={shlex.quote(str(bag))}"]
    else:
        command = [sys.executable, "-m", "vsc_ros", "run", "tvsc_two_link", "--mode", mode, *LAYOUTS[layout],
                   "--duration", str(duration), "--out", str(bag), "--no-figures", "--json"]
    # a default SIGINT for the run even when this script was started with it ignored (nohup, a CI runner); launch
    # in a session of its own: its process group is what a terminal's Ctrl-C reaches
    with open(output, "w") as out:
        run = subprocess.Popen(command, stdout=out if launched else subprocess.DEVNULL,
                               stderr=subprocess.STDOUT if launched else subprocess.PIPE, text=True,
                               start_new_session=launched,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))

    def started() -> bool:
        if not launched:
            return _loop_started(bag / "log")
        protocol = bag / "log" / "protocol.txt"   # the controller's first command: the loop runs
        return protocol.is_file() and "VSC_ROS_ACTIVE" in protocol.read_text(errors="replace")

    deadline = time.monotonic() + start_timeout
    while not started() and run.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    if run.poll() is not None or not started():
        _end(run, launched)
        _, err = run.communicate()
        err = output.read_text(errors="replace") if launched else err
        return {"mode": mode, "layout": layout, "signal": signame, "status": run.returncode, "stop_s": None,
                "closed": False, "left": [], "note": f"did not start: {err.strip()[-200:]}"}
    time.sleep(after)
    processes = psutil.Process(run.pid).children(recursive=True)
    began = time.monotonic()
    if launched:   # every process of the group, as a terminal's Ctrl-C (or kill -TERM -PGID)
        os.killpg(run.pid, getattr(signal, signame))
    else:
        run.send_signal(getattr(signal, signame))
    try:
        _, err = run.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        _end(run, launched)
        _, err = run.communicate()
    if launched:   # the stop is over when the last node has ended too
        err = output.read_text(errors="replace")
        psutil.wait_procs(processes, timeout=max(0.0, 60 - (time.monotonic() - began)))
    took = time.monotonic() - began
    _, alive = psutil.wait_procs(processes, timeout=1.0)
    left = [p.pid for p in alive]
    for process in alive:   # ours (children of the run we started): end them, by pid
        try:
            process.kill()
        except psutil.Error:
            pass
    try:
        closed = open_bag(bag).closed
    except (BagError, OSError) as error:
        closed, err = False, f"{err} bag: {error}"
    # launch: 0 on SIGINT; on SIGTERM the Jazzy launch here ends at once (-15, nothing logged; sent to it alone, its
    # nodes ran on), so its status is -15 and the nodes end by their own SIGTERM
    expected = (0 if signame == "SIGINT" else -signal.SIGTERM) if launched else 130
    note = "" if run.returncode == expected else err.strip()[-200:]
    # a node's teardown dump: in launch's output, or in the node's .err under the run's log/ (vsc-ros run)
    outputs = [output] if launched else sorted((bag / "log").glob("*.err"))
    dumped = [path for path in outputs if TEARDOWN_DUMP in path.read_text(errors="replace")]
    if dumped:
        kept = [Path(tempfile.gettempdir()) / f"stop_stress-dump-{bag.name}-{path.name}" for path in dumped]
        for path, copy in zip(dumped, kept):
            shutil.copy(path, copy)
        note = "a node's teardown dump (its stacks: " + ", ".join(map(str, kept)) + ")"
    return {"mode": mode, "layout": layout, "signal": signame, "status": run.returncode, "stop_s": took,
            "closed": closed, "left": left, "note": note, "good_status": expected}


def _end(run: subprocess.Popen, launched: bool) -> None:
    """SIGKILL the run (with launch, its whole process group: ours, started in its own session)."""
    try:
        os.killpg(run.pid, signal.SIGKILL) if launched else run.kill()
    except ProcessLookupError:
        pass


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=2, help="stops per combination (default 2)")
    parser.add_argument("--busy", type=int, default=0, help="busy loops to run beside the runs (default 0)")
    parser.add_argument("--after", type=float, default=2.5, help="s into the loop before the signal (2.5)")
    parser.add_argument("--duration", type=float, default=60.0, help="the run's duration, s (60)")
    parser.add_argument("--limit", type=float, default=3.0, help="a good stop ends within this, s (3)")
    parser.add_argument("--modes", default=",".join(MODES))
    parser.add_argument("--layouts", default=",".join(LAYOUTS))
    parser.add_argument("--signals", default=",".join(SIGNALS))
    parser.add_argument("--install", type=Path, help="layout launch: the colcon install base holding vsc_ros")
    args = parser.parse_args(argv)
    modes, layouts, signames = (args.modes.split(","), args.layouts.split(","), args.signals.split(","))
    for given, allowed, what in ((modes, MODES, "mode"), (layouts, tuple(LAYOUTS), "layout"),
                                 (signames, SIGNALS, "signal")):
        unknown = [g for g in given if g not in allowed]
        if unknown:
            parser.error(f"unknown {what} {unknown[0]!r} (one of {', '.join(allowed)})")
    if args.repeat < 1 or args.busy < 0:
        parser.error("--repeat must be >= 1 and --busy >= 0")
    if "launch" in layouts and not (args.install and (args.install / "local_setup.sh").is_file()
                                    and shutil.which("ros2")):
        parser.error("layout launch needs --install DIR (a colcon install with local_setup.sh) and ros2 on PATH")
    work = Path(tempfile.mkdtemp(prefix="vsc_ros-stop-stress-"))
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.busy)]
    results = []
    try:
        for mode, layout, signame in itertools.product(modes, layouts, signames):
            for _ in range(args.repeat):
                result = one_stop(mode, layout, signame, args.after, args.duration, work, install=args.install)
                results.append(result)
                stop = "-" if result["stop_s"] is None else f"{result['stop_s']:.2f} s"
                print(f"{mode:8} {layout:8} {signame:7} exit {result['status']!s:>4}  stop {stop:>7}  "
                      f"bag {'closed' if result['closed'] else 'NOT closed'}"
                      + (f"  left {result['left']}" if result["left"] else "")
                      + (f"  ({result['note']})" if result["note"] else ""), flush=True)
    finally:
        for process in busy:
            process.kill()
            process.wait()
        shutil.rmtree(work, ignore_errors=True)
    timed = [r for r in results if r["stop_s"] is not None]
    slowest = max(timed, key=lambda r: r["stop_s"], default=None)
    good = [r for r in timed if r["status"] == r["good_status"] and r["stop_s"] <= args.limit and r["closed"]
            and not r["left"] and not r["note"]]
    print(f"{len(results)} stops ({args.busy} busy loops beside, load average {os.getloadavg()[0]:.1f} at the end): "
          f"exit statuses {dict(collections.Counter(r['status'] for r in results))}; "
          f"{sum(r['closed'] for r in results)} bags closed; "
          + (f"slowest {slowest['stop_s']:.2f} s ({slowest['mode']} {slowest['layout']} {slowest['signal']}); "
             if slowest else "")
          + f"{len(good)} of {len(results)} good (exit 130; launch 0 or by the SIGTERM; within {args.limit:g} s, "
            "bag closed, nothing left, no teardown dump)")
    return 0 if len(good) == len(results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
