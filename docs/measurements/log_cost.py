"""What a log line costs in a node process (docs/measurements/README.md, "A log line costs a period"): rclpy's
Logger.info (the
first call, then the next ones) against vsc_ros.ros.rclpy_compat.LoopLogger, with a controller's and the plant's
modules imported. Run it in a fresh interpreter: the first rclpy call pays for inspect's walk over the modules.

    .venv/bin/python docs/measurements/log_cost.py 2>/dev/null
"""
import sys
import time

import vsc_ros.ros.nodes.plant_sim  # noqa: F401 - what a node process has loaded
import vsc_ros.ros.nodes.tvsc_controller  # noqa: F401 - the same
from rclpy.logging import get_logger

from vsc_ros.ros.rclpy_compat import LoopLogger

logger = get_logger("log_cost")
timings = []
for index in range(5):
    start = time.perf_counter()
    logger.info(f"rclpy {index}")
    timings.append((time.perf_counter() - start) * 1e3)
fast = LoopLogger(logger)
loop = []
for index in range(5):
    start = time.perf_counter()
    fast.info(f"loop logger {index}")
    loop.append((time.perf_counter() - start) * 1e6)
print(f"{len(sys.modules)} modules; rclpy Logger.info ms: " + " / ".join(f"{t:.2f}" for t in timings)
      + "; LoopLogger us: " + " / ".join(f"{t:.0f}" for t in loop), file=sys.__stdout__)
