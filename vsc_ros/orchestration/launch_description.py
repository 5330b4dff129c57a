"""Launch descriptions of the vsc_ros scenarios, shared by every ``launch/*.launch.py``.

A scenario is one ROS 2 parameter file, ``<share>/config/<scenario>.yaml``; its ``controller``
parameter picks the controller executable (:data:`vsc_ros.ros.interface.CONTROLLER_NODES`). A scenario runs
the nodes of :func:`vsc_ros.orchestration.plan.run_nodes`, each given that file and then the parameters
:func:`vsc_ros.orchestration.plan.node_parameters` gives it, the same as ``vsc-ros run`` with the same
options: ``plant_sim``, ``trajectory_publisher``, the controller (``tvsc_controller``, ``ivsc_controller``
or ``baseline_controller``), and ``mcap_recorder`` writing ``bag_dir``, unless ``record:=false``.

The plant owns the run: when it exits (its last step done, or an error) the launch shuts down, so the
other nodes get SIGINT and the recorder closes its bag (:func:`scenario_actions`), as ``vsc-ros run``
does.

Usage on a colcon install::

    ros2 launch vsc_ros tvsc_two_link.launch.py [mode:=lockstep|realtime] [record:=true|false] [bag_dir:=DIR]
        [compose:=true|false] [respawn:=false|true] [standby:=false|true] [duration:=S]
    ros2 launch vsc_ros vsc_scenario.launch.py scenario:=ivsc_puma560 [mode:=...] [record:=...] [bag_dir:=...]
    ros2 launch vsc_ros vsc_scenario.launch.py scenario:=/path/to/my_arm.yaml [...]
        [params_file:=FILE] [set:="sliding_mode.beta=[60.0,60.0];duration=2.0"] [manager:=true controllers:=A,B]

``params_file:=`` and ``set:=`` go on top of the scenario file, in that order, checked before any node starts
(:mod:`vsc_ros.orchestration.launch_overrides`); ``controllers:=`` is ``vsc_manager``'s list of loaded laws.

``mode:=realtime`` puts the plant's and the controller's loop threads at SCHED_FIFO (their defaults,
:data:`vsc_ros.runtime.scheduling.DEFAULT_THREAD_PRIORITY`), each on a CPU of its own
(:func:`vsc_ros.runtime.scheduling.default_cpu_affinity`), with locked memory and idle CPUs that poll
(``cpu_dma_latency`` 0); ``plant_priority:=P``, ``controller_priority:=P`` (0: normal scheduling),
``plant_cpu:=N`` / ``controller_cpu:=N`` (-1: any CPU), ``lock_memory:=false`` and ``cpu_dma_latency:=-1`` change
that (:mod:`vsc_ros.orchestration.realtime`; refused by the machine: one warning, normal priority).

``standby:=true`` (realtime, separate processes) adds the hot-standby controller ``<controller>_standby`` (the
same executable under its own node name, :mod:`vsc_ros.core.redundancy`), as ``vsc-ros run --standby``.

``compose:=true`` runs the same nodes composed in one ``vsc_container`` process (one executor); its
per-node values go on its command line (node-name-prefixed ``-p NODE:NAME:=VALUE`` rules). No node gets a
launch_ros parameter dict (launch_ros writes each to a ``/tmp/launch_params_*`` file it never removes), so the
launch leaves no file behind.

The launch files are loaded by path, so they import this module rather than each other. The
``launch`` / ``launch_ros`` imports are inside the functions: this module imports (and its
scenario/file logic is testable) where the launch API is not installed.
"""
from __future__ import annotations

import os
from pathlib import Path

from vsc_ros import scenarios
from vsc_ros.orchestration import launch_overrides, launch_summary, plan, realtime
from vsc_ros.ros import interface
from vsc_ros.ros.interface import CONTAINER, DEFAULT_MODE, MODES, PACKAGE, PLANT_NODE

