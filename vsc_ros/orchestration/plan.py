"""What one run starts: its nodes, in start order, and the parameters each gets on top of the scenario file.

One definition for every way a run is started: ``vsc-ros run`` (:mod:`vsc_ros.orchestration.bringup`) and
``ros2 launch`` (:mod:`vsc_ros.orchestration.launch_description`), separate processes or composed, either
mode. A difference between them would be a run that behaves differently depending on how it was started.

Per mode: lockstep puts every node but the recorder on the plant's simulated time (``use_sim_time``; the
plant publishes ``/clock``); realtime puts every node on wall time and nothing publishes ``/clock``.
"""
from __future__ import annotations

import os

from datetime import datetime
from pathlib import Path

from vsc_ros.ros import interface
from vsc_ros.ros.node_parameters import SCHEDULING
from vsc_ros.runtime.scheduling import AUTO_PRIORITY, default_cpu_affinity, resolve_priority

#: ``signals_every`` of the controller per mode: every sample in lockstep (the papers' figures), every
#: 10th in realtime (at 1 kHz a signals message per sample costs as much as the loop's own messages)
SIGNALS_EVERY = {"lockstep": 1, "realtime": 10}
#: the plant's ``clock_every`` (lockstep): /clock every 10th sample
CLOCK_EVERY = 10
#: plant_sim's ``command_timeout`` in a run: realtime, zero effort after this long without a command;
#: lockstep, an error (with ``respawn``: ``RESPAWN_COMMAND_TIMEOUT_S``, time for a restarted node)
PLANT_COMMAND_TIMEOUT_S = 2.0
RESPAWN_COMMAND_TIMEOUT_S = 30.0
#: restarts of one node in a run with ``respawn`` (then its death ends the run, as launch's respawn would not)
MAX_RESTARTS = 3
#: the nodes ``respawn`` restarts
RESPAWNABLE_ROLES = ("controller", "trajectory")


def default_bag_dir(scenario: str) -> Path:
    """``runs/<scenario>-<YYYYmmdd-HHMMSS>`` (relative to the working directory): a run's directory."""
    return Path("runs") / f"{scenario}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"


def check_mode(mode: str) -> str:
    if mode not in interface.MODES:
        raise ValueError(f"mode must be one of {', '.join(interface.MODES)}, got {mode!r}")
    return mode


def run_nodes(controller: str, record: bool, manager: bool = False) -> list[str]:
    """The executables of a run of ``controller`` (a scenario's ``controller``), in the node table's start
    order (the recorder first, the plant last); ``manager``: the one-thread ``vsc_manager`` (and the
    recorder) instead of plant, trajectory and controller nodes."""
    if controller not in interface.CONTROLLER_NODES:
        raise ValueError(f"unknown controller {controller!r} (known: {', '.join(sorted(interface.CONTROLLER_NODES))})")
    chosen = interface.CONTROLLER_NODES[controller]
    if manager:
        return [spec.executable for spec in interface.NODES
                if spec.role == "manager" or (record and spec.role == "recorder")]
    return [spec.executable for spec in interface.NODES if spec.role != "manager"
            and (spec.role != "controller" or spec.executable == chosen) and (record or spec.role != "recorder")]


def recorded_topics(mode: str, controller_node: str, signals_every: int, clock_every: int) -> list[str]:
    """What the graph of one run publishes (the recorder records, and waits for, exactly these)."""
    names = [interface.JOINT_STATES, interface.REFERENCE, interface.EFFORT_COMMAND, interface.APPLIED_EFFORT,
             interface.RUN_INFO, interface.DIAGNOSTICS, interface.ROBOT_DESCRIPTION, interface.PARAMETER_EVENTS]
    if signals_every:
        names.append(interface.signals_topic(controller_node))
    if mode == "lockstep" and clock_every:
        names.append(interface.CLOCK)
    return names


def manager_topics(signals_every: int) -> list[str]:
    """What ``vsc_manager`` publishes in a run (the recorder records, and waits for, exactly these)."""
    names = [interface.JOINT_STATES, interface.REFERENCE, interface.EFFORT_COMMAND, interface.APPLIED_EFFORT,
             interface.RUN_INFO, interface.DIAGNOSTICS, interface.PARAMETER_EVENTS,
             f"{interface.MANAGER_NODE}/switches", interface.ROBOT_DESCRIPTION]
    if signals_every:
        names.append(interface.signals_topic(interface.MANAGER_NODE))
    return names


