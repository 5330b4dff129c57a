"""The vsc_ros graph's interface: topic names, message types, QoS, the node table and the modes (one place).

Importable without rclpy (the QoS profiles import it when called): setup.py, analysis and the launch
descriptions read it too.

All names are relative, so a namespace or ``--ros-args -r`` remaps them. Per control sample k, with
t_k = k Ts the plant's (simulated) time, stamped on every message of that sample:

================================  ==========================  ===============================================
topic                             type                        content
================================  ==========================  ===============================================
``joint_states``                  sensor_msgs/JointState      plant: q(t_k), q_dot(t_k), effort applied over
                                                              [t_(k-1), t_k) (zero at k = 0)
``reference``                     trajectory_msgs/            trajectory_publisher: the reference ahead of need,
                                  JointTrajectory             in chunks of points (q_d, q_d_dot, q_d_ddot at the
                                                              control samples; point time = header.stamp +
                                                              time_from_start); a chunk replaces what the
                                                              controller holds from its first point on
``effort_command``                sensor_msgs/JointState      controller: effort for the state stamped t_k
                                                              (``effort`` field; the stamp says which state)
                                                              (``header.frame_id``: ``<node>#<term>`` when a
                                                              hot standby runs, :mod:`vsc_ros.core.redundancy`;
                                                              empty otherwise)
``effort_controller/commands``    std_msgs/Float64MultiArray  controller: the same effort in joint order, as
                                                              ros2_control's JointGroupEffortController takes it
``plant_sim/applied_effort``      sensor_msgs/JointState      plant: effort applied over [t_k, t_(k+1)) after
                                                              limits (``effort`` field); every
                                                              ``applied_effort_every``-th sample and the last one
                                                              (``joint_states`` at t_(k+1) carries it anyway)
``<controller>/signals``          sensor_msgs/JointState      controller internals at t_k, every
                                                              ``signals_every``-th sample: ``name`` holds
                                                              ``<signal>.<joint>`` (and ``compute_time_us``),
                                                              ``position`` the values
``run_info``                      std_msgs/String             plant: JSON of the scenario parameters
                                                              (transient local, so late joiners get it)
``/clock``                        rosgraph_msgs/Clock         plant, lockstep only: t_k every ``clock_every``-th
                                                              sample (nodes on sim time); none in realtime
``/diagnostics``                  diagnostic_msgs/            every node, 1 Hz wall time
                                  DiagnosticArray
================================  ==========================  ===============================================

QoS: the per-sample topics are reliable, keep-last ``SAMPLE_DEPTH``, volatile: reliable because
lockstep must not lose a sample and the recorder must see every one; the depth covers a recorder or
analyser that falls a few hundred samples behind at 1 kHz. In realtime mode the loop's inputs
(controller: joint_states, reference; plant: effort_command) are depth 1 instead: the newest sample
wins and a late node never answers a backlog. ``run_info`` is reliable + transient local,
depth 1. ``reference`` is reliable + transient local, keep last ``REFERENCE_DEPTH`` chunks, so a controller
that starts (or restarts) late still receives the reference around the present. ``/clock`` is published like
the sample topics; ``/diagnostics`` uses reliable, depth 10.

Per control step in realtime only two messages are on the loop: ``joint_states`` in, one effort command
out (the bring-up picks the stamped or the ros2_control form); the reference arrives about 50 times a
second in chunks, signals and applied effort at the rates their parameters set.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

JOINT_STATES = "joint_states"
REFERENCE = "reference"
EFFORT_COMMAND = "effort_command"
EFFORT_COMMANDS_ROS2_CONTROL = "effort_controller/commands"
APPLIED_EFFORT = "plant_sim/applied_effort"   # the plant publishes it as ~/applied_effort
SIGNALS = "~/signals"
RUN_INFO = "run_info"
CLOCK = "/clock"
DIAGNOSTICS = "/diagnostics"
#: the URDF that draws the arm (plant, latched) and its link frames (the recorder, in the bag only:
#: docs/ros-interface.md, "The arm on screen")
ROBOT_DESCRIPTION = "robot_description"
TF = "/tf"
PARAMETER_EVENTS = "/parameter_events"   # every accepted parameter change (rcl_interfaces/msg/ParameterEvent)

PACKAGE = "vsc_ros"
#: how a graph is paced (the ``mode`` parameter of the nodes that take it, ``--mode``, ``mode:=``):
#: lockstep = on the plant's simulated time, each step waits for its command; realtime = on wall time
MODES = ("lockstep", "realtime")
DEFAULT_MODE = "lockstep"


#: the controller executable that runs any registered law
GENERIC_CONTROLLER_NODE = "controller_node"


@dataclass(frozen=True)
class NodeSpec:
    """One vsc_ros node executable (its node name is the executable's name)."""

    executable: str
    module: str                    # ``main()`` of the executable, and the node class, live here
    class_name: str
    role: str                      # plant | trajectory | controller | recorder | manager
    takes_mode: bool = False       # declares the ``mode`` parameter (the others refuse it)
    #: role controller: the ``controller`` parameter values it serves (empty: any registered law)
    controllers: tuple[str, ...] = ()

    @property
    def entry_point(self) -> str:
        return f"{self.executable} = {self.module}:main"


#: THE node table, in start order: the recorder first (it must hear the others' first messages), the
#: plant last (it starts the run). ``setup.py`` (entry points), the container, the bring-up and the
#: launch descriptions all read it.
NODES = (
    NodeSpec("mcap_recorder", "vsc_ros.ros.nodes.mcap_recorder", "McapRecorder", "recorder"),
    NodeSpec("tvsc_controller", "vsc_ros.ros.nodes.tvsc_controller", "TvscController", "controller",
             takes_mode=True, controllers=("tvsc",)),
    NodeSpec("ivsc_controller", "vsc_ros.ros.nodes.ivsc_controller", "IvscController", "controller",
             takes_mode=True, controllers=("ivsc",)),
    NodeSpec("baseline_controller", "vsc_ros.ros.nodes.baseline_controller", "BaselineController", "controller",
             takes_mode=True, controllers=("model_smc", "computed_torque")),
    # any registered law (vsc_ros.controllers entry points), chosen by its ``controller`` parameter: what runs a
    # law another package registers, and any shipped one too
    NodeSpec(GENERIC_CONTROLLER_NODE, "vsc_ros.ros.nodes.generic_controller", "GenericController", "controller",
             takes_mode=True),
    NodeSpec("trajectory_publisher", "vsc_ros.ros.nodes.trajectory_publisher", "TrajectoryPublisher", "trajectory"),
    NodeSpec("plant_sim", "vsc_ros.ros.nodes.plant_sim", "PlantSim", "plant", takes_mode=True),
    # the one-thread loop (arm + controllers + reference in one process); a run starts it instead of the
    # plant, trajectory and controller nodes (orchestration.plan), never together with them
    NodeSpec("vsc_manager", "vsc_ros.ros.nodes.manager", "VscManager", "manager", takes_mode=True),
)
NODE = {spec.executable: spec for spec in NODES}
#: the executable that composes several of the nodes above in one process (one executor)
CONTAINER = NodeSpec("vsc_container", "vsc_ros.ros.nodes.container", "", "container")
EXECUTABLES = (*NODES, CONTAINER)

#: a hot standby (``vsc-ros run --standby``) is a second process of its primary's executable, named
#: ``<primary>_standby``, on the same topics (its signals on the primary's ``<primary>/signals``)
STANDBY_SUFFIX = "_standby"


def standby_name(controller_node: str) -> str:
    """The node name of ``controller_node``'s hot standby."""
    return controller_node + STANDBY_SUFFIX


def spec_of(node_name: str) -> NodeSpec:
    """The executable's entry of a node name of a run: a standby runs its primary's executable."""
    if node_name in NODE:
        return NODE[node_name]
    primary = node_name.removesuffix(STANDBY_SUFFIX)
    if node_name.endswith(STANDBY_SUFFIX) and primary in NODE and NODE[primary].role == "controller":
        return NODE[primary]
    raise KeyError(f"no vsc_ros node named {node_name!r}")


class _ControllerNodes(Mapping):
    """controller kind (the scenario's ``controller``) -> the executable that runs it: the named node that serves
    it (``tvsc_controller``, ...), else :data:`GENERIC_CONTROLLER_NODE`. Its keys are the registered laws
    (:mod:`vsc_ros.core.control.registry`, imported when first asked: setup.py reads this module by path)."""

    _NAMED = {kind: spec.executable for spec in NODES for kind in spec.controllers}

    def _kinds(self) -> tuple[str, ...]:
        from vsc_ros.core.control import registry

        return registry.names()

    def __getitem__(self, kind: str) -> str:
        if kind not in self._kinds():
            raise KeyError(kind)
        return self._NAMED.get(kind, GENERIC_CONTROLLER_NODE)

    def __iter__(self):
        return iter(self._kinds())

    def __len__(self) -> int:
        return len(self._kinds())


CONTROLLER_NODES = _ControllerNodes()
#: every controller executable (the named ones and the generic one)
CONTROLLER_EXECUTABLES = tuple(spec.executable for spec in NODES if spec.role == "controller")
PLANT_NODE = next(spec.executable for spec in NODES if spec.role == "plant")
TRAJECTORY_NODE = next(spec.executable for spec in NODES if spec.role == "trajectory")
RECORDER_NODE = next(spec.executable for spec in NODES if spec.role == "recorder")
MANAGER_NODE = next(spec.executable for spec in NODES if spec.role == "manager")
#: the manager's switch log (std_msgs/String, JSON per switch: t_s, from, to, effort before and after)
SWITCHES = "~/switches"

SAMPLE_DEPTH = 1000
#: chunks of the reference a late joiner receives (100 chunks of 20 points = 2 s at 1 kHz)
REFERENCE_DEPTH = 100


def stamp_to_ns(stamp) -> int:
    """A builtin_interfaces/Time (from rclpy or decoded from a bag) as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def signals_topic(controller_node: str) -> str:
    """Absolute-in-namespace name of a controller's ``~/signals`` topic."""
    return f"{controller_node}/signals"


def sample_qos():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=SAMPLE_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def realtime_input_qos(depth: int = 1, reliable: bool = False):
    """Inputs of a real-time loop: newest sample wins (depth 1), so a late node never works off a backlog
    (a hot-standby pair's controllers keep a few more and feed them to the law's memory, not to answers).

    Best effort by default, ROS's sensor-data convention for a loop's inputs: a repair of a lost sample would
    come after the period it was for, and a reliable reader costs its process Fast DDS's acknowledgement work
    (the reasoning, not shown by perf stacks: event-thread jobs at normal priority, under the reader's lock the
    loop's take waits for, a priority inversion beside busy work). Measured here, 10 interleaved pairs of 8 s
    realtime runs beside two busy loops: best effort better in 8 (docs/measurements/2026-12-25-misses.md,
    "Best-effort loop inputs"). A best-effort reader of a reliable writer is compatible; the writers and the
    recorder's readers stay reliable, so the bag still holds every message.

    ``reliable=True``: a hot-standby pair's controllers' view of the states (states lost for good while the
    other's death costs a CPU left the survivor's law a gap: a 60 N m takeover step in 1 of 10 ``bench faults``
    runs with best effort). The pair's view of the command topic stays best effort, so a controller that could
    not run for a while (SIGSTOP, a stall) gets the newest commands when it runs again, not the writer's repairs
    of all it missed in order, behind the states, from which it would take over on a stale view (the incident:
    docs/measurements/README.md, "Incidents behind the code")."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def latched_qos():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def reference_qos(depth: int = REFERENCE_DEPTH):
    """The reference chunks: reliable, transient local (late joiners get the last ``depth`` chunks)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
