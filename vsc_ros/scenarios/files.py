"""Scenario files: where they are, reading one (a ROS 2 parameter file, flattened to dotted names and
validated against the schema), and ``--set NAME=VALUE`` overrides on top.

A scenario file is ``{"/**": {"ros__parameters": {...}}}`` with nested groups (``plant``,
``reference``, ``sliding_mode``, ``table``, ``ivsc``, ``computed_torque``); inside the project it is
flattened to dotted names (``sliding_mode.beta``), exactly the names the ROS nodes declare.
"""
from __future__ import annotations

import os

from pathlib import Path

import yaml

from vsc_ros.scenarios.schema import PARAMETERS, inert_reason, resolve_name


class ScenarioError(ValueError):
    """A scenario that cannot be loaded or built; the message says which and why."""


def config_dir() -> Path:
    """``config/`` of a source checkout, else ``share/vsc_ros/config`` of an install."""
    candidates = [Path(__file__).resolve().parents[2] / "config"]   # vsc_ros/scenarios/ -> the checkout
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(Path(get_package_share_directory("vsc_ros")) / "config")
    except Exception:  # noqa: BLE001 - not installed with ament, or no AMENT_PREFIX_PATH
        pass
    for candidate in candidates:
        if candidate.is_dir():
            return candidate
    raise ScenarioError(f"no scenario directory found (looked in {[str(c) for c in candidates]})")


def scenario_names() -> list[str]:
    return sorted(p.stem for p in config_dir().glob("*.yaml"))


def scenario_path(name_or_path: str) -> Path:
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml"):
        if not path.is_file():
            from vsc_ros.core.output_files import input_problem

            raise ScenarioError(f"scenario file {path} {input_problem(path) or 'does not exist'}")
        return path
    path = config_dir() / f"{name_or_path}.yaml"
    if not path.is_file():
        raise ScenarioError(f"unknown scenario {name_or_path!r}; known: {', '.join(scenario_names())}")
    return path


def flatten(tree: dict, prefix: str = "") -> dict:
    """Nested parameter groups to dotted names: ``{"table": {"step_deg": 10}}`` -> ``table.step_deg``."""
    flat = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


#: what every scenario file must give
REQUIRED_PARAMETERS = ("arm", "controller", "duration", "control_period")


def validate(params: dict, where: str = "scenario") -> dict:
    """Check every name and value against :data:`PARAMETERS`; return converted values. Every error found is
    in the one ScenarioError (with the per-joint arrays' length errors when the arm can be built: all of a
    file's mistakes at once, :mod:`vsc_ros.scenarios.checks`)."""
    checked, errors = {}, []
    for name, value in params.items():
        if name not in PARAMETERS:
            errors.append(f"unknown parameter {name!r}")
            continue
        try:
            checked[name] = PARAMETERS[name].check(value)
        except ValueError as error:
            errors.append(str(error))
    errors += [f"scenario lacks the parameter {required!r}" for required in REQUIRED_PARAMETERS
               if required not in checked and required not in params]
    if "scenario" in checked:
        try:
            check_scenario_name(checked["scenario"])
        except ScenarioError as error:
            errors.append(str(error))
    if errors:
        from vsc_ros.scenarios.checks import refusal
        raise ScenarioError(refusal(where, errors + _length_errors(checked)))
    return checked


def _length_errors(checked: dict) -> list[str]:
    """The per-joint arrays' length errors of the values that passed, when their arm can be built (else none:
    the other errors come first)."""
    from vsc_ros.scenarios.checks import joint_array_errors, joint_count

    try:
        return joint_array_errors(checked, joint_count(checked))
    except Exception:  # noqa: BLE001 - no arm to count joints on: the errors already found are the refusal
        return []


def check_scenario_name(name: str) -> str:
    """``name`` if it can name a run's directory (``runs/<scenario>-<time>``): one plain file-name component,
    not empty, no ``/``, not ``.`` or ``..``, no NUL or other control character; else ScenarioError (a name
    such as ``../../escape`` or ``/tmp/x`` would put the bag outside ``runs/``)."""
    if (not name or name in (".", "..") or "/" in name or os.sep in name
            or any(ord(c) < 32 or ord(c) == 127 for c in name)):
        raise ScenarioError(f"scenario name {name!r} must be a plain file-name component (no '/', not '.' or "
                            f"'..'): it names the run's directory under runs/")
    return name


def load(name_or_path: str) -> dict:
    """The flattened, validated parameters of a scenario file."""
    path = scenario_path(name_or_path)
    try:
        document = yaml.safe_load(path.read_text())
        tree = document["/**"]["ros__parameters"]
    except (yaml.YAMLError, KeyError, TypeError) as error:
        raise ScenarioError(f"{path} is not a ROS 2 parameter file with a '/**: ros__parameters' "
                            f"section ({error})") from None
    params = validate(flatten(tree), where=path.name)
    params.setdefault("scenario", path.stem)
    return params


def apply_overrides(params: dict, assignments) -> dict:
    """``NAME=VALUE`` strings applied to a copy of ``params``; VALUE is YAML (``60``, ``[4, 3]``, ``sign``).

    NAME is a full parameter name or a last component unique among the scenario's parameters
    (``beta`` = ``sliding_mode.beta``). A scalar given for a per-joint list is used for every joint.
    An override that would not act on the run (:func:`inert_reason`) is refused.
    """
    result = dict(params)
    changed = []
    for assignment in assignments or ():
        if "=" not in assignment:
            raise ScenarioError(f"--set needs NAME=VALUE, got {assignment!r}")
        name, text = assignment.split("=", 1)
        name = name.strip()
        present = [full for full in result if full.rsplit(".", 1)[-1] == name]
        if name in PARAMETERS:
            full = name
        elif len(present) == 1:
            full = present[0]
        else:
            try:
                full = resolve_name(name)
            except ValueError as error:
                raise ScenarioError(str(error)) from None
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            raise ScenarioError(f"--set {name}: cannot parse value {text!r}") from None
        spec = PARAMETERS[full]
        if spec.kind in ("double", "double_array"):
            value = _numbers_from_text(value)
        if spec.kind == "double_array" and not isinstance(value, list) and full in result:
            value = [value] * len(result[full])
        if spec.kind == "double" and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        try:
            result[full] = spec.check(value)
        except ValueError as error:
            raise ScenarioError(f"--set {name}: {error}") from None
        if full == "scenario":
            check_scenario_name(result[full])
        changed.append((name, full))
    for name, full in changed:  # once all are in: --set controller=ivsc makes ivsc.* act
        reason = inert_reason(full, result)
        if reason:
            raise ScenarioError(f"--set {name}: no effect on scenario {result.get('scenario', '?')!r}: {reason}")
    return result


def _numbers_from_text(value):
    """YAML 1.1 reads ``1e300`` (no dot) as a string; take such strings as the numbers they spell."""
    if isinstance(value, list):
        return [_numbers_from_text(v) for v in value]
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value
