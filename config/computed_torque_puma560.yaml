# Baseline: computed-torque PD on the PUMA 560, step [1 1 1] rad.
/**:
  ros__parameters:
    scenario: computed_torque_puma560
    arm: puma560
    puma560:
      inertia_reference: link_frame   # link_frame (Lagrange-Euler, default) | com: how Table 1's k^2 is read
    controller: computed_torque
    duration: 2.0                  # s
    control_period: 0.001          # s
    plant:
      substeps: 1                  # RK4 steps per control period
      load: none                   # none | paper (m3 = 15.03 kg, k3^2 x 6; applied to the plant only)
      initial_position_deg: [0.0, 0.0, 0.0]
      initial_velocity: [0.0, 0.0, 0.0]    # rad/s
      effort_limit: [0.0, 0.0, 0.0]        # N m, 0 = unlimited (the paper applies none)
      disturbance_constant: [0.0, 0.0, 0.0]
      disturbance_amplitude: [0.0, 0.0, 0.0]
      disturbance_frequency: [0.0, 0.0, 0.0]
    reference:
      type: step                   # paper 003: theta_d = [1 1 1] rad at t = 0
      initial_deg: [0.0, 0.0, 0.0]
      final_deg: [57.29577951308232, 57.29577951308232, 57.29577951308232]   # 1 rad
      step_time: 0.0
      offset_deg: [0.0, 0.0, 0.0]
      amplitude_deg: [0.0, 0.0, 0.0]
      angular_frequency: [0.0, 0.0, 0.0]
      phase_deg: [0.0, 0.0, 0.0]
    computed_torque:
      kp: [625.0, 625.0, 625.0]    # 1/s^2: poles -25, -25 (critically damped)
      kd: [50.0, 50.0, 50.0]       # 1/s
      velocity_source: measured
