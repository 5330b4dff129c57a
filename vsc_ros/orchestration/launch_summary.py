"""What a person at ``ros2 launch`` reads at the end of a run, and where the machine lines go instead.

The nodes' protocol lines (:mod:`vsc_ros.ros.protocol`: multi-KB JSON reports, start and loop marks) are for a
program that starts them (``vsc-ros run`` sets ``VSC_ROS_PROTOCOL=stdout`` and reads them there). Under ``ros2
launch`` they go to ``<bag_dir>/log/protocol.txt`` of a recorded run (nowhere without a bag), each node prints
its shutdown report as one human line, and once the recorder has closed the bag the launch prints the run's
summary: the plant engine, the metrics table, the realtime periods (fresh share) and the bag, by ``vsc-ros
analyze`` of that bag (the bag is the run's record, so the launch reports what was recorded, as ``vsc-ros run``
does). A launch started with ``VSC_ROS_PROTOCOL`` set keeps it (the tests read the lines from the launch's
output).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from vsc_ros.bag.writer import RUN_LOG_DIR
from vsc_ros.ros import protocol

PROTOCOL_FILE = "protocol.txt"
ANALYZE_TIMEOUT_S = 120


def protocol_environment(bag_dir: str | None) -> dict[str, str]:
    """The nodes' ``VSC_ROS_PROTOCOL``: the launch's own if set, else ``<bag_dir>/log/protocol.txt`` (the
    directory made here, as the recorder allows), else nothing (no bag: the lines are not written)."""
    if os.environ.get(protocol.VARIABLE, "").strip() or not bag_dir:
        return {}
    bag = Path(bag_dir)
    if bag.exists() and any(p.name != RUN_LOG_DIR for p in bag.iterdir()):
        return {}   # the recorder refuses this directory and says so; nothing of ours goes into it
    log_dir = bag / RUN_LOG_DIR
    log_dir.mkdir(parents=True, exist_ok=True)
    return {protocol.VARIABLE: str(log_dir / PROTOCOL_FILE)}


def summary_handler(recorder, bag_dir: str):
    """The launch action that prints the run's summary once ``recorder`` (the process that holds it) exits."""
    from launch.actions import OpaqueFunction, RegisterEventHandler
    from launch.event_handlers import OnProcessExit

    return RegisterEventHandler(OnProcessExit(target_action=recorder, on_exit=[
        OpaqueFunction(function=lambda context: print_summary(bag_dir) or [])]))


def plant_engine(bag_dir: str) -> str:
    """The plant engine of the bag's run (its last ``run_info``; rk4 when the run did not say)."""
    from vsc_ros.bag.reader import open_bag

    engine = "rk4"
    try:
        for _, _, msg in open_bag(bag_dir).messages(["/run_info"]):
            engine = json.loads(msg.data).get("plant.engine", engine)
    except Exception:  # noqa: BLE001 - an unreadable bag: analyze below says why
        pass
    return engine


def print_summary(bag_dir: str) -> None:
    lines = [f"vsc_ros: the run has ended; plant engine {plant_engine(bag_dir)}; bag: {bag_dir}"]
    try:
        result = subprocess.run([sys.executable, "-m", "vsc_ros", "analyze", bag_dir, "--no-figures",
                                 "--allow-degraded"], capture_output=True, text=True, timeout=ANALYZE_TIMEOUT_S,
                                env={**os.environ, protocol.VARIABLE: ""})
        lines += result.stdout.rstrip().splitlines() + [line for line in result.stderr.splitlines()
                                                        if line.startswith("vsc-ros")]
    except (OSError, subprocess.TimeoutExpired) as error:
        lines.append(f"vsc-ros analyze {bag_dir}: {error}")
    lines.append(f"node protocol lines: {Path(bag_dir) / RUN_LOG_DIR / PROTOCOL_FILE}"
                 if (Path(bag_dir) / RUN_LOG_DIR / PROTOCOL_FILE).is_file() else "")
    print("\n".join(line for line in lines if line), flush=True)
