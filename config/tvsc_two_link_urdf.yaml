# TVSC on an arm given by a URDF (here the shipped urdf/two_link.urdf, the physical arm behind paper 000's
# Appendix). To drive your own arm: copy this file, point urdf_file at your URDF, set one value per joint
# below, and list in table.joints the joints your M(q) and h + g actually depend on (37^k table cells).
# beta = 45, Phi = 0.05, Ts = 1 ms, 10-degree tables, averaging (22), no velocity measurement.
# ROS 2 parameter file: every node of the scenario reads the parameters it declares.
/**:
  ros__parameters:
    scenario: tvsc_two_link_urdf
    arm: urdf
    urdf_file: two_link.urdf     # a path, or the name of a file in urdf/
    controller: tvsc
    duration: 3.0                  # s
    control_period: 0.001          # s (paper: "sampling time 0.001 seconds")
    plant:
      substeps: 1                  # RK4 steps per control period
      load: none                   # none | paper (PUMA 560 only)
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
    sliding_mode:
      # c = (4, 3), not the (3, 4) the text implies ("e^-3t for link 1, e^-4t for link 2"): only
      # c = (4, 3) reproduces Table 1 (within 0.06 N; (3, 4) is 1.7 N off) and the settling times of
      # Figs. 3-5. See docs/paper-discrepancies.md.
      c: [4.0, 3.0]                # 1/s, sigma = c e + e_dot (21)
      beta: [45.0, 45.0]           # rad/s^2, switching gain of (23)
      boundary_layer: [0.05, 0.05] # Phi of sat(sigma/Phi), rad/s
      velocity_source: difference  # difference (paper) | measured
    table:
      step_deg: 10.0
      min_deg: -180.0
      max_deg: 180.0
      mean_velocity: [1.5707963267948966, 1.5707963267948966]   # rad/s (paper: pi/2)
      interpolation: nearest       # nearest (paper) | linear
      averaging: true              # buffer averaging (22)
      joints: [joint1, joint2]     # table axes
