"""The only place vsc_ros reads rclpy internals, for what rclpy has no public API.

* the parameter overrides a node was given (``--params-file``, ``-p``), declared or not: rclcpp has
  ``NodeOptions::parameter_overrides()``; rclpy keeps them in ``Node._parameter_overrides`` (a dict
  name -> ``Parameter``) and offers no accessor. vsc_ros needs them to refuse unknown parameters (as
  ros2_control's nodes do) and to check a given value before declaring it;
* the names of the parameters a node declared: ``Node._parameters`` (``list_parameters`` is a service
  call's answer, which would need the executor and a round trip at start-up).

``test_rclpy_compat.py`` checks both against a real node: a newer rclpy whose internals changed fails
there, loudly, instead of every node quietly accepting misspelt parameters.
"""
from __future__ import annotations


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
