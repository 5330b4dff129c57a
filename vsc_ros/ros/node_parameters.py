"""Every node's own parameters (beyond the scenario's), in the same schema as the scenario's.

Each is a :class:`~vsc_ros.scenarios.schema.ParameterSpec` (type, range, choices, read-only) with its
default, per node role (:data:`vsc_ros.ros.interface.NODES`). A node declares them with
:func:`vsc_ros.ros.params.declare_own_parameters` (descriptors with ranges and choices, given values checked
at start) and checks a change at run time with :func:`vsc_ros.ros.params.own_change_error`: no node
validates one by hand.

ROS-free (no rclpy): a table only.
"""
from __future__ import annotations

from dataclasses import dataclass

from vsc_ros.core.control import registry
from vsc_ros.core.parameters import ParameterSpec
from vsc_ros.core.redundancy import DEFAULT_TAKEOVER_PERIODS, REDUNDANCY
from vsc_ros.ros.interface import DEFAULT_MODE, MODES
from vsc_ros.runtime.scheduling import AUTO_PRIORITY, SCHEDULING_OPTIONS

#: effort outputs of a controller node: the stamped JointState, ros2_control's Float64MultiArray, or both
COMMAND_INTERFACES = ("stamped", "array", "both")
#: what a controller sends on stale state or an uncovered reference
STALE_ACTIONS = ("zero", "hold")
#: what the plant does when commands stop coming (realtime)
ON_COMMAND_TIMEOUT = ("zero", "hold", "brake")
#: the control laws a manager can load: every registered one
CONTROLLER_KINDS = registry.names()
#: a message rate divisor: publish every N-th sample
_EVERY = dict(minimum=0, maximum=1_000_000)


@dataclass(frozen=True)
class NodeParameter:
    spec: ParameterSpec

    @property
    def default(self):
        return self.spec.default


def _own(name, kind, default, description, **kw) -> NodeParameter:
    return NodeParameter(ParameterSpec(name, kind, description, default=default, **kw))


_PRIORITY = _own("thread_priority", "integer", AUTO_PRIORITY, "realtime: SCHED_FIFO priority of the loop's thread "
                 "and of the middleware's receive threads that wake it (ros2_control's thread_priority; rclpy's and "
                 "the middleware's other threads stay at normal scheduling): -1: the role's default "
                 "(runtime.scheduling.DEFAULT_THREAD_PRIORITY: plant 60, controller 50); 0: normal scheduling; "
                 "1-99: that priority; not permitted: one warning, normal "
                 "scheduling; lockstep: never", minimum=-1, maximum=99, read_only=True)
_AFFINITY = _own("cpu_affinity", "integer", -1, "realtime: -1: any CPU; else the CPU the loop's thread is pinned to "
                 "(controller_manager's cpu_affinity; a CPU this process may not use is refused)", minimum=-1,
                 maximum=1023, read_only=True)
_LOCK = _own("lock_memory", "bool", True, "realtime: mlockall the process's memory, no page fault in the loop "
             "(controller_manager's lock_memory; not permitted: one warning)", read_only=True)
_DMA_LATENCY = _own("cpu_dma_latency", "integer", 0, "realtime: the longest wake-up (us) the machine's idle CPUs "
                    "may take while this node runs (Linux PM QoS, /dev/cpu_dma_latency, held as cyclictest does): "
                    "0: they poll instead of halting; -1: the machine's own setting; not permitted: one warning",
                    minimum=-1, maximum=2_000_000_000, read_only=True)
#: the scheduling parameters of a loop node (plant, controller): vsc_ros.runtime.scheduling.apply_scheduling
SCHEDULING = SCHEDULING_OPTIONS
_EXIT_WITH_PLANT = _own("exit_with_plant", "bool", True, "end this process (status 0) once plant_sim has finished "
                        "the run or is gone (nodes started by hand; vsc-ros run and ros2 launch stop the nodes "
                        "themselves and set it false)", read_only=True)
_NICE = _own("nice", "integer", 0, "niceness of the process's threads (0: as started; 1-19: yield the CPU to the "
             "loop's nodes when both want one; applied in a process of its own only: runtime.apply_niceness)",
             minimum=0, maximum=19, read_only=True)

