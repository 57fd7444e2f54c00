# Node parameters of the fivebar suite (robot parameters: config/fivebar.yaml).
# Load both: --ros-args --params-file config/fivebar.yaml --params-file config/suite.yaml
planner_node:
  ros__parameters:
    use_sim_time: true
    case: D          # A1, A2, B, C, D or custom (then start, goal, duration, model, crossing_*)
    rate: 1000.0     # Hz, setpoint grid = control rate
    t_start: 0.0     # s of sim time at which the plan starts
dynamics_node:
  ros__parameters:
    use_sim_time: true
    rate: 1000.0
    hold: zoh        # zoh: period-mean torque; foh: torque at the period end (drive ramps)
    model: plan      # plan | flexible | rigid
    kp: [0.0, 0.0]   # N m/rad on the motor angles (0: pure feedforward, as in the paper)
    kd: [0.0, 0.0]   # N m s/rad
    diagnostics_period: 0.1
joint_sim_node:
  ros__parameters:
    use_sim_time: true
    mode: lockstep   # lockstep | realtime
    rate: 1000.0
    substeps: 10     # RK4 substeps per control period
    hold: zoh
    torque_limit: 0.0          # N m per motor, 0 = none
    c_motor: 0.0               # N m s/rad
    c_link: 0.0                # N m s/rad
    initial_position: [0.1, 0.345]
    markers_rate: 30.0         # Hz of sim time
    diagnostics_period: 0.1    # s of sim time
    retry_period: 0.05         # s of wall time (lockstep re-publication of a stalled tick)
    max_time: 0.0              # s of sim time, 0 = run until stopped
