# TVSC (paper 000's law and gains) on the UR5 of example-robot-data 6.0.0 (ur_description/urdf/ur5_robot.urdf; upstream ROS-Industrial universal_robot, BSD).
# Joints, in the URDF's order: shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint. Its limits: effort 150 N m (first three), 28 N m (wrists); velocity 3.15 rad/s; position +/- 360 deg, elbow +/- 180;
# the plant saturates at the URDF's effort limits (plant.urdf_effort_limits) and the summary says how often.
# Gains, references and the final errors they give: docs/own-arm.md (section 'Shipped scenarios').
/**:
  ros__parameters:
    scenario: tvsc_ur5
    arm: urdf
    urdf_file: ur5_robot.urdf               # found in example-robot-data (requirements.txt)
    controller: tvsc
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
      # paper 000's cosine per joint, q_d = pose + 20 deg (1 - cos(pi t)): from the pose at rest (no
      # velocity step at t = 0) to pose + 40 deg and back, within every joint's limits; peak 1.1 rad/s
      type: sinusoid
      offset_deg: [20.0, -70.0, 110.0, -70.0, 20.0, 20.0]
      amplitude_deg: [20.0, 20.0, 20.0, 20.0, 20.0, 20.0]
      angular_frequency: [3.141592653589793, 3.141592653589793, 3.141592653589793, 3.141592653589793, 3.141592653589793, 3.141592653589793]
      phase_deg: [180.0, 180.0, 180.0, 180.0, 180.0, 180.0]   # cos(w t + 180 deg) = -cos(w t)
    sliding_mode:
      c: [4.0, 4.0, 4.0, 4.0, 4.0, 4.0]             # 1/s: paper 000's e^-4t sliding dynamics
      beta: [45.0, 45.0, 45.0, 45.0, 45.0, 45.0]    # rad/s^2, paper 000's switching gain
      boundary_layer: [0.05, 0.05, 0.05, 0.05, 0.05, 0.05]   # rad/s, paper 000's Phi
      velocity_source: difference
    table:
      step_deg: 10.0
      min_deg: -180.0
      max_deg: 180.0
      mean_velocity: [1.5707963267948966, 1.5707963267948966, 1.5707963267948966, 1.5707963267948966, 1.5707963267948966, 1.5707963267948966]   # paper 000's pi/2 rad/s
      interpolation: nearest
      averaging: true
      joints: ['']                 # empty: found from the model (printed; vsc-ros table --arm ur5 --stats)
