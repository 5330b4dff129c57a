"""Node parameters: the scenario schema declared on an rclpy node, with descriptors, ranges and checks.

Every node declares its parameters here (scenario ones through :class:`ScenarioParameters`, its own
through :func:`declare_own_parameters`, from :mod:`vsc_ros.ros.node_parameters`), so no node validates
a value by hand.
"""
from __future__ import annotations

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from vsc_ros import scenarios
from vsc_ros.ros import rclpy_compat
from vsc_ros.ros.node_parameters import NODE_PARAMETERS
from vsc_ros.scenarios.schema import PARAMETERS, ParameterSpec, inert_reason

_ROS_TYPES = {"double": ParameterType.PARAMETER_DOUBLE, "double_array": ParameterType.PARAMETER_DOUBLE_ARRAY,
              "integer": ParameterType.PARAMETER_INTEGER, "string": ParameterType.PARAMETER_STRING,
              "string_array": ParameterType.PARAMETER_STRING_ARRAY, "bool": ParameterType.PARAMETER_BOOL}


_RCLPY_TYPES = {"double": Parameter.Type.DOUBLE, "double_array": Parameter.Type.DOUBLE_ARRAY,
                "integer": Parameter.Type.INTEGER, "string": Parameter.Type.STRING,
                "string_array": Parameter.Type.STRING_ARRAY, "bool": Parameter.Type.BOOL}


_BIG = 1e300


def constraint_text(spec: ParameterSpec) -> str:
    """The bounds of ``spec`` in words (``every element > 0``), for ``additional_constraints``: a
    descriptor's ranges hold one scalar each, so an array's bounds (and an exclusive bound) live here."""
    bounds = []
    if spec.minimum is not None:
        bounds.append(f"{'>' if spec.exclusive_minimum else '>='} {spec.minimum:g}")
    if spec.maximum is not None:
        bounds.append(f"<= {spec.maximum:g}")
    text = " and ".join(bounds)
    if text and spec.kind.endswith("_array"):
        text = f"every element {text}"
    if spec.choices:
        text = "; ".join(filter(None, [text, f"one of: {', '.join(spec.choices)}"]))
    return text


def descriptor_for(spec: ParameterSpec) -> ParameterDescriptor:
    extra = f" (one of: {', '.join(spec.choices)})" if spec.choices else ""
    descriptor = ParameterDescriptor(type=_ROS_TYPES[spec.kind], description=spec.description + extra,
                                     read_only=spec.read_only, additional_constraints=constraint_text(spec))
    low = -_BIG if spec.minimum is None else spec.minimum
    high = _BIG if spec.maximum is None else spec.maximum
    if spec.kind == "double" and (spec.minimum is not None or spec.maximum is not None):
        descriptor.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high))]
    if spec.kind == "integer" and (spec.minimum is not None or spec.maximum is not None):
        descriptor.integer_range = [IntegerRange(from_value=int(max(low, -2 ** 62)),
                                                 to_value=int(min(high, 2 ** 62)), step=1)]
    return descriptor


def declare_own_parameters(node: Node, role: str, skip: tuple[str, ...] = ()) -> dict:
    """Declare every own parameter of a node of ``role`` (:data:`vsc_ros.ros.node_parameters.NODE_PARAMETERS`)
    with its descriptor; returns name -> value, each given value checked (a bad one ends the node with one
    line saying why). ``skip``: names the node declares itself (with choices known only once it started)."""
    return {name: declare_checked(node, own.spec, own.default) for name, own in NODE_PARAMETERS[role].items()
            if name not in skip}


def own_change_error(role: str, changes) -> str | None:
    """Why a run-time change of a node's own parameters is refused (the schema's check), or ``None``."""
    for change in changes:
        if change.name == "use_sim_time":
            return USE_SIM_TIME_FIXED
        own = NODE_PARAMETERS[role].get(change.name)
        if own is None:
            continue
        if own.spec.read_only:
            return f"{change.name} is read-only"
        try:
            own.spec.check(change.value)
        except ValueError as error:
            return str(error)
    return None


def parameter_overrides(node: Node) -> dict:
    """name -> value of the parameters given to ``node`` (``--params-file``, ``-p``), declared or not."""
    return {name: parameter.value for name, parameter in rclpy_compat.parameter_overrides(node).items()}


def empty_value(spec: ParameterSpec):
    """The value of ``spec`` when it is unset: an empty string or array of its type (as ros2_controllers
    declares an unset optional), ``None`` for a number or bool (they always have a default or a given value)."""
    return {"string": "", "string_array": [], "double_array": []}.get(spec.kind)


