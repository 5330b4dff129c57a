"""A recorded run analysed from its bag alone: the samples joined into arrays (:mod:`.run_data`), the
metrics of ``vsc-ros simulate`` (:mod:`.metrics`), the papers' figures (:mod:`.figures`), side-by-side
comparisons (:mod:`.compare`), and bags written from a ROS-free simulation (:mod:`.synthetic`, the only
module that needs the ROS message packages, and only to write).

Imports: :mod:`vsc_ros.bag`, :mod:`vsc_ros.core`, :mod:`vsc_ros.scenarios`, :mod:`vsc_ros.ros.interface`
and :mod:`vsc_ros.ros.messages`. Never rclpy for reading (the test suite checks that the reading
modules import with rclpy made unimportable).
"""
