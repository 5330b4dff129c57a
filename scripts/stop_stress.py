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

    PYTHONPATH=. python scripts/stop_stress.py --repeat 2 --busy 2
"""
from __future__ import annotations

import argparse
import collections
import itertools
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

LAYOUTS = {"separate": [], "compose": ["--compose"], "manager": ["--manager"]}
MODES = ("lockstep", "realtime")
SIGNALS = ("SIGINT", "SIGTERM")


def _loop_started(log: Path) -> bool:
    return log.is_dir() and any("VSC_ROS_LOOP start" in p.read_text(errors="replace") for p in log.glob("*.out"))


def one_stop(mode: str, layout: str, signame: str, after: float, duration: float, work: Path,
             start_timeout: float = 120.0) -> dict:
    """One run stopped by ``signame`` ``after`` s into its loop: exit status, stop time, bag closed, leftovers."""
    from vsc_ros.bag.reader import BagError, open_bag

    bag = work / f"{mode}-{layout}-{signame}-{time.monotonic_ns()}"
    command = [sys.executable, "-m", "vsc_ros", "run", "tvsc_two_link", "--mode", mode, *LAYOUTS[layout],
               "--duration", str(duration), "--out", str(bag), "--no-figures", "--json"]
    # a default SIGINT for the run even when this script was started with it ignored (nohup, a CI runner)
    run = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                           preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + start_timeout
    while not _loop_started(bag / "log") and run.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    if run.poll() is not None or not _loop_started(bag / "log"):
        run.kill()
        _, err = run.communicate()
        return {"mode": mode, "layout": layout, "signal": signame, "status": run.returncode, "stop_s": None,
                "closed": False, "left": [], "note": f"did not start: {err.strip()[-200:]}"}
    time.sleep(after)
    processes = psutil.Process(run.pid).children(recursive=True)
    began = time.monotonic()
    run.send_signal(getattr(signal, signame))
    try:
        _, err = run.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        run.kill()
        _, err = run.communicate()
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
    return {"mode": mode, "layout": layout, "signal": signame, "status": run.returncode, "stop_s": took,
            "closed": closed, "left": left, "note": "" if run.returncode == 130 else err.strip()[-200:]}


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
    args = parser.parse_args(argv)
    modes, layouts, signames = (args.modes.split(","), args.layouts.split(","), args.signals.split(","))
    for given, allowed, what in ((modes, MODES, "mode"), (layouts, tuple(LAYOUTS), "layout"),
                                 (signames, SIGNALS, "signal")):
        unknown = [g for g in given if g not in allowed]
        if unknown:
            parser.error(f"unknown {what} {unknown[0]!r} (one of {', '.join(allowed)})")
    if args.repeat < 1 or args.busy < 0:
        parser.error("--repeat must be >= 1 and --busy >= 0")
    work = Path(tempfile.mkdtemp(prefix="vsc_ros-stop-stress-"))
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.busy)]
    results = []
    try:
        for mode, layout, signame in itertools.product(modes, layouts, signames):
            for _ in range(args.repeat):
                result = one_stop(mode, layout, signame, args.after, args.duration, work)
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
    good = [r for r in timed if r["status"] == 130 and r["stop_s"] <= args.limit and r["closed"] and not r["left"]]
    print(f"{len(results)} stops ({args.busy} busy loops beside, load average {os.getloadavg()[0]:.1f} at the end): "
          f"exit statuses {dict(collections.Counter(r['status'] for r in results))}; "
          f"{sum(r['closed'] for r in results)} bags closed; "
          + (f"slowest {slowest['stop_s']:.2f} s ({slowest['mode']} {slowest['layout']} {slowest['signal']}); "
             if slowest else "")
          + f"{len(good)} of {len(results)} good (exit 130 within {args.limit:g} s, bag closed, nothing left)")
    return 0 if len(good) == len(results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
