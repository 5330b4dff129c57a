"""One module per node executable (``ros2 run vsc_ros <name>``; the table is :data:`vsc_ros.ros.interface.NODES`).

``plant_sim`` (the simulated arm), ``trajectory_publisher``, the controllers (``tvsc_controller``,
``ivsc_controller``, ``baseline_controller`` around ``controller_node.ControllerNode``), ``mcap_recorder``
and ``container`` (several of them in one process). Each ``main()`` is :func:`vsc_ros.ros.runtime.run_node`.
"""
