"""Benchmarks, each with its baseline measured in the same run (``vsc-ros bench ...``).

* :mod:`~vsc_ros.bench.controllers`: per-step cost of each controller; Monte Carlo throughput on Dask
  next to a one-at-a-time loop;
* :mod:`~vsc_ros.bench.ros`: the ROS graph's timing next to a bare rclpy ping-pong
  (:mod:`~vsc_ros.bench.pingpong`);
* :mod:`~vsc_ros.bench.soak`: a long realtime run, recorded: RSS per node, losses, deadline misses;
* :mod:`~vsc_ros.bench.faults`: controller and trajectory-node faults per recovery mode (respawn + brake,
  hot standby), measured from the runs' bags.

Layer: the top one, with :mod:`vsc_ros.cli` (which runs these). It may import every other package of
vsc_ros (core, scenarios, ros, orchestration, bag, analysis, studies); nothing below it imports it.
"""
