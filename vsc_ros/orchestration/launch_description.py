"""Launch descriptions of the vsc_ros scenarios, shared by every ``launch/*.launch.py``.

A scenario is one ROS 2 parameter file, ``<share>/config/<scenario>.yaml``; its ``controller``
parameter picks the controller executable (:data:`vsc_ros.ros.interface.CONTROLLER_NODES`). A scenario runs
four nodes, each given that file (plant and controller also the ``mode`` launch argument):

* ``plant_sim``, ``trajectory_publisher``, the controller (``tvsc_controller``, ``ivsc_controller``
  or ``baseline_controller``), with ``use_sim_time: true`` (the plant publishes ``/clock``), and
* ``mcap_recorder`` (on wall time, see :func:`scenario_nodes`) writing ``bag_dir``, unless
  ``record:=false``.

The plant owns the run: when it exits (its last step done, or an error) the launch shuts down, so the
other nodes get SIGINT and the recorder closes its bag (:func:`scenario_actions`), as ``vsc-ros run``
does.

Usage on a colcon install::

    ros2 launch vsc_ros tvsc_two_link.launch.py [mode:=lockstep|realtime] [record:=true|false] [bag_dir:=DIR]
        [compose:=true|false] [respawn:=false|true]
    ros2 launch vsc_ros vsc_scenario.launch.py scenario:=ivsc_puma560 [mode:=...] [record:=...] [bag_dir:=...]

``compose:=true`` runs the same nodes composed in one ``vsc_container`` process (one executor).

The launch files are loaded by path, so they import this module rather than each other. The
``launch`` / ``launch_ros`` imports are inside the functions: this module imports (and its
scenario/file logic is testable) where the launch API is not installed.
"""
from __future__ import annotations

import os
from datetime import datetime

from vsc_ros.ros.interface import CONTROLLER_NODES, PLANT_NODE, RECORDER_NODE, TRAJECTORY_NODE

#: the executable that composes nodes in one process (vsc_ros/nodes/container.py)
CONTAINER = "vsc_container"

PACKAGE = "vsc_ros"
#: values of the ``mode`` launch argument (the nodes' ``mode`` parameter)
MODES = ("lockstep", "realtime")
DEFAULT_MODE = "lockstep"
DEFAULT_RECORD = "true"
DEFAULT_RESPAWN = "false"
#: scenario of ``vsc_scenario.launch.py`` when no ``scenario:=`` is given (paper 000, as ``make run``)
DEFAULT_SCENARIO = "tvsc_two_link"


def share_directory() -> str:
    """``share/vsc_ros`` of the install (via the ament index)."""
    from ament_index_python.packages import get_package_share_directory

    return get_package_share_directory(PACKAGE)


def available_scenarios(share: str | None = None) -> list[str]:
    """Scenario names: the ``config/*.yaml`` stems of the install, sorted."""
    config = os.path.join(share or share_directory(), "config")
    return sorted(name[: -len(".yaml")] for name in os.listdir(config) if name.endswith(".yaml"))


def scenario_parameter_file(scenario: str, share: str | None = None) -> str:
    """Path of ``config/<scenario>.yaml``; ``FileNotFoundError`` naming the known scenarios if absent."""
    share = share or share_directory()
    path = os.path.join(share, "config", f"{scenario}.yaml")
    if not os.path.isfile(path):
        raise FileNotFoundError(
            f"no parameter file for scenario {scenario!r}: {path} "
            f"(known: {', '.join(available_scenarios(share))})")
    return path


def controller_executable(parameter_file: str) -> str:
    """Controller executable of a scenario file, from its ``controller`` parameter."""
    import yaml

    with open(parameter_file, encoding="utf-8") as stream:
        document = yaml.safe_load(stream) or {}
    controllers = {params["controller"] for params in
                   (section.get("ros__parameters", {}) for section in document.values()
                    if isinstance(section, dict))
                   if "controller" in params}
    if len(controllers) != 1:
        raise ValueError(f"{parameter_file}: expected one 'controller' parameter, found {sorted(controllers)}")
    controller = controllers.pop()
    try:
        return CONTROLLER_NODES[controller]
    except KeyError:
        raise ValueError(f"{parameter_file}: unknown controller {controller!r} "
                         f"(known: {', '.join(sorted(CONTROLLER_NODES))})") from None


def default_bag_dir(scenario: str) -> str:
    """``<cwd>/runs/<scenario>-<YYYYmmdd-HHMMSS>``, as ``vsc-ros run`` names a run's bag."""
    return os.path.abspath(os.path.join("runs", f"{scenario}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"))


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
            "bag_dir", default_value=bag_dir_default,
            description="bag directory mcap_recorder creates (must not exist or be empty)"
                        + ("" if bag_dir_default else "; empty: runs/<scenario>-<time> under the cwd")),
    ]


