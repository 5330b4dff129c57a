"""``trajectory_publisher``: the reference q_d, q_d_dot, q_d_ddot, published ahead of need in chunks.

The reference goes out the way ros2_control's JointTrajectoryController takes one: a
``trajectory_msgs/JointTrajectory`` on ``reference`` whose points are the reference at the control
samples t_k = k Ts (positions, velocities, accelerations), point time = ``header.stamp`` (the run's
time origin) + ``time_from_start`` (t_k). A chunk holds ``trajectory.points_per_message`` points; the
node keeps the published points ``trajectory.horizon`` seconds ahead of the run's present, checking
every half chunk on its clock (sim time in lockstep, wall time in realtime), so
the controller samples the reference locally and no reference message is on the control loop. The topic is
transient local (keep last ``REFERENCE_DEPTH`` chunks): a controller that starts late, or restarts, gets
the reference around the present by itself.

The run's time origin, length and pace come from the plant's latched ``run_info`` (``start_time_ns``,
``duration``, ``mode``): the plant owns the run length and the others follow it. The present is the
plant's ``/clock`` in lockstep (0 until its first tick; whatever this node's ``use_sim_time``) and this
node's clock minus ``start_time_ns`` in realtime. A parameter change re-publishes
from the present on, replacing what the controller holds from there.

``trajectory.publish_samples: true`` also publishes each control sample as a one-point trajectory on
``~/sampled`` (introspection only; off by default: it costs a message per sample).
"""
from __future__ import annotations

import json
import math

from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from vsc_ros import scenarios
from vsc_ros.core.reference import reference_points
from vsc_ros.ros import interface as topics
from vsc_ros.ros import protocol
from vsc_ros.ros.diagnostics import DiagnosticsPublisher, report_counts
from vsc_ros.ros.interface import stamp_to_ns
from vsc_ros.ros.messages import ns_to_stamp, reference_chunk_bytes
from vsc_ros.ros.params import ScenarioParameters, declare_own_parameters, require
from vsc_ros.ros.run_end import PlantEndWatch
from vsc_ros.ros.runtime import create_timer, run_node