#: the loop nodes' scheduling in realtime runs unless asked otherwise (measured: docs/measurements/README.md)
DEFAULT_SCHEDULING: dict[str, dict] = {}
#: the recorder's niceness in realtime runs of separate processes: on 2 cores it woke with the controller on
#: every state and took the CPU the answer needed (measured: docs/measurements/README.md; composed, one process: nothing
#: to set apart). Not the trajectory node's: its reference is the controller's input, and at nice 10 beside
#: other busy processes it fell behind its horizon (docs/measurements/README.md, "Incidents behind the code");
#: it costs 0.08 core
BACKGROUND_NICE = 10


#: the recorder's ``thread_priority`` in realtime runs of separate processes (-1: its default,
#: vsc_ros.runtime.scheduling.DEFAULT_THREAD_PRIORITY; measured: docs/measurements/2026-12-24-scheduling.md)
RECORDER_PRIORITY = -1


def check_standby(mode: str, compose: bool = False, manager: bool = False) -> None:
    """ValueError (one line) unless a hot standby can run: realtime, separate processes, no manager."""
    if mode != "realtime":
        raise ValueError("a hot standby needs --mode realtime (mode:=realtime): in lockstep the plant waits for "
                         "each command, so a missing one never shows")
    if compose:
        raise ValueError("a hot standby needs separate processes (not --compose / compose:=true): in one process "
                         "it would die with its primary")
    if manager:
        raise ValueError("a hot standby is a second controller process: not with --manager / manager:=true")


def node_parameters(controller: str, mode: str, bag_dir: str | None, respawn: bool = False,
                    start_timeout: float = 30.0, progress: bool = False,
                    recorder_parameters: dict | None = None, on_command_timeout: str | None = None,
                    manager: dict | None = None, allow_degraded: bool = False,
                    standby: bool = False, scheduling: dict | None = None,
                    compose: bool = False) -> dict[str, dict]:
    """executable -> its run parameters (beyond the scenario file), in start order; ``bag_dir`` None: no recorder.

    ``progress``: the plant prints its progress (``vsc-ros run`` shows it); ``recorder_parameters``: more of
    ``mcap_recorder`` (``max_bag_size``, ``max_bag_duration``); ``on_command_timeout``: the plant's
    (zero | hold | brake; default brake with ``respawn`` or ``standby``, else zero); ``manager``: run ``vsc_manager``
    instead of the separate graph, with these of its parameters (``controllers``, ``switch_schedule``);
    ``allow_degraded``: the plant exits 0 even when the run was degraded (``vsc-ros run`` judges the run
    from its bag itself; ``ros2 launch ... allow_degraded:=true``); ``standby``: a hot-standby controller
    ``<controller>_standby`` (the same executable, :func:`vsc_ros.ros.interface.standby_name`) right after
    the primary, the pair's roles per :mod:`vsc_ros.core.redundancy` (ValueError: not in lockstep, not with
    ``manager``); ``scheduling``: role (``plant``,
    ``controller``) -> its ``thread_priority`` / ``cpu_affinity`` / ``lock_memory`` (``vsc-ros run
    --realtime-priority / --cpu-affinity / --lock-memory``; :data:`DEFAULT_SCHEDULING` otherwise); ``compose``:
    the nodes share one process (then no :data:`BACKGROUND_NICE` for the recorder).
    """
    if standby:
        check_standby(mode, manager=manager is not None)
    if manager is not None:
        return _manager_parameters(controller, mode, bag_dir, start_timeout, progress, recorder_parameters, manager)
    check_mode(mode)
    record = bag_dir is not None
    controller_node = interface.CONTROLLER_NODES.get(controller)
    sim_time = mode == "lockstep"
    signals_every = SIGNALS_EVERY[mode]
    by_role = {
        "controller": {"mode": mode, "use_sim_time": sim_time, "command_interface": "stamped",
                       "signals_every": signals_every,
                       # a run that must outlive a death holds the reference's end while the trajectory node is
                       # gone (about 2 s with its restart): with zero effort the arm falls meanwhile
                       # (docs/measurements/README.md, "Incidents behind the code")
                       **({"stale_action": "hold"} if respawn or standby else {})},
        "trajectory": {"use_sim_time": sim_time},
        # the plant makes the time: on wall time in both modes
        "plant": {"mode": mode, "wait_for_recorder": record, "start_timeout": start_timeout,
                  "progress": progress, "clock_every": CLOCK_EVERY, "use_sim_time": False,
                  "command_timeout": (RESPAWN_COMMAND_TIMEOUT_S if respawn and mode == "lockstep"
                                      else PLANT_COMMAND_TIMEOUT_S),
                  "respawn_allowance": MAX_RESTARTS if respawn else 0,
                  # a restart takes longer than the command timeout: hold the arm meanwhile (issue 21); a pair
                  # too: the plant's own loop can stall after a SIGKILL and catch up on a held effort
                  # (docs/measurements/README.md, "Incidents behind the code")
                  "on_command_timeout": on_command_timeout or ("brake" if respawn or standby else "zero"),
                  "allow_degraded": allow_degraded, **({"standby": True} if standby else {})},
        # on wall time: its readiness timer must tick before the first /clock (the plant waits for it)
        "recorder": {"bag_dir": str(bag_dir), "controller": controller, "use_sim_time": False,
                     "topics": recorded_topics(mode, controller_node, signals_every, CLOCK_EVERY),
                     **({"command_publishers": 2} if standby else {}), **(recorder_parameters or {})},
    }
    for role, values in (DEFAULT_SCHEDULING if scheduling is None else scheduling).items():
        unknown = set(values) - set(SCHEDULING)
        if role not in ("plant", "controller") or unknown:
            raise ValueError(f"scheduling: {role} {sorted(unknown)}: only the plant's and the controller's "
                             f"{', '.join(SCHEDULING)}")
        if mode == "realtime":   # lockstep waits for every command: no deadline to schedule for
            by_role[role].update(values)
    if mode == "realtime" and not compose and not standby:
        for role, cpu in default_cpu_affinity().items():   # each loop node on a CPU of its own, unless told
            by_role[role].setdefault("cpu_affinity", cpu)
    if mode == "realtime" and not compose:
        by_role["recorder"]["nice"] = BACKGROUND_NICE
        # taking at a FIFO priority below the loop's: beside busy processes a normal one lost messages; never
        # above a loop node (one at normal scheduling, or below it)
        loop = [resolve_priority(by_role[role].get("thread_priority", AUTO_PRIORITY), role)
                for role in ("plant", "controller")]
        if min(loop) > resolve_priority(RECORDER_PRIORITY, "recorder"):
            by_role["recorder"]["thread_priority"] = RECORDER_PRIORITY
    for role in ("controller", "trajectory", "recorder"):   # the run's starter stops them, the recorder last
        by_role[role]["exit_with_plant"] = False
    per_node = {}
    for name in run_nodes(controller, record):
        per_node[name] = dict(by_role[interface.NODE[name].role])
        if standby and name == controller_node:
            per_node[name]["redundancy"] = "primary"
            per_node[interface.standby_name(name)] = {**per_node[name], "redundancy": "standby"}
    return per_node


