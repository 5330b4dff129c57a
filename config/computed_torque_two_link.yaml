# Baseline: computed-torque PD on the two-link arm, paper 000 path.
/**:
  ros__parameters:
    scenario: computed_torque_two_link
    arm: two_link
    controller: computed_torque
    duration: 3.0                  # s
    control_period: 0.001          # s
    plant:
      substeps: 1                  # RK4 steps per control period
      load: none                   # none | paper (PUMA 560 only)
      coriolis_sign: paper         # paper (as printed, physical) | flipped
      initial_position_deg: [0.0, 0.0]   # paper: "initially resting at q1 = q2 = 0"
      initial_velocity: [0.0, 0.0]       # rad/s
      effort_limit: [0.0, 0.0]           # N m, 0 = unlimited (paper assumes "a huge torque can be supplied")
      disturbance_constant: [0.0, 0.0]   # N m
      disturbance_amplitude: [0.0, 0.0]  # N m
      disturbance_frequency: [0.0, 0.0]  # rad/s
    reference:
      type: sinusoid               # sinusoid | step | hold
      offset_deg: [60.0, 10.0]
      amplitude_deg: [20.0, 40.0]
      angular_frequency: [3.141592653589793, 3.141592653589793]   # rad/s
      phase_deg: [0.0, -90.0]      # 10 + 40 sin(pi t) = 10 + 40 cos(pi t - 90 deg)
      initial_deg: [0.0, 0.0]      # step: before step_time
      final_deg: [0.0, 0.0]        # step / hold
      step_time: 0.0               # s
    computed_torque:
      kp: [625.0, 625.0]    # 1/s^2: poles -25, -25 (critically damped)
      kd: [50.0, 50.0]       # 1/s
      velocity_source: measured