DEFAULT_RECORD = "true"
DEFAULT_RESPAWN = "false"
#: scenario of ``vsc_scenario.launch.py`` when no ``scenario:=`` is given (paper 000, as ``make run``)
DEFAULT_SCENARIO = "tvsc_two_link"


def available_scenarios() -> list[str]:
    """Scenario names: the ``config/*.yaml`` stems (:func:`vsc_ros.scenarios.scenario_names`)."""
    return scenarios.scenario_names()


def scenario_parameter_file(scenario: str) -> str:
    """Path of ``config/<scenario>.yaml``; ``ScenarioError`` naming the known scenarios if absent."""
    return str(scenarios.scenario_path(scenario))


def default_bag_dir(scenario: str) -> str:
    """:func:`vsc_ros.orchestration.plan.default_bag_dir` under the launch's working directory, absolute (the
    recorder may run elsewhere); a scenario file's bag is named by the file's stem."""
    name = Path(scenario).stem if scenario.endswith((".yaml", ".yml")) or os.sep in scenario else scenario
    return os.path.abspath(plan.default_bag_dir(name))


def _arguments(bag_dir_default: str) -> list:
    from launch.actions import DeclareLaunchArgument

    return [
        DeclareLaunchArgument(
            "mode", default_value=DEFAULT_MODE, choices=list(MODES),
            description="how the graph is paced: lockstep | realtime (the nodes' 'mode' parameter)"),
        DeclareLaunchArgument(
            "record", default_value=DEFAULT_RECORD, choices=["true", "false"],
            description="start mcap_recorder (and make the plant wait for it)"),
        DeclareLaunchArgument(
            "compose", default_value="false", choices=["true", "false"],
            description="true: the nodes composed in one vsc_container process on one executor "
                        "(same node names, topics and parameters); false: one process per node"),
        DeclareLaunchArgument(
            "respawn", default_value=DEFAULT_RESPAWN, choices=["true", "false"],
            description="restart the controller and the trajectory node if they die (as vsc-ros run --respawn; "
                        "separate processes only; in lockstep the plant's command_timeout must outlast the "
                        "restart)"),
        DeclareLaunchArgument(
            "standby", default_value="false", choices=["true", "false"],
            description="a hot-standby controller process beside the primary that takes over when its commands stop "
                        "(as vsc-ros run --standby; mode:=realtime, separate processes)"),
        DeclareLaunchArgument(
            "duration", default_value="",
            description="run length in s, a whole number of control periods (as vsc-ros run --duration); "
                        "empty: the scenario's"),
        DeclareLaunchArgument(
            "manager", default_value="false", choices=["true", "false"],
            description="true: arm, controller and reference in the one-thread vsc_manager (lifecycle node, "
                        "autostarted; as vsc-ros run --manager) instead of plant, trajectory and controller nodes"),
        DeclareLaunchArgument(
            "allow_degraded", default_value="false", choices=["true", "false"],
            description="true: the plant exits 0 for a run that got to its end without being controlled "
                        "throughout (else exit status 3 with one line, as vsc-ros run)"),
        DeclareLaunchArgument(
            "params_file", default_value="",
            description="a ROS 2 parameter file given to every node after the scenario's (rcl: the later value "
                        "wins); checked before any node starts"),
        DeclareLaunchArgument(
            "set", default_value="",
            description="scenario parameters on top, NAME=VALUE separated by ';' (as vsc-ros run --set), e.g. "
                        "set:=\"sliding_mode.beta=[60.0,60.0];duration=2.0\"; an unknown name or a bad value "
                        "fails the launch with one line"),
        DeclareLaunchArgument(
            "controllers", default_value="",
            description="manager:=true: the controllers vsc_manager loads, comma-separated (its 'controllers' "
                        "parameter; the scenario's is always loaded), so that `ros2 param set /vsc_manager "
                        "active_controller NAME` can switch to them"),
        *realtime.launch_arguments(),
        DeclareLaunchArgument(
            "bag_dir", default_value=bag_dir_default,
            description="bag directory mcap_recorder creates (must not exist or be empty)"
                        + ("" if bag_dir_default else "; empty: runs/<scenario>-<time> under the cwd")),
    ]