NODE_PARAMETERS: dict[str, dict[str, NodeParameter]] = {
    role: {p.spec.name: p for p in parameters} for role, parameters in {
    "controller": [
        _own("mode", "string", DEFAULT_MODE, "lockstep: answer each state once the reference covers it; "
             "realtime: answer each state at once", choices=MODES, read_only=True),
        _PRIORITY, _AFFINITY, _LOCK, _DMA_LATENCY, _EXIT_WITH_PLANT,
        _own("stale_periods", "integer", 50, "state older than this many control periods (wall time) is stale",
             minimum=1, maximum=1_000_000),
        _own("stale_action", "string", "zero", "on stale state or a reference that does not cover the state: "
             "zero (publish zero effort) | hold (repeat the last effort; hold the reference at its nearest end)",
             choices=STALE_ACTIONS),
        _own("command_interface", "string", "both", "effort out on effort_command (stamped JointState), "
             "effort_controller/commands (ros2_control Float64MultiArray), or both",
             choices=COMMAND_INTERFACES, read_only=True),
        _own("signals_every", "integer", 1, "publish ~/signals every N-th answered state (0: never)",
             read_only=True, **_EVERY),
        _own("redundancy", "string", "none", "hot standby (realtime, stamped commands; vsc-ros run --standby): none = "
             "the only controller, always commands; primary = commands from the run's start; standby = runs the law "
             "on every state, publishes nothing until it takes over (vsc_ros.core.redundancy: a controller started "
             "mid-run starts as standby, one that sees a newer term yields)", choices=REDUNDANCY, read_only=True),
        _own("takeover_periods", "integer", DEFAULT_TAKEOVER_PERIODS, "redundancy primary/standby: a passive "
             "controller takes over when the state N periods after one it saw no command for arrives",
             minimum=1, maximum=10_000, read_only=True),
    ],
    "plant": [
        _own("mode", "string", DEFAULT_MODE, "lockstep: each step waits for its command, on simulated time; "
             "realtime: steps on wall time", choices=MODES, read_only=True),
        _own("command_timeout", "double", 2.0, "lockstep: error after this long (s, wall) without the command; "
             "realtime: apply zero effort after this long without a command", minimum=0.0, exclusive_minimum=True,
             maximum=3600.0),
        _own("on_command_timeout", "string", "zero", "realtime, no fresh command: zero = zero effort after "
             "command_timeout (ros2_control's stop); hold = keep applying the last command; brake = lock the joints "
             "(zero velocity, position held, the brakes take the load) after brake_timeout_periods without a "
             "command; the first fresh command releases them", choices=ON_COMMAND_TIMEOUT),
        _own("allow_degraded", "bool", False, "exit 0 for a run that got to its end without being controlled "
             "throughout (zero effort after the first command, too few fresh commands); else exit status 3 with "
             "one line (vsc-ros run sets it: it judges the run from its bag)", read_only=True),
        _own("brake_timeout_periods", "integer", 50, "on_command_timeout brake: control periods without any "
             "command (and so without a fresh one) before the brakes engage", minimum=1, maximum=1_000_000),
        _own("resend_interval", "double", 0.2, "lockstep: re-send the state after this long (s) without an answer",
             minimum=0.0, exclusive_minimum=True, maximum=60.0, read_only=True),
        _own("start_timeout", "double", 20.0, "s to wait for the controller and trajectory nodes at start",
             minimum=0.0, exclusive_minimum=True, maximum=3600.0, read_only=True),
        _PRIORITY, _AFFINITY, _LOCK, _DMA_LATENCY,
        _own("command_interface", "string", "stamped", "stamped: effort_command (JointState); array: "
             "effort_controller/commands (Float64MultiArray, ros2_control style, realtime only)",
             choices=("stamped", "array"), read_only=True),
        _own("wait_for_recorder", "bool", False, "start only after mcap_recorder/ready, so the first sample is "
             "recorded", read_only=True),
        _own("progress", "bool", False, "print a progress line to stdout every wall second", read_only=True),
        _own("clock_every", "integer", 10, "lockstep: publish /clock every N-th sample (0: never; realtime: never)",
             read_only=True, **_EVERY),
        _own("applied_effort_every", "integer", 0, "publish ~/applied_effort every N-th sample (0: the last only; "
             "joint_states carries the applied effort anyway)", read_only=True, **_EVERY),
        _own("respawn_allowance", "integer", 0, "extra publishers tolerated on the controller's and the trajectory "
             "node's topics: a killed node's endpoints stay in the DDS graph until its lease runs out (about "
             "20 s), so a respawned one counts twice (vsc-ros run --respawn sets it)", minimum=0, maximum=100,
             read_only=True),
        _own("start_lead", "double", 0.3, "realtime: s between announcing t_0 in run_info and the first state "
             "(lets the trajectory node publish the reference first)", minimum=0.0, maximum=60.0, read_only=True),
        _own("standby", "bool", False, "a hot-standby controller runs beside the active one (vsc-ros run --standby): "
             "wait for both at the start, take both as publishers of the command topics; commands of an older term "
             "are never applied", read_only=True),
    ],
    "manager": [
        _own("mode", "string", DEFAULT_MODE, "lockstep: the loop runs as fast as it can, on the arm's time; "
             "realtime: one period per control_period of wall time, to absolute deadlines", choices=MODES,
             read_only=True),
        _own("controllers", "string_array", [""], "controllers to load (built from the scenario's sections, a law "
             "it lacks from config/<kind>_<arm>.yaml); default: the scenario's controller only",
             choices=CONTROLLER_KINDS, read_only=True),
        _own("active_controller", "string", "", "the controller in the loop (one of the loaded ones; default: the "
             "scenario's); a change switches at the next period, bumpless", choices=CONTROLLER_KINDS),
        _own("switch_schedule", "string_array", [""], "switches at given times of the run, TIME=CONTROLLER "
             "(s of the arm's time; vsc-ros run --switch)", read_only=True),
        _own("blend_time", "double", 0.05, "s: time constant of the bumpless offset after a switch", minimum=0.0,
             exclusive_minimum=True, maximum=10.0, read_only=True),
        _own("loop_process", "bool", True, "run the loop in a process of its own (no GIL shared with rclpy's "
             "publishing); false: a thread of this process", read_only=True),
        _own("thread_priority", "integer", AUTO_PRIORITY, "realtime: SCHED_FIFO priority of the loop (-1: the "
             "manager's default, runtime.scheduling.DEFAULT_THREAD_PRIORITY: 50, ros2_control controller_manager's "
             "too; 0: normal scheduling; 1-99: that priority; not permitted: one warning, normal scheduling)",
             minimum=-1, maximum=99, read_only=True),
        _own("cpu_affinity", "integer", -1, "realtime: -1: any CPU; else the CPU the loop is pinned to "
             "(controller_manager's cpu_affinity)", minimum=-1, maximum=1023, read_only=True),
        _own("lock_memory", "bool", False, "realtime: mlockall the loop's memory (controller_manager's lock_memory)",
             read_only=True),
        _own("queue_depth", "integer", 10000, "periods the loop may hand to the publisher thread before a full "
             "queue drops (and counts) the newest, as realtime_tools' RealtimePublisher (10 s at 1 kHz: a publisher "
             "starved for seconds on a loaded machine catches up instead of dropping)", minimum=1,
             maximum=1_000_000, read_only=True),
        _own("signals_every", "integer", 1, "publish ~/signals every N-th period (0: never)", read_only=True, **_EVERY),
        _own("command_interface", "string", "stamped", "the effort command out on effort_command (stamped), "
             "effort_controller/commands (ros2_control Float64MultiArray), or both", choices=COMMAND_INTERFACES,
             read_only=True),
        _own("autostart", "bool", False, "configure and activate at start, and end the process at the run's end "
             "(vsc-ros run); otherwise `ros2 lifecycle set` drives it", read_only=True),
        _own("wait_for_recorder", "bool", False, "activate only after mcap_recorder/ready", read_only=True),
        _own("start_timeout", "double", 20.0, "s to wait for the recorder", minimum=0.0, exclusive_minimum=True,
             maximum=3600.0, read_only=True),
        _own("progress", "bool", False, "print progress and loop marks on stdout", read_only=True),
        _own("start_lead", "double", 0.3, "realtime: s between run_info (t_0) and the first period", minimum=0.0,
             maximum=60.0, read_only=True),
        _own("lockstep_rate", "double", 2000.0, "lockstep without wait_for_recorder: periods published per wall "
             "second at most (with it, the recorder's ~/received counts pace the publishing)", minimum=1.0, maximum=1e6,
             read_only=True),
    ],
    "trajectory": [
        _NICE, _EXIT_WITH_PLANT,
        _own("trajectory.horizon", "double", 0.5, "s of reference kept published ahead of the run's present",
             minimum=1e-3, maximum=60.0, read_only=True),
        _own("trajectory.points_per_message", "integer", 20, "control samples per reference chunk",
             minimum=1, maximum=1000, read_only=True),
        _own("trajectory.publish_samples", "bool", False, "also publish every control sample on ~/sampled",
             read_only=True),
    ],
    "recorder": [
        _NICE, _EXIT_WITH_PLANT,
        _own("thread_priority", "integer", 0, "SCHED_FIFO priority of the thread that takes the messages and the "
             "middleware's threads that deliver them (the bag writer's stays at nice): 0: normal scheduling; -1: "
             "the recorder's default (runtime.scheduling.DEFAULT_THREAD_PRIORITY: 10, below the loop nodes', above "
             "every normal process: vsc-ros run and ros2 launch set it in realtime runs); 1-99: that priority; not "
             "permitted: one warning", minimum=-1, maximum=99, read_only=True),
        _own("bag_dir", "string", "", "bag directory to create (must not exist or be empty)", read_only=True),
        _own("controller", "string", "tvsc", "scenario controller: chooses the <controller>/signals topic",
             choices=CONTROLLER_KINDS, read_only=True),
        _own("topics", "string_array", [""], "topics to record, each required before ~/ready (default: every "
             "topic of the scenario graph, the loop's required)", read_only=True),
        _own("command_publishers", "integer", 1, "publishers the effort command topic must have before ~/ready: "
             "2 for a hot-standby pair, so that the first commands of both are in the bag",
             minimum=1, maximum=16, read_only=True),
        _own("max_bag_size", "integer", 0, "split: start the next .mcap once the current one holds this many "
             "bytes (0: never; rosbag2's --max-bag-size)", minimum=0, maximum=2 ** 62, read_only=True),
        _own("take_interval", "double", 0.01, "s between batched takes: every message received since the last "
             "take is taken and written at once, so the recorder wakes 100 times a second instead of on every "
             "state beside the controller's answer (0: a callback per message, as rosbag2's recorder)",
             minimum=0.0, maximum=0.5, read_only=True),
        _own("max_bag_duration", "double", 0.0, "split: start the next .mcap once the current one spans this many "
             "seconds of receive time (0: never; rosbag2's --max-bag-duration)", minimum=0.0, maximum=1e9,
             read_only=True),
    ],
}.items()}
