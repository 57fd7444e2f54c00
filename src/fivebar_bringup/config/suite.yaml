# Node parameters of the fivebar suite (robot parameters: config/fivebar.yaml).
# Load both: --ros-args --params-file config/fivebar.yaml --params-file config/suite.yaml
# `ros2 param describe NODE NAME` gives each parameter's description, range and whether it can
# change at run time.
/**/planner_node:
  ros__parameters:
    use_sim_time: true
    case: D          # A1, A2, B, C, D or custom (then start, goal, duration, model, crossing_*)
    rate: 1000.0     # Hz, setpoint grid = control rate
    t_start: 0.0     # s of sim time at which the plan starts (a multiple of 1/rate)
    horizon: 1.0     # s: setpoints (hence commands) are streamed this far ahead of sim time
    window: 100      # control periods per setpoint (and command) message
    clock_jump_max: 1.0        # s: a /clock jump beyond this is taken only when the next tick confirms it
    diagnostics_period: 1.0    # s of sim time
/**/dynamics_node:
  ros__parameters:
    use_sim_time: true
    rate: 1000.0
    hold: zoh        # zoh: period-mean torque; foh: torque at the period end (drive ramps)
    model: plan      # plan | flexible | rigid
    diagnostics_period: 0.1
    setpoint_lead_max: 5.0     # s: setpoint windows further ahead of /clock are rejected
    clock_jump_max: 1.0
/**/joint_sim_node:
  ros__parameters:
    use_sim_time: true
    mode: lockstep   # lockstep | realtime
    rate: 1000.0     # Hz: servo and command rate
    clock_rate: 100.0          # Hz of sim time: /clock (and whenever the drives wait)
    state_rate: 1000.0         # Hz of sim time: joint_states, fivebar/end_effector
    substeps: 10     # RK4 substeps per control period
    hold: zoh
    kp: [0.0, 0.0]             # N m/rad, drive PD on the motor angle (0: pure feedforward, the paper)
    kd: [0.0, 0.0]             # N m s/rad
    kp_link: [0.0, 0.0]        # N m/rad: link law, PD on the link error in motor coordinates (output encoders)
    kd_link: [0.0, 0.0]        # N m s/rad
    # Recommended with real drives or a plant unlike the model (docs/robustness.md):
    #   kp: [20000.0, 20000.0], kd: [50.0, 50.0], kp_link: [320000.0, 320000.0], kd_link: [1600.0, 1600.0]
    # (config/harmonic_drives.yaml); the paper cases keep pure feedforward (all 0) as their default.
    servo_update: stage        # stage: PD at every integrator stage; period: once per period
    torque_limit: 0.0          # N m per motor, 0 = none
    c_motor: 0.0               # N m s/rad
    c_link: 0.0                # N m s/rad
    initial_position: [0.1, 0.345]
    markers_rate: 30.0         # Hz of sim time
    sampled_rate: 0.0          # Hz of sim time: joint_states again on fivebar/joint_states_sampled, for the live view (0: off; --foxglove sets it)
    diagnostics_period: 0.1    # s of sim time
    retry_period: 0.05         # s of wall time (re-publication of a waiting tick)
    max_time: 0.0              # s of sim time, 0 = run until stopped
    command_horizon_max: 2.0   # s: commands further ahead are rejected
    underrun_hold: 10          # periods the last command is held before the safe stop
    start_buffer: 0.15         # s: realtime: commands buffered before the clock starts
    start_settle: 0.3          # s of wall time: after wait_for_subscribers observers matched, before period 0
    stall_timeout: 5.0         # s of wall time: lockstep waiting longer is reported as a stall
    realtime_priority: 50      # realtime: SCHED_FIFO priority of the servo loop, a process of its own (0: normal scheduling)
    spin_margin: 0.0002        # s: realtime: the servo loop sleeps to this long before each deadline, then polls the clock (0: sleep only)
