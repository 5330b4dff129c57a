"""The run's end for every node of it, however it was started: the plant announces it, the others leave.

``plant_sim`` owns the run (its length, its loop). Under ``vsc-ros run`` and ``ros2 launch`` the plant's exit
makes the starter stop the rest; nodes started by hand (``ros2 run``, one terminal each) have no starter, so the
plant says it: ``plant_sim/finished`` (``std_msgs/Bool`` ``true``; reliable, transient local, depth 1), once its
loop has ended, whether the run got to its end, failed or was stopped. A node with ``exit_with_plant`` (the
controllers, the trajectory node, the recorder) ends its process with status 0 a short grace after it got that
message (the recorder later, so that the last messages of the others are in the bag), or once a plant it had
seen has been gone from the graph for :data:`PLANT_GONE_S` (killed: no one is left to say it).

The message is latched by the plant that ends, so only a node of that run gets it: one restarted mid-run
(``respawn``, a hot standby) joins a plant that has not finished and gets nothing, and a plant's topic dies with
it, so no node of a later run sees an earlier run's end. ``vsc-ros run`` and ``ros2 launch`` give every node
``exit_with_plant: false`` (:func:`vsc_ros.orchestration.plan.node_parameters`): they stop the nodes themselves,
the recorder last, and a node that left by itself would look like a death to their supervisors (and be
restarted by ``respawn``).
"""
from __future__ import annotations

from rclpy.duration import Duration
from std_msgs.msg import Bool

from vsc_ros.ros import interface as topics
from vsc_ros.ros.runtime import create_timer, steady_clock

FINISHED = f"{topics.PLANT_NODE}/finished"
#: s a plant once seen may be missing from the graph before the node takes it for gone (a DDS liveliness blip
#: is shorter; a killed plant never comes back: a run is one plant)
PLANT_GONE_S = 3.0
#: s between the plant's end and a node's exit: the recorder waits for the others' last messages
GRACE_S = {"recorder": 1.5}
DEFAULT_GRACE_S = 0.2


class PlantEndAnnouncer:
    """The plant's side: ``plant_sim/finished`` once, when its loop has ended."""

    def __init__(self, node):
        self.node = node
        self.publisher = node.create_publisher(Bool, "~/finished", topics.latched_qos())
        self.announced = False

    def announce(self) -> None:
        """Publish ``true`` (once) and wait up to 1 s for the subscribers to have it: the plant's process ends
        right after, and its topic with it."""
        if self.announced:
            return
        self.announced = True
        try:
            self.publisher.publish(Bool(data=True))
            self.publisher.wait_for_all_acked(Duration(seconds=1.0))
        except Exception:  # noqa: BLE001 - a context shut down by SIGINT: the others see the plant gone
            pass


class PlantEndWatch:
    """A node's side: end this process when the plant has finished or is gone (``exit_with_plant``)."""

    def __init__(self, node, role: str):
        self.node = node
        self.grace_s = GRACE_S.get(role, DEFAULT_GRACE_S)
        self.seen = False
        self.missing_since = None
        self.leaving = None
        if not node.get_parameter("exit_with_plant").value:
            return
        node.create_subscription(Bool, FINISHED, self.on_finished, topics.latched_qos())
        self.timer = create_timer(node, 1.0, self.check_plant, clock=steady_clock())

    def on_finished(self, msg: Bool) -> None:
        if msg.data:
            self.leave(f"{topics.PLANT_NODE} finished the run")

    def check_plant(self) -> None:
        now = steady_clock().now().nanoseconds / 1e9
        if self.node.count_publishers(FINISHED) > 0:
            self.seen, self.missing_since = True, None
        elif self.seen:
            self.missing_since = self.missing_since or now
            if now - self.missing_since >= PLANT_GONE_S:
                self.leave(f"{topics.PLANT_NODE} is gone from the graph (for {PLANT_GONE_S:g} s) without "
                           "announcing its end")

    def leave(self, why: str) -> None:
        if self.leaving is not None:
            return
        self.node.get_logger().info(f"{why}: this node ends too (exit_with_plant)")
        self.leaving = create_timer(self.node, self.grace_s, self._shut_down, clock=steady_clock())

    def _shut_down(self) -> None:
        self.leaving.cancel()
        self.node.context.try_shutdown()   # the process's spin ends; its report and exit status 0 follow
