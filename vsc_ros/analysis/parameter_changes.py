"""The run-time parameter changes of a recorded run, from the bag's ``/parameter_events``.

Every node publishes an ``rcl_interfaces/msg/ParameterEvent`` for each accepted change (``changed_parameters``:
the new values only) and the recorder writes them (``vsc_ros.ros.nodes.mcap_recorder``). The old value of a
change is the node's previous one: the last value seen for that node and name (a declaration's
``new_parameters``, an earlier change), else the run's (``run_info``, the plant's parameters, for the scenario's
ones). Time: on the run's clock, the event's stamp (the node's clock) less the run's start, where the node's
clock is the run's; else (a wall-clock node in a lockstep run) the recorder's receive time mapped onto the first
recorded state's (``clock: receive``).
"""
from __future__ import annotations

from vsc_ros.ros import interface as T

#: rcl_interfaces/msg/ParameterType -> the ParameterValue field holding it
_FIELDS = {1: "bool_value", 2: "integer_value", 3: "double_value", 4: "string_value", 5: "byte_array_value",
           6: "bool_array_value", 7: "integer_array_value", 8: "double_array_value", 9: "string_array_value"}
_DAY_NS = 86_400 * 1_000_000_000


def parameter_value(value):
    """A decoded ``rcl_interfaces/msg/ParameterValue`` as a Python value (``None``: not set)."""
    field = _FIELDS.get(int(value.type))
    if field is None:
        return None
    got = getattr(value, field)
    return list(got) if field.endswith("_array_value") else got


def text(value) -> str:
    """A value as the summary shows it (lists as ``[45.0, 45.0]``, strings quoted)."""
    return "?" if value is None else repr(list(value) if isinstance(value, tuple) else value)


def read_parameter_changes(bag, params: dict, t0_ns: int, state_topic: str | None) -> list[dict]:
    """``[{t_s, node, name, old, new, clock}]`` in the order received; ``t0_ns``: the run's first sample's stamp
    (0 on simulated time)."""
    topics = [name for name in bag.topics if name.rstrip("/").endswith(T.PARAMETER_EVENTS)]
    if not topics:
        return []
    first_state = None   # (stamp, receive time) of the first recorded state: the receive-time clock's origin
    if state_topic:
        for _topic, log_time, msg in bag.messages([state_topic]):
            first_state = (T.stamp_to_ns(msg.header.stamp), log_time)
            break
    last: dict[tuple[str, str], object] = {}
    changes = []
    for _topic, log_time, event in bag.messages(topics):
        for parameter in event.new_parameters:
            last[(event.node, parameter.name)] = parameter_value(parameter.value)
        stamp = T.stamp_to_ns(event.stamp)
        for parameter in event.changed_parameters:
            key = (event.node, parameter.name)
            new = parameter_value(parameter.value)
            old = last.get(key, params.get(parameter.name))
            last[key] = new
            if (stamp >= _DAY_NS) == (t0_ns >= _DAY_NS) or first_state is None:
                t_s, clock = (stamp - t0_ns) / 1e9, "stamp"
            else:
                t_s, clock = (first_state[0] - t0_ns + log_time - first_state[1]) / 1e9, "receive"
            changes.append({"t_s": t_s, "node": event.node, "name": parameter.name, "old": old, "new": new,
                            "clock": clock})
    return changes


def change_line(change: dict) -> str:
    """``t = 1.234 s /tvsc_controller sliding_mode.beta [45.0, 45.0] -> [60.0, 60.0]``"""
    return (f"t = {change['t_s']:.3f} s {change['node']} {change['name']} {text(change['old'])} -> "
            f"{text(change['new'])}")
