"""The drive host's settings (joint_sim_node): one table, no rclpy. The ROS parameter
descriptors, the validation, `fivebar run`'s options and docs/parameters.md come from it."""
from __future__ import annotations

from fivebar_common.limits import HOLDS, RATE_MAX, SERVO_UPDATES
from fivebar_common.settings import Setting

from .sensors import COUNTS_MAX, NOISE_MAX


def S(name, default, kind, description, **kw) -> Setting:
    return Setting(name, kind, default, description, **kw)


SETTINGS = (
    S("mode", "lockstep", "str",
      "lockstep: step as soon as the command is there; realtime: "
      "wall-clock deadlines", choices=("lockstep", "realtime")),
    S("rate", 1000.0, "float", "servo and command rate", lo=0.0, lo_open=True,
      hi=RATE_MAX, unit="Hz"),
    S("state_rate", 1000.0, "float",
      "joint_states and fivebar/end_effector, Hz of sim "
      "time (at most the rate)", lo=0.0, lo_open=True, unit="Hz"),
    S("clock_rate", 100.0, "float",
      "/clock rate (of sim time) (also published whenever the "
      "drives wait; at most the rate)", lo=0.0, lo_open=True, unit="Hz"),
    S("substeps", 10, "int", "RK4 substeps per control period", lo=1, hi=1000),
    S("hold", "zoh", "str", "feedforward torque over a period: zoh held, foh ramp to it",
      choices=HOLDS),
    S("servo_update", "stage", "str",
      "drive PD at every integrator stage or once per period",
      choices=SERVO_UPDATES),
    S("kp", [0.0, 0.0], "floats",
      "drive proportional gain per motor (0: feedforward only)",
      lo=0.0, length=2, dynamic=True, unit="N m/rad"),
    S("kd", [0.0, 0.0], "floats", "drive derivative gain per motor", lo=0.0,
      length=2, dynamic=True, unit="N m s/rad"),
    S("kp_link", [0.0, 0.0], "floats",
      "link law: gain on the link error in motor coordinates, -n (q_d,ref - q_d), "
      "N m/rad (0: off; needs link references in the commands)", lo=0.0, length=2,
      dynamic=True, unit="N m/rad"),
    S("kd_link", [0.0, 0.0], "floats", "link law: gain on the link rate error, "
      "N m s/rad", lo=0.0, length=2, dynamic=True, unit="N m s/rad"),
    S("torque_limit", 0.0, "float", "motor torque limit (0: none)", lo=0.0,
      dynamic=True, unit="N m"),
    S("c_motor", 0.0, "float", "motor viscous friction", lo=0.0, unit="N m s/rad"),
    S("c_link", 0.0, "float", "link viscous friction", lo=0.0, unit="N m s/rad"),
    S("initial_position", [0.1, 0.345], "floats",
      "C at start (at rest, springs unloaded)", length=2, unit="m"),
    S("markers_rate", 30.0, "float", "linkage markers (of sim time)", lo=0.0,
      lo_open=True, unit="Hz"),
    S("sampled_rate", 0.0, "float",
      "joint states for observers that need not every period: every 1/sampled_rate of sim "
      "time, the joint_states message of that period again on fivebar/joint_states_sampled "
      "(the live view reads it in lockstep; 0: not published; at most state_rate)", lo=0.0,
      hi=RATE_MAX, unit="Hz"),
    S("diagnostics_period", 1.0, "float",
      "diagnostics period (of sim time)", lo=0.0,
      lo_open=True, dynamic=True, unit="s"),
    S("retry_period", 0.05, "float",
      "re-publication of a waiting tick (of wall time)", lo=0.0, lo_open=True, unit="s"),
    S("max_time", 0.0, "float", "stop stepping at this sim time (0: never)",
      lo=0.0, unit="s"),
    S("autostart", True, "bool",
      "configure and activate the drives (a lifecycle node) at start; false: they wait, "
      "unconfigured, for `ros2 lifecycle set` (configure, activate)"),
    S("wait_for_subscribers", 0, "int",
      "observers of fivebar/end_effector to wait "
      "for before the first period", lo=0, hi=100),
    S("start_settle", 0.3, "float",
      "after those observers are matched, the first period waits this "
      "long (s of wall time; the tick is repeated, the commands re-sent)", lo=0.0,
      hi=60.0, unit="s"),
    S("command_horizon_max", 2.0, "float",
      "commands accepted up to this far ahead",
      lo=0.0, lo_open=True, hi=60.0, unit="s"),
    S("underrun_hold", 10, "int",
      "periods the last command is held without a new one "
      "before the safe stop", lo=0, hi=100000, dynamic=True),
    S("start_buffer", 0.15, "float",
      "realtime: commands buffered before the clock starts, s "
      "(at least one period; below command_horizon_max)", lo=0.0, lo_open=True,
      hi=60.0, unit="s"),
    S("stall_timeout", 5.0, "float",
      "lockstep: waiting longer than this for a command is "
      "reported as a stall (of wall time)", lo=0.0, lo_open=True, dynamic=True, unit="s"),
    S("reader_wait_max", 30.0, "float",
      "lockstep: a recorder more than 10000 states behind (its fivebar/recorder_progress) is "
      "waited for, at most this long, so that it loses nothing (the writers keep 20000); then "
      "the drives go on without it, with an error (0: never wait)",
      lo=0.0, hi=3600.0, unit="s"),
    S("motor_encoder_counts", 0, "int",
      "motor encoders of joint_states: counts per revolution (0: exact angles); with encoders "
      "the reported rates are the readings' differences; the drives' own servo uses the "
      "exact state", lo=0, hi=COUNTS_MAX, unit="counts/rev"),
    S("link_encoder_counts", 0, "int",
      "link (output) encoders of joint_states: counts per revolution (0: exact)", lo=0,
      hi=COUNTS_MAX, unit="counts/rev"),
    S("encoder_noise", 0.0, "float", "noise of each encoder reading (standard deviation)",
      lo=0.0, hi=NOISE_MAX, unit="counts"),
    S("encoder_seed", 0, "int", "seed of the encoder noise", lo=0, hi=(1 << 31) - 1),
    S("realtime_priority", 50, "int",
      "realtime: SCHED_FIFO priority of the servo loop (a process of "
      "its own), memory locked (0: normal scheduling); refused by the "
      "OS: a warning",
      lo=0, hi=99),
    S("spin_margin", 0.0002, "float",
      "realtime: the servo loop sleeps to this long before each deadline, then "
      "polls the clock (a wake-up without the scheduler's latency, at the cost "
      "of this much CPU per period) (0: sleep to the deadline)", lo=0.0,
      hi=0.01, unit="s"),
)