def _manager_parameters(controller, mode, bag_dir, start_timeout, progress, recorder_parameters, manager):
    check_mode(mode)
    signals_every = SIGNALS_EVERY[mode]
    parameters = {interface.MANAGER_NODE: {
        "mode": mode, "autostart": True, "wait_for_recorder": bag_dir is not None, "start_timeout": start_timeout,
        "progress": progress, "signals_every": signals_every, "use_sim_time": False, **manager}}
    if bag_dir is None:
        return parameters
    return {interface.RECORDER_NODE: {"bag_dir": str(bag_dir), "controller": controller, "use_sim_time": False,
                                      "exit_with_plant": False,
                                      "topics": manager_topics(signals_every), **(recorder_parameters or {})},
            **parameters}


#: A Fast DDS participant profile (the default one of every participant that loads it): UDPv4 alone, on the
#: loopback interface alone. What ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` means, without shared memory.
#: And two timings a restarted node waits on, both Fast DDS's 3 s by default. A late joiner in a running
#: ``--respawn`` graph (15 tries each, ``docs/measurements/late_joiner.py``; process start to its first
#: /joint_states):
#: 0.29-3.41 s as shipped by Fast DDS (it met the plant's participant only 2.1-3.3 s after its start in 4 of 15,
#: at the plant's next announcement); 0.44-1.13 s with every participant announcing itself each 0.25 s (met
#: <= 0.61 s in 15 of 15), the first state 0.3-0.6 s after it had matched the plant's writer (a reliable reader
#: takes a writer's samples from its first heartbeat on); 0.32-0.66 s with a heartbeat each 0.1 s too (first
#: state <= 0.09 s after the match). Cost: a few hundred small packets a second. Only this profile has them:
#: a run on another discovery range keeps Fast DDS's timings.
#: the Fast DDS profile of :func:`transport_environment`, shipped as package data (``ros2 launch`` points at this
#: file: nothing written at launch); ``vsc-ros run`` copies it into its run's ``log/``
LOOPBACK_UDP_PROFILE_FILE = Path(__file__).with_name("fastdds_udpv4_loopback.xml")
LOOPBACK_UDP_PROFILE = LOOPBACK_UDP_PROFILE_FILE.read_text()
#: the variables by which a user chooses Fast DDS's transports; a run leaves them alone
USER_TRANSPORT_VARIABLES = ("FASTDDS_BUILTIN_TRANSPORTS", "FASTRTPS_DEFAULT_PROFILES_FILE",
                            "FASTDDS_DEFAULT_PROFILES_FILE")


