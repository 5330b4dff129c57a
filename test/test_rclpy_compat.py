"""The rclpy internals vsc_ros reads (vsc_ros/ros/rclpy_compat.py), checked on a real node.

If a newer rclpy renames or reshapes them, these fail by name; without them every node would take a
misspelt parameter silently (refuse_unknown_parameters would see nothing).
"""
from __future__ import annotations

import pytest
import rclpy
from rclpy.parameter import Parameter

from vsc_ros.ros import rclpy_compat

pytestmark = pytest.mark.ros   # a real rclpy node in this process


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


def test_the_loop_logger_reaches_rosout_with_its_caller_severity_and_throttle():
    """LoopLogger (rclpy's rcutils call with the caller from sys._getframe, not inspect): its lines reach
    /rosout as rclpy's own do, with the severity, the node's logger name and the calling function, file and
    line; a throttled call site logs once per interval; a disabled severity logs nothing."""
    import inspect
    import time

    from rcl_interfaces.msg import Log
    from rclpy.logging import LoggingSeverity
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("loop_logger_probe", context=context)
        listener = rclpy.create_node("rosout_listener", context=context)
        received = []
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        listener.create_subscription(Log, "/rosout", received.append, qos)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(listener)
        deadline = time.monotonic() + 10
        while listener.count_publishers("/rosout") < 2 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        log = rclpy_compat.LoopLogger(node.get_logger())

        def emit():
            for index in range(3):
                log.warning(f"throttled {index}", throttle_s=60.0)   # one line: the first
            log.debug("not enabled")                                  # INFO is the default level
            line = inspect.currentframe().f_lineno + 1
            log.error("plain")
            return line

        error_line = emit()
        node.get_logger().info("rclpy's own")
        deadline = time.monotonic() + 10
        while len([m for m in received if m.name == "loop_logger_probe"]) < 3 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        mine = [m for m in received if m.name == "loop_logger_probe"]
        assert [(m.msg, m.level) for m in mine] == [
            ("throttled 0", int(LoggingSeverity.WARN)), ("plain", int(LoggingSeverity.ERROR)),
            ("rclpy's own", int(LoggingSeverity.INFO))]
        plain = mine[1]
        assert plain.function == "emit" and plain.line == error_line and plain.file == __file__
        assert mine[2].file == mine[0].file == __file__   # the same caller file as rclpy's own lookup gives
        executor.shutdown()
        listener.destroy_node()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_declare_typed_gives_an_empty_array_its_type_and_keeps_read_only():
    """rclpy's declare_parameter calls [] a byte array and takes no ParameterValue; declare_typed declares an empty
    double or string array with its type (what ros2 param get/dump then show), read-only flag and all."""
    from rcl_interfaces.msg import ParameterDescriptor, ParameterType

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("declare_typed_probe", context=context)
        try:
            for name, kind, ros_type in (("empty_doubles", Parameter.Type.DOUBLE_ARRAY,
                                          ParameterType.PARAMETER_DOUBLE_ARRAY),
                                         ("empty_strings", Parameter.Type.STRING_ARRAY,
                                          ParameterType.PARAMETER_STRING_ARRAY)):
                rclpy_compat.declare_typed(node, Parameter(name, kind, []),
                                           ParameterDescriptor(type=ros_type, read_only=True))
                got = node.get_parameter(name)
                assert got.type_ == kind and list(got.value) == []
                assert node.get_parameters([name])[0].get_parameter_value().type == ros_type
                assert node.describe_parameter(name).read_only
                result = node.set_parameters([Parameter(name, kind, [])])[0]
                assert not result.successful and "read-only" in result.reason
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
