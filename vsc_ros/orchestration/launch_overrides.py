"""What ``ros2 launch vsc_ros vsc_scenario.launch.py`` puts on top of the scenario file, checked before any node
starts: ``params_file:=`` (a ROS 2 parameter file given to every node after the scenario's), ``set:=`` (single
scenario parameters, ``NAME=VALUE`` separated by ``;``, as ``vsc-ros run --set``) and ``controllers:=`` (what
``vsc_manager`` loads).

The nodes apply them in rcl's order, the later value winning: the scenario file, the parameter file, then the
``set:=`` values as ``-p NODE:NAME:=VALUE`` rules. Here the same values are merged the same way into one scenario and
built (:func:`vsc_ros.scenarios.build`), as ``vsc-ros run`` does, so an unknown name or a bad value ends the
launch with one line (``ScenarioError``) rather than a node failing mid-start.
"""
from __future__ import annotations

from pathlib import Path

import yaml

from vsc_ros import scenarios
from vsc_ros.core.control import registry
from vsc_ros.ros.node_parameters import NODE_PARAMETERS
from vsc_ros.scenarios.schema import PARAMETERS

#: rcl's section names that apply to every node
EVERY_NODE = ("/**", "/*", "**")
#: parameters rclpy gives every node, not in vsc_ros's tables
ROS_OWN = ("use_sim_time", "start_type_description_service")


def split_assignments(text: str) -> list[str]:
    """``set:=`` text: ``NAME=VALUE`` pieces separated by ``;`` (empty pieces ignored)."""
    return [piece.strip() for piece in (text or "").split(";") if piece.strip()]


def _known(name: str) -> bool:
    own = {full for table in NODE_PARAMETERS.values() for full in table}
    return name in PARAMETERS or name in own or name in ROS_OWN or name.startswith("qos_overrides.")


def params_file_values(path: str) -> tuple[dict, dict]:
    """(every-node scenario values, section -> its values) of a ROS 2 parameter file; ``ScenarioError`` (one
    line) if it is missing, not a parameter file, or names a parameter no vsc_ros node knows."""
    file = Path(path)
    if not file.is_file():
        raise scenarios.ScenarioError(f"params_file {path} does not exist")
    try:
        document = yaml.safe_load(file.read_text())
        sections = {name: scenarios.flatten(body["ros__parameters"]) for name, body in document.items()}
    except (yaml.YAMLError, AttributeError, KeyError, TypeError) as error:
        raise scenarios.ScenarioError(f"params_file {path} is not a ROS 2 parameter file "
                                      f"(NODE: ros__parameters: ...): {error}") from None
    for section, values in sections.items():
        unknown = sorted(name for name in values if not _known(name))
        if unknown:
            raise scenarios.ScenarioError(f"params_file {path}: section {section}: unknown parameter "
                                          f"{', '.join(unknown)}: `vsc-ros params <scenario>` lists the known ones")
    every = {}
    for section in EVERY_NODE:
        every.update({name: value for name, value in sections.get(section, {}).items() if name in PARAMETERS})
    try:
        checked = {name: PARAMETERS[name].check(value) for name, value in every.items()}
    except ValueError as error:
        raise scenarios.ScenarioError(f"params_file {path}: {error}") from None
    return checked, sections


def effective_scenario(scenario: str, params_file: str = "", assignments=()) -> tuple[dict, dict]:
    """(the run's scenario parameters, the ``set:=`` values by full name) once the parameter file and the
    assignments are applied on the scenario file; built once, so every error surfaces here."""
    loaded = scenarios.load(scenario)
    if params_file:
        every, _ = params_file_values(params_file)
        loaded = scenarios.validate({**loaded, **every})
    params = scenarios.apply_overrides(loaded, list(assignments))
    scenarios.build(params)
    changed = {name: value for name, value in params.items() if name not in loaded or loaded[name] != value}
    return params, changed


def manager_controllers(text: str, scenario_controller: str) -> list[str]:
    """``controllers:=`` (comma-separated) as ``vsc_manager``'s ``controllers``: registered laws only."""
    names = [name.strip() for name in text.split(",") if name.strip()]
    unknown = [name for name in names if name not in registry.names()]
    if unknown:
        raise scenarios.ScenarioError(f"controllers:= {', '.join(unknown)}: not a registered controller "
                                      f"(known: {', '.join(registry.names())})")
    if scenario_controller not in names:   # the manager starts with the scenario's: it must be loaded
        names.insert(0, scenario_controller)
    return names
