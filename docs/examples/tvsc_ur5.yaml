# TVSC (paper 000's law and gains) on a URDF nobody in this project wrote: the UR5 of example-robot-data
# (pip install example-robot-data). Walk-through, commands and what they printed: docs/own-arm.md.
# urdf_file is relative to the directory you run from: the repository root after `make run` and
# `.venv/bin/pip install example-robot-data` (Python 3.11). Elsewhere find the file with
#   find / -name ur5_robot.urdf 2>/dev/null
# and pass it: vsc-ros simulate docs/examples/tvsc_ur5.yaml --set urdf_file=/path/to/ur5_robot.urdf
# One value per joint in every array, in the URDF's joint order:
#   shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint
/**:
  ros__parameters:
    scenario: tvsc_ur5
    arm: urdf
    urdf_file: .venv/lib/python3.11/site-packages/cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/ur5_robot.urdf
    controller: tvsc
    duration: 3.0                  # s
    control_period: 0.001          # s
    plant:
      substeps: 1
      initial_position_deg: [0.0, -90.0, 90.0, -90.0, 0.0, 0.0]   # the reference's start
      initial_velocity: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]             # rad/s
      # N m. 0: the URDF's <limit effort="150"/"28">, which the plant applies (plant.urdf_effort_limits: true);
      # a value > 0 replaces its joint's. The summary says how often each joint sat at its limit.
      effort_limit: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
      disturbance_constant: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
      disturbance_amplitude: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
      disturbance_frequency: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    reference:
      type: sinusoid               # q_d = offset + amplitude cos(w t + phase) = offset + amplitude sin(w t)
      offset_deg: [0.0, -90.0, 90.0, -90.0, 0.0, 0.0]
      amplitude_deg: [30.0, 20.0, 30.0, 20.0, 20.0, 20.0]
      angular_frequency: [3.141592653589793, 3.141592653589793, 3.141592653589793, 3.141592653589793, 3.141592653589793, 3.141592653589793]
      phase_deg: [-90.0, -90.0, -90.0, -90.0, -90.0, -90.0]
    sliding_mode:
      c: [4.0, 4.0, 4.0, 4.0, 4.0, 4.0]             # 1/s, sigma = c e + e_dot
      beta: [45.0, 45.0, 45.0, 45.0, 45.0, 45.0]    # rad/s^2, paper 000's value
      boundary_layer: [0.05, 0.05, 0.05, 0.05, 0.05, 0.05]   # rad/s
      velocity_source: difference
    table:
      step_deg: 10.0
      min_deg: -180.0
      max_deg: 180.0
      mean_velocity: [1.5707963267948966, 1.5707963267948966, 1.5707963267948966, 1.5707963267948966, 1.5707963267948966, 1.5707963267948966]
      interpolation: nearest
      averaging: true
      # The joints the tables span (37^k cells at 10 deg; more than 2,000,000 cells is refused, so at most 4 of
      # the 6). Checked with Pinocchio (docs/own-arm.md): shoulder_pan_joint changes neither M(q) nor h + g (it
      # turns the whole arm about gravity); shoulder_lift, elbow and wrist_1 carry almost all of it (M up to
      # 3.8 / 2.5 / 0.42 kg m^2, g up to 91 / 26 / 0.29 N m); wrist_2 and wrist_3 change M by 0.03 and 0.02
      # kg m^2 and g not at all. The tables hold the joints left out at 0 deg.
      joints: [shoulder_lift_joint, elbow_joint, wrist_1_joint]
