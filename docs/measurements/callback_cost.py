"""The controller node's state callback against the echo node's, in one process, no executor (2026-12-25).

    PYTHONPATH=. python docs/measurements/callback_cost.py           # back to back: callback, law, echo (us)
    PYTHONPATH=. python docs/measurements/callback_cost.py gap       # a 0.8 ms sleep before each state, as in a run
    PYTHONPATH=. python docs/measurements/callback_cost.py profile [tottime]   # cProfile of 3,000 callbacks

The real ``tvsc_controller`` (realtime, ``signals_every`` 10, normal scheduling) and the bench's echo node are
built from the shipped ``tvsc_two_link`` parameters; each state's CDR bytes go straight into their callbacks
(``on_state_bytes``, ``on_state``), so the figures are the nodes' own work: decoding, the law, encoding and the
publishes (to no subscriber), without the executor's and the middleware's share of a real period.
"""
import cProfile
import pstats
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rclpy

from vsc_ros import scenarios
from vsc_ros.orchestration.graph import params_file

STATES = 3000


def main(which: str) -> None:
    params = scenarios.load("tvsc_two_link")
    path = params_file(params, Path(tempfile.mkdtemp()) / "params.yaml")
    rclpy.init(args=["callback_cost", "--ros-args", "--params-file", str(path), "-p", "mode:=realtime",
                     "-p", "thread_priority:=0", "-p", "signals_every:=10"])
    from vsc_ros.bench.echo import EchoController
    from vsc_ros.ros.messages import JointStateCodec, encode_joint_trajectory
    from vsc_ros.ros.nodes.tvsc_controller import TvscController

    node, echo = TvscController(), EchoController()
    names = list(node.model.joint_names)
    points = 2 * STATES + 10
    times = [k * 1_000_000 for k in range(points)]
    zero = [[0.0, 0.0]] * points
    node.on_reference_bytes(encode_joint_trajectory(names, 0, times, [[0.1 * np.sin(k / 1000), 0.05]
                                                                      for k in range(points)], zero, zero))
    node._take_reference_once()
    codec = JointStateCodec(names)
    states = [codec.encode(k * 1_000_000, [0.01, 0.02], [0.0, 0.0], [0.0, 0.0]) for k in range(2 * STATES)]

    def median_us(callback, data, gap_s=0.0):
        took = []
        for item in data:
            if gap_s:
                time.sleep(gap_s)
            start = time.perf_counter()
            callback(item)
            took.append(time.perf_counter() - start)
        return float(np.median(took)) * 1e6

    if which == "profile":
        profile = cProfile.Profile()
        profile.enable()
        for data in states[:STATES]:
            node.on_state_bytes(data)
        profile.disable()
        pstats.Stats(profile).sort_stats(sys.argv[2] if len(sys.argv) > 2 else "cumulative").print_stats(30)
        return
    gap = 8e-4 if which == "gap" else 0.0
    controller = median_us(node.on_state_bytes, states[:STATES], gap)
    law = node.compute.summary(None)["p50_us"]
    floor = median_us(echo.on_state, states[STATES:], gap)
    print(f"{'with 0.8 ms sleeps: ' if gap else ''}controller callback {controller:.1f} us (law {law:.1f} us), "
          f"echo node {floor:.1f} us")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "time")
