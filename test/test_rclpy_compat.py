"""The rclpy internals vsc_ros reads (vsc_ros/ros/rclpy_compat.py), checked on a real node.

If a newer rclpy renames or reshapes them, these fail by name; without them every node would take a
misspelt parameter silently (refuse_unknown_parameters would see nothing).
"""
from __future__ import annotations

import rclpy
from rclpy.parameter import Parameter

from vsc_ros.ros import rclpy_compat


def test_overrides_and_declared_names_of_a_real_node():
    context = rclpy.Context()
    rclpy.init(context=context, args=["--ros-args", "-p", "given_double:=2.5", "-p", "misspelt:=hello"])
    try:
        node = rclpy.create_node("compat_probe", context=context)
        try:
            overrides = rclpy_compat.parameter_overrides(node)
            assert set(overrides) == {"given_double", "misspelt"}
            assert isinstance(overrides["given_double"], Parameter)
            assert overrides["given_double"].value == 2.5 and overrides["misspelt"].value == "hello"
            node.declare_parameter("given_double", 0.0)
            node.declare_parameter("declared_only", 7)
            names = set(rclpy_compat.declared_parameter_names(node))
            assert {"given_double", "declared_only", "use_sim_time"} <= names
            assert "misspelt" not in names
            # the public API agrees on what was declared
            assert node.get_parameter("given_double").value == 2.5
            assert node.has_parameter("declared_only") and not node.has_parameter("misspelt")
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
