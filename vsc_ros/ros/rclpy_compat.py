"""The only place vsc_ros reads rclpy internals, for what rclpy has no public API.

* the parameter overrides a node was given (``--params-file``, ``-p``), declared or not: rclcpp has
  ``NodeOptions::parameter_overrides()``; rclpy keeps them in ``Node._parameter_overrides`` (a dict
  name -> ``Parameter``) and offers no accessor. vsc_ros needs them to refuse unknown parameters (as
  ros2_control's nodes do) and to check a given value before declaring it;
* the names of the parameters a node declared: ``Node._parameters`` (``list_parameters`` is a service
  call's answer, which would need the executor and a round trip at start-up);
* rcutils' log call under rclpy's logger (``_rclpy.rclpy_logging_rcutils_log``), for :class:`LoopLogger`: rclpy's
  ``Logger.log`` finds its caller with ``inspect.getframeinfo`` on every call (source lines read, paths
  resolved): about 1 ms a call here, and the first call of a process walks every loaded module (42 ms quiet,
  60-90 ms in a running graph). In a 1 kHz loop that is one to ninety lost periods per log line (a stall at the
  start of every hot-standby run was this: docs/measurements/README.md, "Incidents behind the code"). The same
  call with the caller taken from ``sys._getframe``: 27-68 us, console write included
  (``docs/measurements/log_cost.py``).

``test_rclpy_compat.py`` checks both against a real node: a newer rclpy whose internals changed fails
there, loudly, instead of every node quietly accepting misspelt parameters.
"""
from __future__ import annotations

import sys
import time

#: rcutils' severities (rcutils/logging.h; rclpy.logging.LoggingSeverity has the same values, checked in
#: test_rclpy_compat against /rosout)
DEBUG, INFO, WARN, ERROR = 10, 20, 30, 40


def parameter_overrides(node) -> dict:
    """name -> ``rclpy.parameter.Parameter`` given to ``node``, declared or not."""
    try:
        overrides = node._parameter_overrides
    except AttributeError:  # pragma: no cover - only on an rclpy whose internals changed
        raise RuntimeError("this rclpy has no Node._parameter_overrides: update vsc_ros/ros/rclpy_compat.py") from None
    return dict(overrides)


def declared_parameter_names(node) -> list[str]:
    """Names of the parameters ``node`` has declared (``use_sim_time`` included)."""
    try:
        return list(node._parameters)
    except AttributeError:  # pragma: no cover - only on an rclpy whose internals changed
        raise RuntimeError("this rclpy has no Node._parameters: update vsc_ros/ros/rclpy_compat.py") from None


def rcutils_log(logger, severity, message: str, caller) -> bool:
    """What ``logger.log(message, severity)`` does after its filters (console, log file, ``/rosout``), with the
    caller (function, file, line) taken from the frame ``caller`` instead of looked up by ``inspect``."""
    from rclpy.impl.implementation_singleton import rclpy_implementation
    from rclpy.logging import LoggingSeverity

    severity = LoggingSeverity(severity)
    if not logger.is_enabled_for(severity):
        return False
    code = caller.f_code
    try:
        log = rclpy_implementation.rclpy_logging_rcutils_log
    except AttributeError:  # pragma: no cover - only on an rclpy whose internals changed
        raise RuntimeError("this rclpy has no rclpy_logging_rcutils_log: update vsc_ros/ros/rclpy_compat.py") from None
    log(severity, logger.name, message, code.co_name, code.co_filename, caller.f_lineno)
    return True


class LoopLogger:
    """A node's logger for what runs while its loop runs: rclpy's severities and output, at tens of us a line instead
    of 1 ms (see the module docstring); ``throttle_s`` keeps at most one line per call site per that many seconds
    (rclpy's ``throttle_duration_sec``, on the steady clock)."""

    def __init__(self, logger):
        self.logger = logger
        self._last: dict[tuple[str, int], float] = {}

    def _log(self, severity, message: str, throttle_s: float | None) -> bool:
        caller = sys._getframe(2)
        if throttle_s is not None:
            site = (caller.f_code.co_filename, caller.f_lineno)
            now = time.monotonic()
            if now - self._last.get(site, -float("inf")) < throttle_s:
                return False
            self._last[site] = now
        return rcutils_log(self.logger, severity, message, caller)

    def debug(self, message: str, throttle_s: float | None = None) -> bool:
        return self._log(DEBUG, message, throttle_s)

    def info(self, message: str, throttle_s: float | None = None) -> bool:
        return self._log(INFO, message, throttle_s)

    def warning(self, message: str, throttle_s: float | None = None) -> bool:
        return self._log(WARN, message, throttle_s)

    def error(self, message: str, throttle_s: float | None = None) -> bool:
        return self._log(ERROR, message, throttle_s)


def declare_typed(node, parameter, descriptor) -> None:
    """Declare ``parameter`` (an ``rclpy.parameter.Parameter`` with its type) with ``descriptor``: what
    ``declare_parameter`` does once it has inferred a type. rclpy 7.1 infers the type from the value and calls an
    empty list a byte array (and takes no ``ParameterValue``), so an empty string or double array, read-only ones
    included, can only be declared with its value through ``Node._declare_parameter_common`` (rclcpp declares
    ``std::vector<double>{}`` directly)."""
    try:
        declare = node._declare_parameter_common
    except AttributeError:  # pragma: no cover - only on an rclpy whose internals changed
        raise RuntimeError("this rclpy has no Node._declare_parameter_common: update vsc_ros/ros/rclpy_compat.py"
                           ) from None
    declare([parameter], {parameter.name: descriptor})
