"""The ROS-free core: arm models, control laws, look-up tables, references and the simulation.

Layer: the bottom one. Imports numpy, pinocchio and mujoco (the optional plant engine) only, never rclpy nor any other
vsc_ros package, so the papers' laws can be read, tested and run without ROS:

* :mod:`vsc_ros.core.models`: the :class:`~vsc_ros.core.models.base.ArmModel` interface, the two-link arm of
  paper 000's Appendix, the PUMA 560 links 1-3 of paper 003 (Pinocchio), a user's URDF;
* :mod:`vsc_ros.core.control`: TVSC (paper 000, eqs. 21-23) in ``tvsc``, its torque tables in ``tables``,
  IVSC (paper 003) in ``ivsc``, the baselines (full-model SMC, computed torque) in ``baselines``;
* :mod:`vsc_ros.core.reference`: reference trajectories (the papers' 60 + 20 cos(pi t), steps) and the
  sampled trajectory a controller holds;
* :mod:`vsc_ros.core.simulation`: the plant integrator (RK4, effort held over a control period) and the
  closed loop; :mod:`vsc_ros.core.mujoco_plant`: the same plant on MuJoCo (``plant.engine: mujoco``);
* :mod:`vsc_ros.core.redundancy`: the hot-standby rules of a controller pair and the plant's term arbitration.
"""
