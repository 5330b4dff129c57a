# Computed torque (the baseline) on the Franka Panda of example-robot-data 6.0.0 (panda_description/urdf/panda.urdf; upstream franka_description, Apache-2.0).
# Joints, in the URDF's order: panda_joint1 ... panda_joint7 (the fingers locked: urdf.locked_joints). Its limits: effort 87 N m (joints 1-4), 12 N m (5-7); velocity 2.175 / 2.61 rad/s; joint 4 in [-176, -4] deg, joint 6 in [-1, 215] deg;
# the plant saturates at the URDF's effort limits (plant.urdf_effort_limits) and the summary says how often.
# Gains, references and the final errors they give: docs/own-arm.md (section 'Shipped scenarios').
/**:
  ros__parameters:
    scenario: computed_torque_panda
    arm: urdf
    urdf_file: panda.urdf               # found in example-robot-data (requirements.txt)
    urdf:
      locked_joints: [panda_finger_joint1, panda_finger_joint2]   # prismatic fingers held shut
      locked_positions: [0.0]       # m
    controller: computed_torque
    duration: 2.0                  # s
    control_period: 0.001          # s
    plant:
      substeps: 1
      initial_position_deg: [0.0, -45.0, 0.0, -135.0, 0.0, 90.0, 45.0]   # at rest at the reference's start
      initial_velocity: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
      effort_limit: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # 0: the URDF's <limit effort>
      disturbance_constant: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
      disturbance_amplitude: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
      disturbance_frequency: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    reference:
      # paper 000's cosine per joint, q_d = pose + 20 deg (1 - cos(pi t)): from the pose at rest (no
      # velocity step at t = 0) to pose + 40 deg and back, within every joint's limits; peak 1.1 rad/s
      type: sinusoid
      offset_deg: [20.0, -25.0, 20.0, -115.0, 20.0, 110.0, 65.0]
      amplitude_deg: [20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0]
      angular_frequency: [3.141592653589793, 3.141592653589793, 3.141592653589793, 3.141592653589793, 3.141592653589793, 3.141592653589793, 3.141592653589793]
      phase_deg: [180.0, 180.0, 180.0, 180.0, 180.0, 180.0, 180.0]   # cos(w t + 180 deg) = -cos(w t)
    computed_torque:
      kp: [625.0, 625.0, 625.0, 625.0, 625.0, 625.0, 625.0]    # 1/s^2: poles -25, -25 (critically damped), as on the PUMA 560
      kd: [50.0, 50.0, 50.0, 50.0, 50.0, 50.0, 50.0]       # 1/s
      velocity_source: measured
