"""The ROS 2 layer: thin rclpy nodes that translate messages and parameters for the core.

Imports :mod:`vsc_ros.core`, :mod:`vsc_ros.runtime` (scheduling, the loop process, liveness),
:mod:`vsc_ros.scenarios` and :mod:`vsc_ros.bag` (the recorder), never
:mod:`vsc_ros.orchestration` or anything above. ``interface`` (topics, QoS, THE node table, the modes),
``node_parameters`` (every node's own parameters), ``messages`` (message checks and conversions) and
``protocol`` (the stdout lines for the starting process) import no rclpy, so analysis and the launch files
can read them; ``params``, ``diagnostics`` and ``runtime`` (executor, ``run_nodes``) are what every node
shares (``rclpy_compat``: the rclpy internals read, the loop logger among them); ``nodes/`` has one module per
executable.
"""