class TrajectoryPublisher(Node):
    def __init__(self):
        super().__init__(topics.TRAJECTORY_NODE)
        self.scenario_parameters = ScenarioParameters(self, ("reference",))
        own = declare_own_parameters(self, "trajectory")
        self.horizon, self.chunk = own["trajectory.horizon"], own["trajectory.points_per_message"]
        publish_samples = own["trajectory.publish_samples"]
        params = self.scenario_parameters.values()
        require(params, ("arm", "reference.type", "control_period", "duration"), self.get_name())
        try:
            self.joint_names = list(scenarios.build_arm(params, nominal=True).joint_names)
            self.reference = scenarios.build_reference(params, len(self.joint_names))
        except scenarios.ScenarioError as error:
            raise SystemExit(f"{self.get_name()}: {error}") from None
        self.params = params
        self.period = float(params["control_period"])
        self.period_ns = int(round(self.period * 1e9))
        self.samples = scenarios.sample_count(params)   # until the plant says otherwise
        self.start_ns = None           # the run's time origin, from run_info
        self.next_sample = 0           # first control sample not yet published
        self.published = {"reference": 0, "sampled": 0}
        self.exit_code = 0
        self.publisher = self.create_publisher(JointTrajectory, topics.REFERENCE, topics.reference_qos())
        self.sampled_publisher = None
        if publish_samples:
            self.sampled_publisher = self.create_publisher(JointTrajectory, "~/sampled", topics.sample_qos())
            create_timer(self, self.period, self.publish_present_sample)
        self.create_subscription(String, topics.RUN_INFO, self.on_run_info, topics.latched_qos())
        self.lockstep = False
        self.plant_clock_ns = 0   # lockstep: the plant's time, from /clock
        self.create_subscription(Clock, topics.CLOCK, self.on_clock, 10)
        # check at half a chunk's duration, so each check publishes about one chunk (no bursts that
        # would hold up a composed process's executor)
        create_timer(self, min(self.horizon / 4, self.chunk * self.period / 2), self.publish_ahead)
        self.add_on_set_parameters_callback(self.on_parameters)
        self.diagnostics = DiagnosticsPublisher(self, self.collect_diagnostics)
        self.run_end = PlantEndWatch(self, "trajectory")

    # --- inputs -----------------------------------------------------------------------------------
    def on_run_info(self, msg: String) -> None:
        """The plant's run: time origin (once its loop is about to start) and run length."""
        try:
            info = json.loads(msg.data)
            start = info.get("start_time_ns")
            duration = float(info.get("duration", self.params["duration"]))
            self.lockstep = info.get("mode", "lockstep") == "lockstep"
        except (ValueError, TypeError, AttributeError) as error:
            self.get_logger().error(f"run_info is not the plant's JSON ({error}); ignored")
            return
        if duration != self.params["duration"]:
            self.get_logger().info(f"run length {duration} s from the plant (own parameter "
                                   f"{self.params['duration']} s): following the plant")
        self.samples = int(round(duration / self.period))
        if start is not None and int(start) != self.start_ns:
            self.start_ns = int(start)
            # realtime: from the present on (0 at the start; a restarted node does not re-send the past,
            # which the controller no longer needs); lockstep: from 0, the plant waits for it anyway
            self.next_sample = 0 if self.lockstep else self.present_sample()
            self.publish_ahead()

    def on_parameters(self, changes) -> SetParametersResult:
        """A new reference is re-published from the present on (it replaces the controller's from there)."""
        try:
            merged = ScenarioParameters.merged(self.params, changes)
            reference = scenarios.build_reference(merged, len(self.joint_names))
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        self.params, self.reference = merged, reference
        if any(c.name.startswith("reference.") for c in changes) and self.start_ns is not None:
            self.next_sample = min(self.next_sample, self.present_sample())
        return SetParametersResult(successful=True)

    # --- publishing -------------------------------------------------------------------------------
    def on_clock(self, msg: Clock) -> None:
        self.plant_clock_ns = stamp_to_ns(msg.clock)

    def present_sample(self) -> int:
        now = self.plant_clock_ns if self.lockstep else self.get_clock().now().nanoseconds
        return max(0, (now - self.start_ns) // self.period_ns)

    def publish_ahead(self) -> None:
        """Publish chunks until the reference reaches ``horizon`` past the present (or the run's end)."""
        if self.start_ns is None:
            return
        wanted = min(self.samples, self.present_sample() + int(math.ceil(self.horizon / self.period)) + 1)
        while self.next_sample < wanted:
            count = min(self.chunk, self.samples - self.next_sample)
            self.publish_chunk(self.next_sample, count)
            self.next_sample += count

    def publish_chunk(self, first: int, count: int) -> None:
        # the chunk's CDR bytes, encoded here: an rclpy message and its serialization cost 2.6x as much
        self.publisher.publish(reference_chunk_bytes(self.reference, self.joint_names, self.start_ns, first, count,
                                                     self.period))
        if not self.published["reference"]:
            protocol.write_active()   # the bring-up times a restarted trajectory node by it
        self.published["reference"] += 1

    def publish_present_sample(self) -> None:
        if self.start_ns is None:
            return
        k = self.present_sample()
        if k >= self.samples:
            return
        _, positions, velocities, accelerations = reference_points(self.reference, k, 1, self.period)
        trajectory = JointTrajectory(joint_names=self.joint_names, points=[JointTrajectoryPoint(
            positions=positions[0].tolist(), velocities=velocities[0].tolist(),
            accelerations=accelerations[0].tolist())])
        ns_to_stamp(self.start_ns + k * self.period_ns, trajectory.header.stamp)
        self.sampled_publisher.publish(trajectory)
        self.published["sampled"] += 1

    def collect_diagnostics(self):
        """OK while the published reference reaches past the present (or the run's end); WARN when it fell behind
        (the controller would meet states it has no reference for)."""
        values = {"chunks": self.published["reference"], "points_published": self.next_sample,
                  "samples": self.samples, "horizon_s": self.horizon, "run_info": self.start_ns is not None}
        if self.start_ns is None:
            return DiagnosticStatus.OK, "waiting for the plant's run_info", values
        present = self.present_sample()
        values["ahead_s"] = (self.next_sample - present) * self.period
        if self.next_sample <= present < self.samples:
            behind = (present - self.next_sample) * self.period
            return DiagnosticStatus.WARN, f"reference behind the present by {behind:.3f} s", values
        return DiagnosticStatus.OK, "publishing" if self.next_sample < self.samples else "reference complete", values

    def on_shutdown(self) -> None:
        report_counts(self.get_name(), dict(self.published))


def main(args=None) -> int:
    return run_node(TrajectoryPublisher, args)


if __name__ == "__main__":
    raise SystemExit(main())
