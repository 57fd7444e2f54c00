# Real harmonic drives and the recommended link law (docs/robustness.md). Load after fivebar.yaml
# and suite.yaml: fivebar run --case D --params-file config/harmonic_drives.yaml
# Every node's model and the plant get these drives; the feedforward inverts the curve and the
# friction, the drives' feedback handles lost motion, hysteresis and the kinematic error.
/**:
  ros__parameters:
    drive:
      stiffness_curve: catalog
      lost_motion: [2.908882086657216e-4, 2.908882086657216e-4]       # 1 arcmin
      hysteresis: [2.908882086657216e-4, 2.908882086657216e-4]        # 1 arcmin
      coulomb: [0.05, 0.05]
      stribeck: [0.08, 0.08]
      viscous: [0.002, 0.002]
      kinematic_error: [2.908882086657216e-4, 2.908882086657216e-4]   # 1 arcmin
      kinematic_error_phase: [0.0, 1.0]
/**/joint_sim_node:
  ros__parameters:
    kp: [20000.0, 20000.0]
    kd: [50.0, 50.0]
    kp_link: [320000.0, 320000.0]
    kd_link: [1600.0, 1600.0]