def run_parameters(scenario: str, mode: str = DEFAULT_MODE, record: bool = True, bag_dir: str | None = None,
                   respawn: bool = False, duration: str = "", manager: bool = False,
                   allow_degraded: bool = False, standby: bool = False, compose: bool = False,
                   params_file: str = "", assignments=(), controllers: str = "",
                   scheduling: dict | None = None) -> tuple[list[str], dict[str, dict]]:
    """(the ROS arguments every node process gets first, node -> its run parameters
    (:func:`vsc_ros.orchestration.plan.node_parameters`)): the scenario file and ``params_file``; the ``set:=``
    values and ``duration`` are among the run parameters of every node but the recorder (:func:`ros_arguments`
    puts them after the files).

    ``params_file``, ``assignments`` (``NAME=VALUE``, as ``vsc-ros run --set``) and ``duration`` (s, as text;
    empty: the scenario's) are checked on the merged scenario as ``vsc-ros run`` checks its options
    (``ScenarioError``, one line: an unknown name, a bad value, no whole number of control periods); the
    controller executable is the merged scenario's. ``duration`` goes to every node that declares the scenario's
    parameters, as ``vsc-ros run`` writes it into their parameter file. ``standby``: the hot-standby controller
    too (``ScenarioError`` in lockstep, composed or with the manager). ``controllers`` (comma-separated, with
    ``manager``): ``vsc_manager``'s ``controllers``. ``scheduling``: the loop nodes' (``plant_priority:=``,
    ``controller_priority:=``, ``lock_memory:=``; :func:`vsc_ros.orchestration.realtime.launch_scheduling`).
    """
    parameter_file = scenario_parameter_file(scenario)
    if duration:
        assignments = [*assignments, f"duration={duration}"]
    loaded, changed = launch_overrides.effective_scenario(parameter_file, params_file, assignments)
    if controllers and not manager:
        raise scenarios.ScenarioError("controllers:= is vsc_manager's: it needs manager:=true")
    try:
        if standby:
            plan.check_standby(mode, compose, manager)
        per_node = plan.node_parameters(
            loaded["controller"], mode, (bag_dir or default_bag_dir(scenario)) if record else None, respawn=respawn,
            manager=({"controllers": launch_overrides.manager_controllers(controllers, loaded["controller"])}
                     if controllers else {}) if manager else None,
            allow_degraded=allow_degraded, standby=standby, compose=compose, scheduling=scheduling)
    except ValueError as error:
        if isinstance(error, scenarios.ScenarioError):
            raise
        raise scenarios.ScenarioError(f"standby:=true: {error}" if standby else str(error)) from None
    # node-prefixed rules, as the run parameters: rcl (Jazzy) let a second --params-file beat a later global
    # ``-p NAME:=[...]`` array rule (measured: rclpy.init with both files, the rule's array lost)
    for name, values in per_node.items():
        if interface.spec_of(name).role != "recorder":
            values.update(changed)
    leading = ["--params-file", parameter_file, *(["--params-file", os.path.abspath(params_file)] if params_file
                                                  else [])]
    return leading, per_node