def scenario_nodes(scenario: str, bag_dir=None) -> list:
    """The ``launch_ros`` Node actions of one scenario, the plant first (needs the launch API).

    Every node gets the scenario file, then ``use_sim_time``; the plant and the controller ``mode``
    (the others do not declare it, and a node refuses a parameter it does not know), the plant also
    ``wait_for_recorder := record``, the recorder ``bag_dir``. The recorder runs on wall time
    (``use_sim_time: false``): its readiness timer is on the node clock, which under sim time does
    not tick before the first ``/clock``, and the plant publishes none before the recorder is ready.
    """
    from launch.conditions import IfCondition
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    parameter_file = scenario_parameter_file(scenario)
    controller = controller_executable(parameter_file)
    record = LaunchConfiguration("record")

    def node(executable: str, use_sim_time: bool = True, extra: dict | None = None, **kwargs):
        overrides = {"use_sim_time": use_sim_time, **(extra or {})}
        return Node(package=PACKAGE, executable=executable, name=executable, output="screen",
                    parameters=[parameter_file, overrides], **kwargs)

    mode = LaunchConfiguration("mode")  # only for the nodes that declare it: the others refuse it
    respawn = LaunchConfiguration("respawn")
    return [
        node(PLANT_NODE, extra={"mode": mode, "wait_for_recorder": record}),
        node(TRAJECTORY_NODE, respawn=respawn),
        node(controller, extra={"mode": mode}, respawn=respawn),
        node(RECORDER_NODE, use_sim_time=False,
             extra={"bag_dir": bag_dir if bag_dir is not None else LaunchConfiguration("bag_dir")},
             condition=IfCondition(record)),
    ]


def _ends_the_launch(process) -> object:
    """The handler that shuts the launch down when ``process`` (the plant, or the container) exits."""
    from launch.actions import RegisterEventHandler, Shutdown
    from launch.event_handlers import OnProcessExit

    return RegisterEventHandler(OnProcessExit(
        target_action=process, on_exit=[Shutdown(reason=f"{PLANT_NODE} finished the run (or failed): "
                                                         f"stopping the other nodes, closing the bag")]))


def scenario_actions(scenario: str, bag_dir=None) -> list:
    """The nodes of :func:`scenario_nodes` and the handler that ends the launch when the plant exits."""
    nodes = scenario_nodes(scenario, bag_dir)
    plant = nodes[0]  # scenario_nodes puts the plant first
    return [*nodes, _ends_the_launch(plant)]


def composed_actions(scenario: str, mode: str, record: bool, bag_dir: str) -> list:
    """The scenario's nodes composed in one ``vsc_container`` process, and the handler that ends the launch.

    A parameter dict of launch_ros goes to every node of a process (``/**``), and a node refuses a
    parameter it does not declare, so the per-node values (``mode`` for plant and controller, the
    recorder's ``bag_dir``, ...) go into per-node sections of a parameter file written here.
    """
    import tempfile

    import yaml
    from launch_ros.actions import Node

    parameter_file = scenario_parameter_file(scenario)
    controller = controller_executable(parameter_file)
    per_node = {PLANT_NODE: {"use_sim_time": True, "mode": mode, "wait_for_recorder": record},
                TRAJECTORY_NODE: {"use_sim_time": True},
                controller: {"use_sim_time": True, "mode": mode}}
    if record:
        per_node[RECORDER_NODE] = {"use_sim_time": False, "bag_dir": bag_dir}
    sections = tempfile.NamedTemporaryFile("w", prefix=f"vsc_container-{scenario}-", suffix=".yaml", delete=False)
    with sections:
        yaml.safe_dump({node: {"ros__parameters": values} for node, values in per_node.items()}, sections)
    container = Node(package=PACKAGE, executable=CONTAINER, arguments=list(per_node), output="screen",
                     parameters=[parameter_file, sections.name])
    return [container, _ends_the_launch(container)]


def _actions_from_context(context, scenario: str | None = None) -> list:
    """Separate nodes or the composed process, per the ``compose`` launch argument."""
    from launch.substitutions import LaunchConfiguration

    scenario = scenario or LaunchConfiguration("scenario").perform(context)
    bag_dir = LaunchConfiguration("bag_dir").perform(context) or default_bag_dir(scenario)
    if LaunchConfiguration("compose").perform(context) == "true":
        return composed_actions(scenario, LaunchConfiguration("mode").perform(context),
                                LaunchConfiguration("record").perform(context) == "true", bag_dir)
    return scenario_actions(scenario, bag_dir)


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
            "scenario", default_value=DEFAULT_SCENARIO, choices=available_scenarios(),
            description="scenario name: a config/<scenario>.yaml of vsc_ros"),
        *_arguments(""),
        OpaqueFunction(function=_actions_from_context),
    ])
