"""Interleaved A/B pairs of realtime runs, optionally beside busy loops (2026-12-25, 2026-12-25-misses.md).

    python docs/measurements/interleaved_pairs.py --pairs 5 --b "--cpu-affinity plant=-1 --cpu-affinity controller=-1"
    python docs/measurements/interleaved_pairs.py --pairs 4 --busy 0 --b "--cpu-dma-latency -1"

Each pair is ``vsc-ros run tvsc_two_link --mode realtime --duration 8 --no-figures --json --allow-degraded`` with the
``--a`` options, then with the ``--b`` options (default: none), each run beside ``--busy`` busy loops
(``python3 -c 'while 1: pass'``, normal priority) started before it and stopped after it. Prints per run: fresh
periods, overruns, skipped periods, the effort's total variation per joint (N m), the miss causes, and whether the
bag holds every published message. Interleaved because this machine drifts by more than the changes measured.
"""
import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path


def run_once(out: Path, options: list[str], busy: int) -> dict:
    loops = [subprocess.Popen([sys.executable, "-c", "while 1: pass"]) for _ in range(busy)]
    try:
        done = subprocess.run([sys.executable, "-m", "vsc_ros", "run", "tvsc_two_link", "--mode", "realtime",
                               "--duration", "8", "--no-figures", "--json", "--allow-degraded", "--out", str(out),
                               *options], capture_output=True, text=True, timeout=180)
    finally:
        for loop in loops:
            loop.kill()
            loop.wait()
    if done.returncode != 0:
        raise SystemExit(f"run failed ({done.returncode}): {done.stderr.strip()[-500:]}")
    return json.loads(done.stdout)


def line(label: str, report: dict) -> str:
    timing, causes = report["timing"], report["timing"].get("miss_causes", {})
    tv = " / ".join(f"{joint['effort_total_variation']:.0f}" for joint in report["joints"])
    complete = all(count["lost"] == 0 for count in report["counts"].values())
    return (f"{label}: fresh {100 * timing['fresh_command_ratio']:.2f} %, overruns {timing['overruns']}, skipped "
            f"{timing['skipped_periods']}, TV {tv}, controller late {causes.get('controller_late')}, plant/state "
            f"late {causes.get('plant_or_state_late')}, unanswered {causes.get('unanswered')}, every message "
            f"recorded: {complete}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--pairs", type=int, default=3)
    parser.add_argument("--busy", type=int, default=2)
    parser.add_argument("--a", default="", help="vsc-ros run options of the first run of each pair")
    parser.add_argument("--b", default="", help="vsc-ros run options of the second run of each pair")
    args = parser.parse_args()
    os.environ.setdefault("ROS_DOMAIN_ID", "176")
    with tempfile.TemporaryDirectory() as tmp:
        for pair in range(1, args.pairs + 1):
            for label, options in (("A", args.a), ("B", args.b)):
                report = run_once(Path(tmp) / f"{label}{pair}", shlex.split(options), args.busy)
                print(line(f"{label} {pair}", report), flush=True)


if __name__ == "__main__":
    main()
