"""``trajectory_publisher``: the reference q_d, q_d_dot, q_d_ddot, one sample ahead of the plant.

Publishes ``reference`` (trajectory_msgs/JointTrajectory with one point, stamped with its sample
time t_k = k Ts): one message per plant sample over the run. On the /clock tick t_k it publishes
the sample t_(k+1) (and t_0 on the first tick), so the reference of the next state is already at
the controller when that state arrives: the trajectory node is off the loop's critical path
(lockstep then needs two DDS hops per step instead of three). A repeated tick (the plant re-sends a
state nobody answered) re-publishes its samples.
"""
from __future__ import annotations

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from vsc_ros import scenarios, topics

from .common import ScenarioParameters, ns_to_stamp, report_counts, require, run_node, stamp_to_ns


class TrajectoryPublisher(Node):
    def __init__(self):
        super().__init__(topics.TRAJECTORY_NODE)
        self.scenario_parameters = ScenarioParameters(self, ("reference",))
        params = self.scenario_parameters.values()
        require(params, ("arm", "reference.type", "control_period", "duration"), self.get_name())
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
        self.last_sample = -1    # index of the last reference sample published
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
        period_ns = int(round(self.params["control_period"] * 1e9))
        samples = int(round(self.params["duration"] / self.params["control_period"]))
        tick = int(round(stamp_to_ns(msg.clock) / period_ns))
        if tick < self.last_sample:   # a re-sent tick: its state may have gone unanswered
            wanted = [tick, tick + 1]
        else:                         # the usual tick (tick == last_sample), or the first one
            wanted = [k for k in (tick, tick + 1) if k > self.last_sample]
        for k in wanted:
            if k < samples:
                self.publish_sample(k * period_ns)
                self.last_sample = max(self.last_sample, k)

    def publish_sample(self, stamp_ns: int) -> None:
        position, velocity, acceleration = self.reference(stamp_ns * 1e-9)
        trajectory = JointTrajectory(joint_names=self.joint_names, points=[JointTrajectoryPoint(
            positions=position.tolist(), velocities=velocity.tolist(), accelerations=acceleration.tolist(),
            effort=[0.0] * len(self.joint_names))])
        ns_to_stamp(stamp_ns, trajectory.header.stamp)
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
