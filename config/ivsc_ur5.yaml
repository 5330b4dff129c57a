# IVSC (paper 003's law, poles placed for this arm's effort limits) on the UR5 of example-robot-data 6.0.0 (ur_description/urdf/ur5_robot.urdf; upstream ROS-Industrial universal_robot, BSD).
# Joints, in the URDF's order: shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint. Its limits: effort 150 N m (first three), 28 N m (wrists); velocity 3.15 rad/s; position +/- 360 deg, elbow +/- 180;
# the plant saturates at the URDF's effort limits (plant.urdf_effort_limits) and the summary says how often.
# Gains, references and the final errors they give: docs/own-arm.md (section 'Shipped scenarios').
/**:
  ros__parameters:
    scenario: ivsc_ur5
    arm: urdf
    urdf_file: ur5_robot.urdf               # found in example-robot-data (requirements.txt)
    controller: ivsc
    duration: 2.0                  # s
    control_period: 0.001          # s
    plant:
      substeps: 1
      initial_position_deg: [0.0, -90.0, 90.0, -90.0, 0.0, 0.0]   # at rest at the reference's start
      initial_velocity: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
      effort_limit: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # 0: the URDF's <limit effort>
      disturbance_constant: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
      disturbance_amplitude: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
      disturbance_frequency: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    reference:
      type: step                   # paper 003's form per joint: a step at t = 0 from the pose
      initial_deg: [0.0, -90.0, 90.0, -90.0, 0.0, 0.0]
      final_deg: [20.0, -75.0, 70.0, -75.0, 20.0, 20.0]   # every joint moves, within its limits
      step_time: 0.0
    ivsc:
      gains_from: poles            # (29)-(30): c, k from the poles of the ideal response (13)-(14)
      # lambda = -8 +/- j6: paper 003's damping ratio 0.8 (-20 +/- j15) at omega_n = 10 rad/s instead of 25,
      # so that the ideal response's first acceleration omega_n^2 x step (100 x 0.26-0.35 rad) times M stays
      # inside the URDF's effort limits (docs/own-arm.md); settles in ~0.6 s, 2 s duration
      pole_real: [-8.0, -8.0, -8.0, -8.0, -8.0, -8.0]
      pole_imag: [6.0, 6.0, 6.0, 6.0, 6.0, 6.0]
      position_gain: [-50.0, -50.0, -50.0, -50.0, -50.0, -50.0]   # Psi (31a): a tenth of the paper's; nominal arm, Delta = 0 in (23a)
      velocity_gain: [-5.0, -5.0, -5.0, -5.0, -5.0, -5.0]     # Phi (31b)
      constant_gain: [-1.0, -1.0, -1.0, -1.0, -1.0, -1.0]     # phi (31c), the paper's
      delta_constant: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]     # delta_1 of (19)
      delta_error_gain: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0]  # delta_2 of (19)
      switching_function: continuous
      coriolis_term: true
      integral_start: plane        # z(0) on sigma = 0: the run starts on the ideal response
      velocity_source: measured
