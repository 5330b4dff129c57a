"""The OS-facing runtime: what a process of the loop asks of the kernel, without ROS.

Layer: just above :mod:`vsc_ros.core`, which it may import (the loop a child process runs, the hot standby's
names for a peer's state); never rclpy, :mod:`vsc_ros.ros` nor anything above, so a node, the manager's loop
process and a bench use the same calls:

* :mod:`vsc_ros.runtime.scheduling`: SCHED_FIFO ``thread_priority``, ``cpu_affinity`` and ``lock_memory``
  (ros2_control controller_manager's names), applied by the one :func:`~vsc_ros.runtime.scheduling.apply_scheduling`;
* :mod:`vsc_ros.runtime.process`: the one C library handle, the process's threads, timer slack, the
  parent-death signal;
* :mod:`vsc_ros.runtime.teardown`: a process that ends with its own status even when its teardown hangs;
* :mod:`vsc_ros.runtime.loop_process`: the control loop in a process of its own, periods through a
  shared-memory ring;
* :mod:`vsc_ros.runtime.liveness`: the kernel's word on whether a peer controller's process still exists.
"""
