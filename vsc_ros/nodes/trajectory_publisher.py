"""``trajectory_publisher``: the reference q_d, q_d_dot, q_d_ddot at every /clock tick.

Publishes ``reference`` (trajectory_msgs/JointTrajectory with one point, stamped with the tick's
time) so that the controller gets exactly one reference per plant sample, in lockstep and realtime.
"""
from __future__ import annotations

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from vsc_ros import scenarios, topics

from .common import ScenarioParameters, report_counts, require, run_node, stamp_to_ns


class TrajectoryPublisher(Node):
    def __init__(self):
        super().__init__(topics.TRAJECTORY_NODE)
        self.scenario_parameters = ScenarioParameters(self, ("reference",))
        params = self.scenario_parameters.values()
        require(params, ("arm", "reference.type"), self.get_name())
        try:
            self.joint_names = list(scenarios.build_arm(params, nominal=True).joint_names)
            self.reference = scenarios.build_reference(params, len(self.joint_names))
        except scenarios.ScenarioError as error:
            raise SystemExit(f"{self.get_name()}: {error}") from None
        self.params = params
        self.publisher = self.create_publisher(JointTrajectory, topics.REFERENCE, topics.sample_qos())
        self.create_subscription(Clock, topics.CLOCK, self.on_clock, 10)
        self.add_on_set_parameters_callback(self.on_parameters)
        self.published = 0
        self.exit_code = 0

    def on_parameters(self, changes) -> SetParametersResult:
        """A new reference takes effect at the next tick; an invalid one is refused with the reason."""
        try:
            merged = ScenarioParameters.merged(self.params, changes)
            reference = scenarios.build_reference(merged, len(self.joint_names))
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        self.params, self.reference = merged, reference
        return SetParametersResult(successful=True)

    def on_clock(self, msg: Clock) -> None:
        t = stamp_to_ns(msg.clock) * 1e-9
        position, velocity, acceleration = self.reference(t)
        trajectory = JointTrajectory(joint_names=self.joint_names, points=[JointTrajectoryPoint(
            positions=position.tolist(), velocities=velocity.tolist(), accelerations=acceleration.tolist(),
            effort=[0.0] * len(self.joint_names))])
        trajectory.header.stamp = msg.clock
        self.publisher.publish(trajectory)
        self.published += 1

    def spin(self) -> None:
        import rclpy

        rclpy.spin(self)

    def on_shutdown(self) -> None:
        report_counts(self.get_name(), {"reference": self.published})


def main(args=None) -> int:
    return run_node(TrajectoryPublisher, args)


if __name__ == "__main__":
    raise SystemExit(main())
