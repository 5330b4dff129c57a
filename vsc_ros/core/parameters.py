"""The parameter spec: one parameter's type, default, range or choices, unit and description.

Every parameter of the project is one :class:`ParameterSpec`: the scenario's (:mod:`vsc_ros.scenarios.schema`),
each control law's own (its ``PARAMETERS``, :mod:`vsc_ros.core.control.law`) and each node's
(:mod:`vsc_ros.ros.node_parameters`). The scenario files, ``vsc-ros simulate --set``, the ROS parameter
descriptors (ranges, read-only flags) and ``docs/parameters.md`` are all made from these specs, so a name,
a default or a range is written once.

ROS-free: numbers and strings only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

KINDS = ("double", "double_array", "integer", "string", "string_array", "bool")

#: Upper bounds of the gains, by unit. A rate (1/s) above 1/Ts at the shortest control period (1e-5 s) has
#: no meaning for a sampled law; accelerations and velocities are bounded where a law's output stays far
#: from float overflow (1e308) on any arm here, so a typed 1e308 is refused rather than turned into inf.
MAX_RATE = 1e5            # 1/s
MAX_ACCELERATION = 1e6    # rad/s^2
MAX_VELOCITY = 1e4        # rad/s


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter.

    ``default`` is the value a run takes when the scenario does not set it (``None``: the scenario must set
    it, e.g. a per-joint gain whose length is the arm's). ``acts_when`` lists (deciding parameter, values)
    pairs: the parameter acts on a run only when every deciding parameter has one of its values (an override
    that would not act is refused, :func:`vsc_ros.scenarios.schema.inert_reason`).
    """

    name: str
    kind: str
    description: str
    minimum: float | None = None       # inclusive bounds for numbers and every array element
    maximum: float | None = None
    exclusive_minimum: bool = False
    choices: tuple[str, ...] = ()
    read_only: bool = False            # changing it at run time would be unsafe or meaningless
    default: object = None
    unit: str = ""
    acts_when: tuple[tuple[str, tuple[str, ...]], ...] = ()

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"parameter {self.name}: kind must be one of {KINDS}, got {self.kind!r}")

    def check(self, value):
        """Return ``value`` converted to this parameter's kind, or raise ValueError saying why."""
        kind = self.kind
        if kind == "bool":
            if not isinstance(value, bool):
                raise ValueError(f"{self.name} must be true or false, got {value!r}")
            return value
        if kind == "string":
            if not isinstance(value, str):
                raise ValueError(f"{self.name} must be a string, got {value!r}")
            if self.choices and value not in self.choices:
                raise ValueError(f"{self.name} must be one of {list(self.choices)}, got {value!r}")
            return value
        if kind == "string_array":
            items = value if isinstance(value, (list, tuple)) else [value]
            if not all(isinstance(v, str) for v in items):
                raise ValueError(f"{self.name} must be a list of strings, got {value!r}")
            return [v for v in items if v]  # [''] is how an empty list is written in a ROS parameter file
        if kind == "integer":
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{self.name} must be an integer, got {value!r}")
            self._check_range(value)
            return value
        if kind == "double":
            number = self._number(value)
            self._check_range(number)
            return number
        # double_array
        items = value if isinstance(value, (list, tuple)) else [value]
        numbers = [self._number(v) for v in items]
        if not numbers:
            raise ValueError(f"{self.name} must not be empty")
        for number in numbers:
            self._check_range(number)
        return numbers

    def _number(self, value) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{self.name} must be a number, got {value!r}")
        number = float(value)
        if not math.isfinite(number):
            raise ValueError(f"{self.name} must be finite, got {value!r}")
        return number

    def _check_range(self, number) -> None:
        if self.minimum is not None:
            if number < self.minimum or (self.exclusive_minimum and number == self.minimum):
                bound = ">" if self.exclusive_minimum else ">="
                raise ValueError(f"{self.name} must be {bound} {self.minimum}, got {number}")
        if self.maximum is not None and number > self.maximum:
            raise ValueError(f"{self.name} must be <= {self.maximum}, got {number}")


def value_or_default(params: dict, spec: ParameterSpec):
    """``params[spec.name]``, else the spec's default; ValueError naming the parameter when it has none."""
    if spec.name in params:
        return params[spec.name]
    if spec.default is None:
        raise ValueError(f"the scenario lacks the parameter {spec.name!r} ({spec.description})")
    return list(spec.default) if isinstance(spec.default, (list, tuple)) else spec.default