def is_empty(spec: ParameterSpec, value) -> bool:
    """``value`` means "not set" for ``spec``: ``None``, or an empty string or array where the spec's own
    default is empty too (an empty value of a parameter whose default is not empty is a value)."""
    if value is None:
        return True
    if spec.kind not in ("string", "string_array", "double_array"):
        return False
    if isinstance(value, str):
        empty = value == ""
    else:
        empty = not [v for v in value if v != ""]
    default = spec.default
    return empty and (default is None or not [v for v in ([default] if isinstance(default, str) else default) if v])


def declare_checked(node: Node, spec: ParameterSpec, default=None):
    """Declare ``spec`` with its given value, checked and converted as the CLI converts it (``60`` for a
    double is fine), else ``default``, else the spec's default, else an empty value of its type
    (:func:`empty_value`), so that every parameter has a value and ``ros2 param dump`` / ``get`` list it;
    returns the value. A given value of the wrong type or out of range ends the
    node with one line naming the parameter (rclpy would raise InvalidParameterType). A given empty value
    (``''``, ``[]``: what a dump of an unset one holds) is unset, as if not given."""
    value = spec.default if default is None else default
    given = parameter_overrides(node)
    if spec.name in given and not is_empty(spec, given[spec.name]):
        try:
            value = spec.check(given[spec.name])
        except ValueError as error:
            raise SystemExit(f"{node.get_name()}: parameter {error}") from None
    elif spec.kind == "string_array" and value is not None:
        value = spec.check(value)   # [''] is an empty list
    if is_empty(spec, value):
        empty = empty_value(spec)
        if empty is None:   # a number or bool without a value: the node requires it (params.require)
            node.declare_parameter(spec.name, _RCLPY_TYPES[spec.kind], descriptor_for(spec), ignore_override=True)
        else:
            rclpy_compat.declare_typed(node, Parameter(spec.name, _RCLPY_TYPES[spec.kind], empty), descriptor_for(spec))
        return empty
    node.declare_parameter(spec.name, value, descriptor_for(spec), ignore_override=True)
    return value


#: parameter groups of the arm model itself, declared by every node with scenario parameters
ARM_GROUPS = ("puma560", "urdf")


class ScenarioParameters:
    """Declares the scenario parameters a node uses, validates changes, and reads them as a dict.

    Values come from ``--ros-args --params-file config/<scenario>.yaml`` (or any file ``vsc-ros
    simulate`` accepts); with only ``-p scenario:=NAME`` the shipped scenario file supplies the
    defaults. Given values are checked and converted as the CLI does it (:func:`declare_checked`), and
    a duration that is no whole number of control periods ends the node with one line too.
    """

    def __init__(self, node: Node, groups: tuple[str, ...]):
        self.node = node
        name = declare_checked(node, PARAMETERS["scenario"], "")
        defaults = {}
        if name:
            try:
                defaults = scenarios.load(name)
            except scenarios.ScenarioError as error:
                # a user's own scenario file, passed whole (vsc-ros run my_arm.yaml): its name is a label
                given = parameter_overrides(node)
                if not all(required in given for required in scenarios.REQUIRED_PARAMETERS):
                    raise SystemExit(f"{node.get_name()}: {error}") from None
        groups = tuple(groups) + ARM_GROUPS   # every node that builds the arm needs how it is built
        self.names = [n for n in PARAMETERS if n != "scenario" and (
            "." not in n or n.split(".", 1)[0] in groups)]
        missing = []
        for full in self.names:
            declare_checked(node, PARAMETERS[full], defaults.get(full))
        for full in self.names:
            try:
                node.get_parameter(full).value
            except rclpy.exceptions.ParameterUninitializedException:
                missing.append(full)
        self.optional_missing = missing
        # the plant owns the run length (the others follow its run_info): a duration set elsewhere would not act
        watch_changes(node, {} if "plant" in groups else {"duration": DURATION_OWNED})
        try:
            _check_run_length(self.values())
        except scenarios.ScenarioError as error:
            raise SystemExit(f"{node.get_name()}: {error}") from None

    def values(self) -> dict:
        params = {"scenario": self.node.get_parameter("scenario").value or "custom"}
        for full in self.names:
            try:
                value = self.node.get_parameter(full).value
            except rclpy.exceptions.ParameterUninitializedException:
                continue
            if is_empty(PARAMETERS[full], value):
                continue   # unset (an empty value of its type): the run reads it as absent, as before it had one
            params[full] = list(value) if PARAMETERS[full].kind.endswith("_array") else value
        return params

    @staticmethod
    def merged(current: dict, changes) -> dict:
        """``current`` with rclpy ``Parameter`` changes applied and checked against the spec table."""
        merged = dict(current)
        for parameter in changes:
            if parameter.name not in PARAMETERS:
                continue
            value = parameter.value
            if PARAMETERS[parameter.name].kind.endswith("_array"):
                value = list(value)
            merged[parameter.name] = PARAMETERS[parameter.name].check(value)
        for parameter in changes:
            reason = inert_reason(parameter.name, merged)
            if reason:   # accepted, it would be ignored
                raise ValueError(f"{reason}: a change would not act")
        if any(p.name in ("duration", "control_period") for p in changes):
            _check_run_length(merged)
        return merged


