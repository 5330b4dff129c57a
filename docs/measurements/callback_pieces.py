"""The pieces of the controller node's state callback, each timed alone in one process (2026-12-25).

    PYTHONPATH=. python docs/measurements/callback_pieces.py

The real ``tvsc_controller`` (realtime, ``signals_every`` 10) built from the shipped ``tvsc_two_link``
parameters, a held reference, one state's CDR bytes; ``timeit`` best of 5 x 20,000 calls per piece (us). Also
``effort_controller/commands`` published as an rclpy Float64MultiArray against its bytes
(:class:`vsc_ros.ros.messages.EffortArrayCodec`), to no subscriber.
"""
import math
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np
import rclpy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from vsc_ros import scenarios
from vsc_ros.orchestration.graph import params_file

CALLS = 20_000


def main() -> None:
    path = params_file(scenarios.load("tvsc_two_link"), Path(tempfile.mkdtemp()) / "params.yaml")
    rclpy.init(args=["callback_pieces", "--ros-args", "--params-file", str(path), "-p", "mode:=realtime",
                     "-p", "thread_priority:=0", "-p", "signals_every:=10"])
    from vsc_ros.ros.messages import EffortArrayCodec, JointStateCodec, encode_joint_trajectory, state_vectors
    from vsc_ros.ros.nodes.tvsc_controller import TvscController

    node = TvscController()
    names = list(node.model.joint_names)
    points = 40_000
    zero = [[0.0, 0.0]] * points
    node.on_reference_bytes(encode_joint_trajectory(names, 0, [k * 1_000_000 for k in range(points)],
                                                    [[0.1 * np.sin(k / 1000), 0.05] for k in range(points)],
                                                    zero, zero))
    node._take_reference_once()
    codec = JointStateCodec(names)
    data = codec.encode(5_000_000, [0.01, 0.02], [0.0, 0.0], [0.0, 0.0])
    msg = codec.decode(data)
    reference = node.reference_for(5_000_000)
    q, q_dot = state_vectors(msg, node.model.joint_names)
    result = node.controller.update(q, q_dot, *reference, elapsed=None)
    array = Float64MultiArray()
    array.layout.dim = [MultiArrayDimension(label="joints", size=2, stride=2)]
    values = result.effort.tolist()
    array_codec = EffortArrayCodec(2)

    def as_message():
        array.data = values
        node.array_publisher.publish(array)

    pieces = {
        "decode": lambda: codec.decode(data),
        "state_vectors": lambda: state_vectors(msg, node.model.joint_names),
        "reference_for": lambda: node.reference_for(5_000_000),
        "law update": lambda: node.controller.update(q, q_dot, *reference, elapsed=None),
        "finite check": lambda: all(map(math.isfinite, result.effort.tolist())),
        "publish_effort (both commands)": lambda: node.publish_effort(5_000_000, result.effort, None),
        "publish_effort + signals": lambda: node.publish_effort(5_000_000, result.effort, (result.signals, 12.0)),
        "array command as a message": as_message,
        "array command as bytes": lambda: node.array_publisher.publish(array_codec.encode(values)),
        "perf_counter": time.perf_counter,
    }
    for name, piece in pieces.items():
        best = min(timeit.repeat(piece, number=CALLS, repeat=5)) / CALLS * 1e6
        print(f"{name:32s} {best:6.2f} us")


if __name__ == "__main__":
    main()