def loopback_udp_profile(directory: Path) -> Path:
    """:data:`LOOPBACK_UDP_PROFILE` as a file in ``directory`` (written if it is not there already)."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / "fastdds_udpv4_loopback.xml"
    if not path.exists() or path.read_text() != LOOPBACK_UDP_PROFILE:
        partial = path.with_name(f".{path.name}.{os.getpid()}")
        partial.write_text(LOOPBACK_UDP_PROFILE)
        partial.replace(path)   # atomic: a node starting meanwhile never reads half a profile
    return path


def transport_environment(respawn: bool, standby: bool, environ=None, profile_dir: Path | None = None,
                          realtime_separate: bool = False) -> dict[str, str]:
    """Environment variables for the nodes of a run that must outlive a node's death (``respawn``,
    ``standby``) or that runs its 1 kHz loop across processes in real time (``realtime_separate``: ``vsc-ros run
    --mode realtime`` or ``ros2 launch ... mode:=realtime``, neither composed nor the manager): Fast DDS on UDP alone,
    unless the user chose its transports (:data:`USER_TRANSPORT_VARIABLES`; ``FASTDDS_BUILTIN_TRANSPORTS=DEFAULT``
    gives Fast DDS's own, shared memory included).

    Why, a death: on Fast DDS's shared-memory transport a SIGKILLed node leaves its port in shared memory, and a
    writer that delivers to it waits for the dead reader (the port's health check, ``healthy_check_timeout_ms``
    1,000 ms): after a controller's SIGKILL the plant's main thread, or the surviving controller's, sat in a
    futex for 1.0 s (``/proc/PID/task/PID/stack``; ``docs/measurements/kill_stacks.py``), 1,001-2,241 periods
    without a command.

    Why, real time: a write into another process's shared-memory port takes that port's interprocess mutex
    (boost's, without priority inheritance), which every process writing to that reader takes too. A
    normal-priority thread holding it when other work preempts it holds the plant's SCHED_FIFO loop thread with
    it: perf stacks of a run beside two busy loops, 61 waits in ``interprocess_mutex::lock`` under
    ``SharedMemManager::Port::try_push`` in 6 s, up to 5.4 ms, none on UDP; interleaved runs, fresh periods
    93.7-98.8 % on shared memory against 96.3-99.5 % on UDP, 6 of 6 pairs (docs/measurements/2026-12-25-misses.md).

    How, per discovery range (``ROS_AUTOMATIC_DISCOVERY_RANGE`` of ``environ``):

    * ``LOCALHOST`` (what ``vsc-ros run`` gives every graph): rmw_fastrtps 8.4 then builds its own transports,
      UDP on the loopback *and shared memory*, and ignores ``FASTDDS_BUILTIN_TRANSPORTS`` (measured: the
      processes of such a "UDP" run mapped ``/dev/shm/fastrtps_*``). So the range becomes ``SUBNET`` and the
      transports come from :data:`LOOPBACK_UDP_PROFILE_FILE` (a copy in ``profile_dir`` if given): UDPv4 on 127.0.0.1
      alone, still this host alone; nodes started with ``LOCALHOST`` elsewhere (``ros2 topic echo``) meet it
      over loopback UDP.
    * any other range: ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``, which Fast DDS honours there (``SUBNET``: two hosts).
    """
    environ = os.environ if environ is None else environ
    if not (respawn or standby or realtime_separate) or any(environ.get(name) for name in USER_TRANSPORT_VARIABLES):
        return {}
    localhost = (environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST"
                 or (not environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") and environ.get("ROS_LOCALHOST_ONLY") == "1"))
    if not localhost:
        return {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
    # launch: the shipped file (nothing written); vsc-ros run: a copy in its log/, the profile the run ran with
    path = LOOPBACK_UDP_PROFILE_FILE if profile_dir is None else loopback_udp_profile(profile_dir)
    return {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "FASTRTPS_DEFAULT_PROFILES_FILE": str(path)}


def respawnable(names) -> list[str]:
    return [name for name in names if interface.spec_of(name).role in RESPAWNABLE_ROLES]


def controller_pair(names) -> list[str]:
    """The controllers of a run with a hot standby (primary and standby), else [] (one controller)."""
    controllers = [name for name in names if interface.spec_of(name).role == "controller"]
    return controllers if len(controllers) > 1 else []
