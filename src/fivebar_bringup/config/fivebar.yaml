# Robot parameters of the 5R manipulator (the paper's values), SI units, angles in rad.
# ROS 2 parameter file: every fivebar node reads the `robot.*` parameters from here.
# Frame: origin at the middle of AE, x along AE (A at x = -a, E at x = +a), y normal to AE.
# Links: 1 = A->B, 2 = B->C, 3 = D->C, 4 = E->D; r_i measured from A, B, D, E.
/**:
  ros__parameters:
    robot:
      L1: 0.25      # m
      L2: 0.25
      L3: 0.25
      L4: 0.25
      a: 0.2        # m, half the distance AE
      r1: 0.5       # centre of mass of link i as a fraction of L_i
      r2: 0.5
      r3: 0.5
      r4: 0.5
      m1: 2.81      # kg
      m2: 1.41
      m3: 1.41
      m4: 2.81
      I1: 0.02      # kg m^2, about the centre of mass
      I2: 0.01
      I3: 0.01
      I4: 0.02
      I_a: 0.067    # kg m^2, motor plus harmonic drive
      k: 250.0      # N m/rad joint stiffness (.inf: rigid joints)
      n: 50.0       # gear ratio; at rest q_a = -n q_d
      mode_1: left  # B left of the directed line A->C
      mode_2: right # D right of the directed line E->C
    # Harmonic drives (fivebar_dynamics/harmonic_drive.py). Defaults: the paper's linear springs
    # k, no friction, no hysteresis, no kinematic error (Table 1 as published). Per-joint values
    # are [joint 1, joint 2]; 0 turns an effect off. config/harmonic_drives.yaml turns them on.
    drive:
      stiffness_curve: linear              # linear | catalog (three segments, level from robot.k)
      curve_torques: [3.9, 12.0]           # N m, catalog T1, T2 (size 17, ratio 50)
      curve_stiffness: [8100.0, 11000.0, 13000.0]  # N m/rad, catalog K1, K2, K3 (the shape)
      curve_smoothing: 0.5                 # band width / shorter neighbouring segment
      stiffness_scale: [1.0, 1.0]          # the curve's level: times robot.k
      lost_motion: [0.0, 0.0]              # rad at the output (1 arcmin = 2.909e-4)
      lost_motion_stiffness: 0.25          # stiffness in the lost-motion zone / the next one
      hysteresis: [0.0, 0.0]               # rad, loop width at zero torque
      hysteresis_stiffness: 4.0            # Dahl slope / first segment's stiffness
      coulomb: [0.0, 0.0]                  # N m, motor side
      stribeck: [0.0, 0.0]                 # N m breakaway (0: none)
      stribeck_velocity: 0.5               # rad/s
      viscous: [0.0, 0.0]                  # N m s/rad, motor side (compensated by the feedforward)
      friction_smoothing: 0.01             # rad/s: sgn(w) ~ tanh(w / w_eps)
      kinematic_error: [0.0, 0.0]          # rad amplitude at the output, at twice the wave-generator frequency
      kinematic_error_phase: [0.0, 0.0]    # rad
      kinematic_error_known: false         # true: its phase is measured (fivebar identify), the feedforward compensates it
      hysteresis_known: false              # true: lost motion and hysteresis measured (fivebar identify), drive homed unloaded: the feedforward follows them
      hysteresis_smoothing: 0.005          # s, the Gaussian that smooths what the feedforward follows of them (longer: less torque where the lost motion is crossed, more tracking error)
