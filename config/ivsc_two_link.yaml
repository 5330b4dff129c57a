# Cross pairing: IVSC (paper 003 gains) on paper 000's two-link arm and path.
/**:
  ros__parameters:
    scenario: ivsc_two_link
    arm: two_link
    controller: ivsc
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
    ivsc:
      gains_from: poles            # poles (29) | direct (ivsc.c, ivsc.k)
      pole_real: [-20.0, -20.0]   # lambda = -20 +/- j15 (paper) -> c = 40, k = 15.625 (30)
      pole_imag: [15.0, 15.0]
      c: [40.0, 40.0]        # used only with gains_from: direct
      k: [15.625, 15.625]
      position_gain: [-500.0, -500.0]   # Psi (31a)
      velocity_gain: [-10.0, -10.0]      # Phi (31b)
      constant_gain: [-1.0, -1.0]         # phi (31c)
      delta_constant: [0.1, 0.1]           # delta_1 of (19)
      delta_error_gain: [10.0, 10.0]      # delta_2 of (19)
      switching_function: continuous            # continuous (18) | sign (17)
      coriolis_term: true                       # B0 theta_dot in U_eq as (22); false: section 4's law without it
      integral_start: plane                     # z(0) on sigma = 0 (no reaching phase) | zero
      velocity_source: measured
