# Paper 003 (Chern & Wu 1992, IVSC): first three links of the PUMA 560, step [1 1 1] rad, zero load.
/**:
  ros__parameters:
    scenario: ivsc_puma560
    arm: puma560
    puma560:
      inertia_reference: link_frame   # link_frame (Lagrange-Euler, default) | com: how Table 1's k^2 is read
    controller: ivsc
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
    ivsc:
      gains_from: poles            # poles (29) | direct (ivsc.c, ivsc.k)
      pole_real: [-20.0, -20.0, -20.0]   # lambda = -20 +/- j15 (paper) -> c = 40, k = 15.625 (30)
      pole_imag: [15.0, 15.0, 15.0]
      c: [40.0, 40.0, 40.0]        # used only with gains_from: direct
      k: [15.625, 15.625, 15.625]
      position_gain: [-500.0, -500.0, -500.0]   # Psi (31a)
      velocity_gain: [-10.0, -10.0, -10.0]      # Phi (31b)
      constant_gain: [-1.0, -1.0, -1.0]         # phi (31c)
      delta_constant: [0.1, 0.1, 0.1]           # delta_1 of (19)
      delta_error_gain: [10.0, 10.0, 10.0]      # delta_2 of (19)
      switching_function: continuous            # continuous (18) | sign (17)
      coriolis_term: true                       # B0 theta_dot in U_eq as (22); false: section 4's law without it
      integral_start: plane                     # z(0) on sigma = 0 (no reaching phase) | zero
      velocity_source: measured
    montecarlo:
      # paper 003 Fig. 3: "random deviations of m3 from 0 to 200 %, gyration radius from 0 to 500 %"
      # (read as k3^2, as its load case k3^2 x 6): plant only, the rest nominal
      vary: ["plant.mass_scale[3]=uniform(1, 3)", "plant.gyration_scale[3]=uniform(1, 6)"]
