"""The floor of the real-time loop: the real ``plant_sim`` answered by a minimal echo node (``bench ros``).

:class:`EchoController` (node ``echo_controller``, bench-only: no executable in the node table) answers each
``joint_states`` at once with a zero ``effort_command`` of the state's size and stamp: no law, no reference,
no recorder, the state read and the command written as CDR bytes by the codec the plant and the controller
use (:class:`vsc_ros.ros.messages.JointStateCodec`). It offers a publisher
of ``reference`` only because the plant waits for one before it starts. Its per-state cost (callback entry
to the end of the publish, us) is its shutdown report's ``step_time``, the same measure as the controller
node's, so ``controller_overhead_us`` (callback minus law) stands next to what one rclpy answer costs.

``python -m vsc_ros.bench.echo --ros-args ...`` runs the echo node alone (the separate floor, next to
``plant_sim`` in its own process); ``python -m vsc_ros.bench.echo composed --ros-args ...`` runs
``plant_sim`` and the echo node in one process on one executor (the composed floor), as ``vsc_container``
composes the graph's nodes.
"""
from __future__ import annotations

import sys
import time

from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from vsc_ros.ros import interface as topics
from vsc_ros.ros.diagnostics import DurationStats, report_counts
from vsc_ros.ros.messages import JointStateCodec
from vsc_ros.ros.params import ScenarioParameters, declare_own_parameters
from vsc_ros.ros.runtime import node_scheduling, run_nodes

ECHO_NODE = "echo_controller"


class EchoController(Node):
    def __init__(self):
        super().__init__(ECHO_NODE)
        ScenarioParameters(self, ())   # takes the scenario file every node gets, uses none of it
        # the controller's scheduling parameters (bench ros gives it the controller's): it stands where it does
        own = declare_own_parameters(self, "controller")
        self.scheduling = node_scheduling(self, own, "controller")
        self._codec = JointStateCodec([])
        self.step_time = DurationStats()
        self.published = {"effort_command": 0}
        self.received = {"joint_states": 0}
        self.commands = self.create_publisher(JointState, topics.EFFORT_COMMAND, topics.sample_qos())
        self.create_publisher(JointTrajectory, topics.REFERENCE, topics.reference_qos())  # the plant waits for one
        # raw, read and written by the codec the plant and the controller use
        self.create_subscription(JointState, topics.JOINT_STATES, self.on_state, topics.realtime_input_qos(), raw=True)

    def on_state(self, data: bytes) -> None:
        entered = time.perf_counter()
        self.received["joint_states"] += 1
        state = self._codec.decode(data)
        if list(state.name) != self._codec.names:   # the right size: zero effort per joint of the state
            self._codec = JointStateCodec(state.name)
            self._zeros = [0.0] * len(state.name)
        stamp = state.header.stamp
        self.commands.publish(self._codec.encode(stamp.sec * 1_000_000_000 + stamp.nanosec, self._zeros,
                                                 self._zeros, self._zeros))
        self.published["effort_command"] += 1
        self.step_time.add((time.perf_counter() - entered) * 1e6)

    def on_shutdown(self) -> None:
        report_counts(self.get_name(), self.published, self.received, {"step_time": self.step_time.summary(None),
                                                                          "scheduling": self.scheduling})


def main(args=None) -> int:
    argv = list(sys.argv if args is None else args)
    factories = [EchoController]
    if "composed" in argv[1:argv.index("--ros-args") if "--ros-args" in argv else len(argv)]:
        from vsc_ros.ros.nodes.plant_sim import PlantSim

        factories = [EchoController, PlantSim]
    return run_nodes(factories, argv)


if __name__ == "__main__":
    raise SystemExit(main())