def scenario_nodes(scenario: str, mode: str = DEFAULT_MODE, record: bool = True, bag_dir: str | None = None,
                   respawn: bool = False, duration: str = "", manager: bool = False,
                   allow_degraded: bool = False, standby: bool = False, **layers) -> list:
    """The ``launch_ros`` Node actions of one scenario in the node table's start order, the plant last.

    Every node gets the scenario file, then its run parameters from :func:`run_parameters`
    (:func:`ros_arguments`), the very values ``vsc-ros run`` gives it (``mode`` only to the nodes that declare it;
    ``use_sim_time`` only in lockstep, where the plant publishes ``/clock``). ``layers``: :func:`run_parameters`'s
    ``params_file``, ``assignments`` and ``controllers``.
    """
    from launch_ros.actions import Node

    parameter_file, per_node = run_parameters(scenario, mode, record, bag_dir, respawn, duration, manager,
                                              allow_degraded, standby, **layers)
    restarted = set(plan.respawnable(per_node)) if respawn else set()
    # separate processes in realtime on loopback UDP, as vsc-ros run's (plan.transport_environment; the
    # shipped profile: nothing written at launch)
    environment = {**plan.transport_environment(respawn, standby, realtime_separate=mode == "realtime" and not manager),
                   **launch_summary.protocol_environment(per_node.get(interface.RECORDER_NODE, {}).get("bag_dir"))}
    # a standby runs its primary's executable under its own name (launch_ros remaps __node)
    return [Node(package=PACKAGE, executable=interface.spec_of(name).executable, name=name, output="screen",
                 ros_arguments=ros_arguments(parameter_file, {name: values}), respawn=name in restarted,
                 additional_env=environment or None)
            for name, values in per_node.items()]


def _ends_the_launch(process) -> object:
    """The handler that shuts the launch down when ``process`` (the plant, or the container) exits."""
    from launch.actions import RegisterEventHandler, Shutdown
    from launch.event_handlers import OnProcessExit

    return RegisterEventHandler(OnProcessExit(
        target_action=process, on_exit=[Shutdown(reason=f"{PLANT_NODE} finished the run (or failed): "
                                                         f"stopping the other nodes, closing the bag")]))


def scenario_actions(scenario: str, mode: str = DEFAULT_MODE, record: bool = True, bag_dir: str | None = None,
                     respawn: bool = False, duration: str = "", manager: bool = False,
                     allow_degraded: bool = False, standby: bool = False, **layers) -> list:
    """The nodes of :func:`scenario_nodes` and the handler that ends the launch when the plant (or the
    manager) exits."""
    nodes = scenario_nodes(scenario, mode, record, bag_dir, respawn, duration, manager, allow_degraded, standby,
                           **layers)
    plant = nodes[-1]  # the node table starts the plant (the manager) last
    # the recorder is first: the run's summary once it has closed the bag
    summary = [launch_summary.summary_handler(nodes[0], bag_dir or default_bag_dir(scenario))] if record else []
    return [*nodes, _ends_the_launch(plant), *summary]


def node_parameter_rules(per_node: dict[str, dict]) -> list[str]:
    """``per_node`` (node -> {parameter: value}) as rcl command-line rules, ``-p NODE:NAME:=VALUE`` each.

    rcl applies a rule with a node-name prefix to that node only (in a process of several nodes too), and
    reads VALUE as YAML, as a parameter file's value.
    """
    import yaml

    rules = []
    for node, values in per_node.items():
        for name, value in values.items():
            text = yaml.safe_dump(value, default_flow_style=True, width=float("inf")).strip()
            text = text.removesuffix("...").strip()   # a scalar's end-of-document marker
            rules += ["-p", f"{node}:{name}:={text}"]
    return rules


def ros_arguments(leading, per_node: dict[str, dict]) -> list[str]:
    """The ROS arguments of a node process: ``leading`` (a scenario file's path, or :func:`run_parameters`'s
    files and rules), then the run parameters of its nodes.

    rcl lets the later of two values of a parameter win, so the run parameters (a ``duration:=`` among
    them) come after the files. As command-line rules rather than launch_ros
    ``parameters`` dicts, which launch_ros writes to ``/tmp/launch_params_*`` files that nobody removes: this
    launch leaves no file.
    """
    leading = ["--params-file", leading] if isinstance(leading, str) else list(leading)
    return [*leading, *node_parameter_rules(per_node)]


