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