USE_SIM_TIME_FIXED = ("use_sim_time is fixed for the whole run at start (lockstep: every node on the plant's /clock; "
                      "realtime: wall time): a change mid-run would put this node on another clock than the run's")


def _text(value) -> str:
    return repr(list(value)) if not isinstance(value, (str, bool, int, float, type(None))) else repr(value)


DURATION_OWNED = ("duration: the plant owns the run length (this node follows its run_info): set it on /plant_sim "
                  "(/vsc_manager: fixed while it runs)")


def watch_changes(node: Node, refused: dict[str, str] | None = None) -> None:
    """Refuse a run-time change of ``use_sim_time`` (with the reason), and log every accepted change on /rosout,
    one info line each: ``parameter NAME: OLD -> NEW`` (rclpy publishes it on /parameter_events, which the
    recorder writes into the bag); ``refused``: name -> why a change of it is refused on this node. Declarations
    pass through untouched."""
    old: dict[str, object] = {}
    log = rclpy_compat.LoopLogger(node.get_logger())   # tens of us, not rclpy's 1 ms: the callback may hold the loop

    def before(changes) -> SetParametersResult:
        old.clear()
        for change in changes:
            if not node.has_parameter(change.name):
                continue   # being declared
            if change.name == "use_sim_time":
                return SetParametersResult(successful=False, reason=USE_SIM_TIME_FIXED)
            if change.name in (refused or {}):
                return SetParametersResult(successful=False, reason=refused[change.name])
            try:
                old[change.name] = node.get_parameter(change.name).value
            except rclpy.exceptions.ParameterUninitializedException:
                old[change.name] = None
        return SetParametersResult(successful=True)

    def after(changes) -> None:
        for change in changes:
            if change.name in old:
                log.info(f"parameter {change.name}: {_text(old[change.name])} -> {_text(change.value)}")

    node.add_on_set_parameters_callback(before)
    node.add_post_set_parameters_callback(after)


def _check_run_length(params: dict) -> None:
    """ScenarioError unless the run is a whole number (>= 1) of control periods."""
    if "duration" in params and "control_period" in params:
        scenarios.sample_count(params)


def refuse_unknown_parameters(node: Node) -> None:
    """Exit with one line if ``node`` was given a parameter that neither it nor the scenario table knows
    (as ros2_control nodes do), naming the nearest known name; call once every parameter is declared.

    Scenario parameters the node does not use are fine: every node gets the whole scenario file.
    """
    from difflib import get_close_matches

    known = set(PARAMETERS) | set(rclpy_compat.declared_parameter_names(node))
    unknown = sorted(name for name in parameter_overrides(node) if name not in known)
    if not unknown:
        return
    by_leaf = {}
    for name in sorted(known):
        by_leaf.setdefault(name.rsplit(".", 1)[-1], name)
    hints = []
    for name in unknown:
        close = get_close_matches(name, sorted(known), n=1) or [
            by_leaf[leaf] for leaf in get_close_matches(name.rsplit(".", 1)[-1], sorted(by_leaf), n=1)]
        hints.append(f"{name!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
    raise SystemExit(f"{node.get_name()}: unknown parameter{'s' if len(unknown) > 1 else ''} "
                     f"{', '.join(hints)}: `vsc-ros params <scenario>` lists the scenario's parameters")


def require(params: dict, names, node_name: str) -> None:
    """Exit with one clear line if the node lacks parameters it cannot run without."""
    missing = [n for n in names if n not in params]
    if missing:
        raise SystemExit(f"{node_name}: missing parameters {missing}: pass --ros-args --params-file "
                         f"config/<scenario>.yaml or -p scenario:=<name>")