def composed_actions(scenario: str, mode: str, record: bool, bag_dir: str, respawn: bool = False,
                     duration: str = "", manager: bool = False, allow_degraded: bool = False,
                     standby: bool = False, **layers) -> list:
    """The scenario's nodes composed in one ``vsc_container`` process, and the handler that ends the launch.

    A node refuses a parameter it does not declare, so the per-node values (``mode`` for plant and
    controller, the recorder's ``bag_dir``, ...) go as node-name-prefixed rules (:func:`ros_arguments`). ``respawn``
    gives the plant the same command timeout as ``vsc-ros run --compose --respawn``; the container itself
    holds the plant and is never restarted.
    """
    from launch_ros.actions import Node

    parameter_file, per_node = run_parameters(scenario, mode, record, bag_dir, respawn, duration, manager,
                                              allow_degraded, standby, compose=True, **layers)
    bag = per_node.get(interface.RECORDER_NODE, {}).get("bag_dir")
    container = Node(package=PACKAGE, executable=CONTAINER.executable, arguments=list(per_node), output="screen",
                     ros_arguments=ros_arguments(parameter_file, per_node),
                     additional_env=launch_summary.protocol_environment(bag) or None)
    return [container, _ends_the_launch(container), *([launch_summary.summary_handler(container, bag)] if bag else [])]


def _actions_from_context(context, scenario: str | None = None) -> list:
    """Separate nodes or the composed process, per the ``compose`` launch argument."""
    from launch.substitutions import LaunchConfiguration

    scenario = scenario or LaunchConfiguration("scenario").perform(context)
    bag_dir = LaunchConfiguration("bag_dir").perform(context) or default_bag_dir(scenario)
    mode = LaunchConfiguration("mode").perform(context)
    record = LaunchConfiguration("record").perform(context) == "true"
    respawn = LaunchConfiguration("respawn").perform(context) == "true"
    duration = LaunchConfiguration("duration").perform(context).strip()
    manager = LaunchConfiguration("manager").perform(context) == "true"
    allowed = LaunchConfiguration("allow_degraded").perform(context) == "true"
    standby = LaunchConfiguration("standby").perform(context) == "true"
    layers = {"params_file": LaunchConfiguration("params_file").perform(context).strip(),
              "assignments": launch_overrides.split_assignments(LaunchConfiguration("set").perform(context)),
              "controllers": LaunchConfiguration("controllers").perform(context).strip()}
    try:
        names = (*realtime.LAUNCH_ARGUMENTS, *realtime.AFFINITY_ARGUMENTS, "lock_memory", "cpu_dma_latency")
        layers["scheduling"] = realtime.launch_scheduling(
            {name: LaunchConfiguration(name).perform(context) for name in names}, mode)
    except ValueError as error:
        raise scenarios.ScenarioError(str(error)) from None
    if LaunchConfiguration("compose").perform(context) == "true":
        return composed_actions(scenario, mode, record, bag_dir, respawn, duration, manager, allowed, standby,
                                **layers)
    return scenario_actions(scenario, mode, record, bag_dir, respawn, duration, manager, allowed, standby, **layers)


def scenario_launch_description(scenario: str):
    """LaunchDescription of one fixed scenario (the per-scenario ``launch/<scenario>.launch.py``)."""
    from launch.actions import OpaqueFunction

    from launch import LaunchDescription

    scenario_parameter_file(scenario)  # an unknown scenario fails before anything is declared
    # the nodes are made when the arguments are known: ``compose`` picks separate processes or one
    return LaunchDescription([*_arguments(default_bag_dir(scenario)),
                              OpaqueFunction(function=_actions_from_context, kwargs={"scenario": scenario})])


def any_scenario_launch_description():
    """LaunchDescription with a ``scenario`` argument (``launch/vsc_scenario.launch.py``).

    The controller executable depends on the scenario's file, so the nodes are made when the
    argument is known, in an OpaqueFunction.
    """
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    from launch import LaunchDescription

    return LaunchDescription([
        DeclareLaunchArgument(
            "scenario", default_value=DEFAULT_SCENARIO,
            description="a shipped scenario's name (" + ", ".join(available_scenarios()) + ") or the path of a "
                        "scenario file of your own (any controller registered under vsc_ros.controllers)"),
        *_arguments(""),
        OpaqueFunction(function=_actions_from_context),
    ])
