"""Starting and watching a run's node processes: ``vsc-ros run`` and ``ros2 launch``.

``plan`` (which nodes a run starts and what parameters each gets; one definition for both ways),
``bringup`` (``vsc-ros run``: processes, isolation, the run's outcome), ``supervisor`` (deaths, stalls,
restarts), ``domain`` (a ROS domain reserved per run) and ``launch_description`` (the launch files' code).
Imports :mod:`vsc_ros.core`, :mod:`vsc_ros.scenarios`, :mod:`vsc_ros.ros` (its tables, and the nodes only
as processes) and :mod:`vsc_ros.bag`; nothing below imports it.
"""
