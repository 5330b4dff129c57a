"""The interface every control law implements, the shipped ones and a user's alike.

A law is a class registered under the entry-point group ``vsc_ros.controllers``
(:mod:`vsc_ros.core.control.registry`; ``docs/adding-a-controller.md``). It declares:

* ``PARAMETERS``: its parameter specs (:class:`~vsc_ros.core.parameters.ParameterSpec`), each named under the
  law's group (``ivsc.position_gain``); the scenario schema, the ROS nodes' declarations, ``vsc-ros params``
  and ``docs/parameters.md`` take them from here. Two laws may share a group (TVSC and the full-model SMC
  both read ``sliding_mode.*``) by listing the same spec objects;
* :meth:`ControlLaw.from_parameters`: the law built from a scenario's parameters and the nominal arm model
  (M(q), h + g from :mod:`vsc_ros.core.models`);
* :meth:`ControlLaw.update`: one sample, q, q_dot, q_d, q_d_dot, q_d_ddot -> :class:`ControlStep`;
* ``state()`` / ``restore()``: its sample-to-sample memory (``MEMORY``), so that a rebuilt law (a gain
  changed at run time), a hot standby or a bumpless switch continues where the other one was;
* ``REACHING_BAND``: the name of its parameter that bounds |sigma| for the reaching-time metric (``None``:
  the law has no sliding variable, and ``analyze`` reports no reaching time);
* ``SWITCHING_GAINS``: its switching-gain parameters, for ``vsc-ros design`` (empty: nothing to design);
* ``PAPER``: the paper whose conditions (``vsc-ros design``) and figure counterparts (``vsc-ros analyze``) apply
  to it, ``"000"`` (Huang & Chang: sigma = c e + e_dot, an estimate tau^, mu^ of the equivalent control) or
  ``"003"`` (Chern & Wu: the integral plane); ``None`` for a law of neither;
* ``SIGNALS``: what each of its ``ControlStep.signals`` is, as ``"symbol: what it is (unit)"``
  (``docs/ros-interface.md``'s ``~/signals``, the figures' titles and axis labels).

Per sample, a law takes one state (q of shape (n,)) or a batch of B states ((B, n)) and must broadcast
over the leading axis (``vsc-ros montecarlo`` advances B plants at once through one law).
"""
from __future__ import annotations

import numpy as np

from vsc_ros.core.control.base import ControllerMemory, ControlStep
from vsc_ros.core.parameters import ParameterSpec, value_or_default

__all__ = ["ControlLaw", "ControlStep"]


class ControlLaw(ControllerMemory):
    """Base class of a registered control law (see the module docstring for the interface)."""

    PARAMETERS: tuple[ParameterSpec, ...] = ()
    REACHING_BAND: str | None = None
    SWITCHING_GAINS: tuple[str, ...] = ()
    PAPER: str | None = None
    SIGNALS: dict[str, str] = {}
    #: the per-joint band |sigma| <= band of the reaching-time metric of a built law (set from ``REACHING_BAND``
    #: by :func:`vsc_ros.scenarios.build_controller` unless the law sets it itself)
    reaching_band: np.ndarray | None = None

    @classmethod
    def from_parameters(cls, params: dict, model, previous: "ControlLaw | None" = None) -> "ControlLaw":
        """The law from a scenario's flat parameters (``{"ivsc.c": [...], "control_period": 0.001, ...}``)
        around the nominal ``model``. ``previous``: the law this one replaces at run time, whose expensive parts
        (TVSC's tables) may be reused when the parameters they depend on did not change. ValueError on a bad
        value (one line, naming the parameter)."""
        raise NotImplementedError(f"{cls.__name__} does not implement from_parameters")

    def update(self, q, q_dot_measured, q_ref, q_ref_dot, q_ref_ddot, elapsed=None) -> ControlStep:
        """One sample; ``elapsed`` is the time since the previous one when it is not one period."""
        raise NotImplementedError(f"{type(self).__name__} does not implement update")

    def reset(self) -> None:
        """Forget the memory (a new run)."""

    # --- helpers for from_parameters -----------------------------------------------------------------
    @classmethod
    def parameter(cls, params: dict, name: str):
        """The value of the law's parameter ``name``: the scenario's, else the spec's default."""
        for spec in cls.PARAMETERS:
            if spec.name == name:
                return value_or_default(params, spec)
        raise KeyError(f"{cls.__name__} declares no parameter {name!r}")

    @classmethod
    def groups(cls) -> tuple[str, ...]:
        """The parameter groups the law reads (``("sliding_mode", "table")``), in declaration order."""
        return tuple(dict.fromkeys(spec.name.split(".", 1)[0] for spec in cls.PARAMETERS if "." in spec.name))

    @classmethod
    def reaching_band_from(cls, params: dict, n: int) -> np.ndarray | None:
        """The per-joint band of the reaching-time metric from ``params`` (``None`` without one)."""
        if cls.REACHING_BAND is None or cls.REACHING_BAND not in params:
            return None
        try:
            value = np.asarray(params[cls.REACHING_BAND], dtype=float).reshape(-1)
        except (TypeError, ValueError):
            return None
        if value.size == 1:
            value = np.full(n, value[0])
        return value if value.size == n else None

    @classmethod
    def live_change_error(cls, params: dict, model, previous: "ControlLaw | None" = None) -> str | None:
        """Why rebuilding the law for ``params`` while it runs is refused (its build would hold the loop too
        long), or ``None``; checked before :meth:`from_parameters` when a parameter changes at run time."""
        return None

    @classmethod
    def inert_reason(cls, name: str, params: dict) -> str | None:
        """Why the law's parameter ``name`` does not act on a run of ``params`` beyond its specs' ``acts_when``
        (TVSC: the grid parameters when the tables come from a file), or ``None``."""
        return None
