"""``docs/parameters.md``: every parameter, made from the specs (``vsc-ros params --markdown`` prints it).

The scenario's own parameters (:data:`vsc_ros.scenarios.schema.SCENARIO_PARAMETERS`), each registered law's
(:mod:`vsc_ros.core.control.registry`) and each node's own (:data:`vsc_ros.ros.node_parameters.NODE_PARAMETERS`),
with type, default, unit, range or choices, whether it may change at run time and when it acts.
``test/test_docs_parameters.py`` fails when the page in the repository differs from this output.
"""
from __future__ import annotations

from vsc_ros.core.parameters import ParameterSpec

HEADER = """# Parameters

Generated from the parameter specs by `vsc-ros params --markdown > docs/parameters.md` (a test fails when this
page is stale). Units are SI and radians inside; names ending in `_deg` are degrees in the files. A default of
one value for a per-joint array (`[0.0]`) is used for every joint. "run time": the parameter may be changed
with `ros2 param set` while a node runs; read-only ones are fixed at start, and a change that would not act
(see "acts") or a per-joint array of neither one value nor one per joint is refused with the reason; an accepted
change is logged, on `/parameter_events` in the bag and listed by `vsc-ros analyze`. A node declares every
parameter with a value (`ros2 param dump` lists them all): the scenario's, else the default, else, for a string
or array that the scenario leaves unset ("required" or an empty default), an empty one of its type, which counts
as unset. `vsc-ros params <scenario>` lists what one scenario uses, its own values and these defaults.
"""


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _default(spec: ParameterSpec) -> str:
    """The default as JSON (which a scenario file's YAML reads alike; ``required``: none)."""
    import json

    if spec.default is None:
        return "required"
    return f"`{json.dumps(spec.default)}`"


def _allowed(spec: ParameterSpec) -> str:
    if spec.choices:
        return ", ".join(f"`{choice}`" for choice in spec.choices)
    bounds = []
    if spec.minimum is not None:
        bounds.append(f"{'>' if spec.exclusive_minimum else '>='} {spec.minimum:g}")
    if spec.maximum is not None:
        bounds.append(f"<= {spec.maximum:g}")
    return " and ".join(bounds)


def _acts(spec: ParameterSpec, skip_controller: bool = False) -> str:
    return "; ".join(f"{decider} {' or '.join(values)}" for decider, values in spec.acts_when
                     if not (skip_controller and decider == "controller"))


def _table(rows, with_acts: bool = True) -> list[str]:
    head = "| name | type | default | unit | allowed | run time | description |"
    lines = [head + (" acts when |" if with_acts else ""), "|" + " --- |" * (8 if with_acts else 7)]
    for spec, acts in rows:
        cells = [f"`{spec.name}`", spec.kind, _default(spec), spec.unit, _allowed(spec),
                 "no" if spec.read_only else "yes", spec.description] + ([acts] if with_acts else [])
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return lines


def markdown() -> str:
    """The whole page."""
    from vsc_ros.core.control import registry
    from vsc_ros.ros.node_parameters import NODE_PARAMETERS
    from vsc_ros.scenarios.schema import PARAMETERS, SCENARIO_PARAMETERS

    lines = [HEADER, "## Scenario", "", "Every node that builds the arm reads these (the plant all of them).", ""]
    lines += _table([(spec, _acts(spec)) for spec in SCENARIO_PARAMETERS])
    for name, law in registry.laws().items():
        summary = (law.__doc__ or "").strip().splitlines()[0] if law.__doc__ else ""
        lines += ["", f"## Controller `{name}`", "", f"`{law.__module__}.{law.__qualname__}`: {summary}", ""]
        lines += _table([(PARAMETERS[spec.name], _acts(PARAMETERS[spec.name], skip_controller=True))
                         for spec in law.PARAMETERS])
    for role, own in NODE_PARAMETERS.items():
        lines += ["", f"## Node role `{role}` (own parameters)", ""]
        lines += _table([(parameter.spec, "") for parameter in own.values()], with_acts=False)
    return "\n".join(lines) + "\n"
