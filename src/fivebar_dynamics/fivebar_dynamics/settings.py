"""Settings of the model (robot.*, drive.*) and of the dynamics node, as tables (no rclpy): the
ROS parameter descriptors, the validation and docs/parameters.md come from them. robot.* and
drive.* are read-only, with the model's ranges; their defaults are the paper's values."""
from __future__ import annotations

from fivebar_common.limits import HOLDS, RATE_MAX
from fivebar_common.settings import Setting

from .harmonic_drive import CURVES, SMOOTHING_MAX, DriveParams
from .params import RobotParams

_ROBOT_UNITS = {"L": "m", "a": "m", "r": "fraction of the link length", "m": "kg",
                "I": "kg m^2"}
_ROBOT_DOC = {"I_a": ("motor and harmonic drive inertia", "kg m^2"), "n": ("gear ratio", "")}


def _robot():
    out = []
    for k, v in RobotParams().to_dict().items():
        if k in ("mode_1", "mode_2"):
            out.append(Setting(f"robot.{k}", "str", v, f"working mode of leg {k[-1]}",
                               choices=("left", "right")))
        elif k == "k":
            out.append(Setting("robot.k", "float", float(v), "joint stiffness (.inf: rigid "
                               "joints)", unit="N m/rad", lo=0.0, lo_open=True, allow_inf=True))
        else:
            doc, unit = _ROBOT_DOC.get(k, (k, _ROBOT_UNITS.get(k[0], "")))
            out.append(Setting(f"robot.{k}", "float", float(v), doc, unit=unit, lo=0.0,
                               lo_open=True))
    return tuple(out)


_DRIVE_DOC = {
    "stiffness_curve": ("torque-deflection curve: linear (the paper's spring k) or catalog "
                        "(three segments, level from robot.k)", ""),
    "curve_torques": ("catalog curve T1, T2 (scaled by robot.k / K3)", "N m"),
    "curve_stiffness": ("catalog curve K1, K2, K3 (shape; level from robot.k)", "N m/rad"),
    "curve_smoothing": ("smoothing band width / shorter neighbouring segment", ""),
    "stiffness_scale": ("per joint: the curve's level times robot.k", ""),
    "lost_motion": ("per joint: lost motion at the output (0: none)", "rad"),
    "lost_motion_stiffness": ("lost-motion zone stiffness / the next segment's", ""),
    "hysteresis": ("per joint: hysteresis loop width at zero torque (0: none)", "rad"),
    "hysteresis_stiffness": ("Dahl slope / the curve's first stiffness", ""),
    "coulomb": ("per joint: motor Coulomb friction (0: none)", "N m"),
    "stribeck": ("per joint: motor breakaway torque (0: no Stribeck peak)", "N m"),
    "stribeck_velocity": ("Stribeck velocity of the motor", "rad/s"),
    "viscous": ("per joint: motor viscous friction", "N m s/rad"),
    "friction_smoothing": ("rate that smooths sgn(w) as tanh(w / w_eps)", "rad/s"),
    "kinematic_error": ("per joint: transmission error amplitude at the output (0: none)",
                        "rad"),
    "kinematic_error_phase": ("per joint: phase of the transmission error", "rad"),
    "kinematic_error_known": ("the kinematic error's phase is measured (fivebar identify): "
                              "the feedforward compensates it; false: left to feedback", ""),
    "hysteresis_known": ("the lost motion and hysteresis are measured (fivebar identify) and "
                         "the drive starts homed, its spring unloaded: the feedforward follows "
                         "the hysteresis along each plan; false: left to feedback", ""),
    "hysteresis_smoothing": ("standard deviation of the Gaussian that smooths the followed lost "
                             "motion and hysteresis (longer: lower torque where the lost motion "
                             "is crossed, larger tracking error; docs/robustness.md)", "s"),
}


def _drive():
    out = []
    for k, v in DriveParams().to_dict().items():
        doc, unit = _DRIVE_DOC[k]
        name = f"drive.{k}"
        if k == "stiffness_curve":
            out.append(Setting(name, "str", v, doc, choices=CURVES))
        elif isinstance(v, bool):
            out.append(Setting(name, "bool", v, doc))
        elif isinstance(v, list):
            kw = {} if k == "kinematic_error_phase" else {"lo": 0.0}
            out.append(Setting(name, "floats", [float(x) for x in v], doc, unit=unit,
                               length=len(v), **kw))
        else:
            hi = SMOOTHING_MAX if k == "hysteresis_smoothing" else None
            out.append(Setting(name, "float", float(v), doc, unit=unit, lo=0.0, lo_open=True,
                               hi=hi))
    return tuple(out)


ROBOT = _robot()
DRIVE = _drive()

DYNAMICS = (
    Setting("rate", "float", 1000.0, "control rate (the setpoints' grid)", unit="Hz", lo=0.0,
            lo_open=True, hi=RATE_MAX),
    Setting("hold", "str", "zoh", "zoh: period-mean torque; foh: torque at the period end",
            choices=HOLDS),
    Setting("model", "str", "plan", "feedforward model: the plan's, flexible or rigid",
            choices=("plan", "flexible", "rigid")),
    Setting("require_plan", "bool", True, "serve setpoints only once a plan has arrived "
            "(false: from the setpoints' own jets)"),
    Setting("diagnostics_period", "float", 1.0, "diagnostics period, of sim time", unit="s",
            lo=0.0, lo_open=True, dynamic=True),
    Setting("publish_feedforward", "bool", True, "publish fivebar/feedforward windows (when "
            "subscribed)", dynamic=True),
    Setting("setpoint_lead_max", "float", 5.0, "setpoint windows starting further ahead of "
            "/clock are rejected (the planner's horizon, and room for this node's /clock to "
            "stall: about 1 s was seen on a busy host)", unit="s", lo=0.0,
            lo_open=True, hi=3600.0, dynamic=True),
    Setting("command_form", "str", "window", "window: stamped windows on fivebar/joint_command, "
            "ahead of time; forward: each period's command on motor_1_controller/commands and "
            "motor_2_controller/commands (std_msgs/Float64MultiArray [position, velocity, "
            "effort], as ros2_control's MultiInterfaceForwardCommandController takes them), "
            "sent on each /clock tick (drives in realtime, clock_rate = rate)",
            choices=("window", "forward")),
    Setting("forward_latency", "float", 0.0, "forward form: added latency, a whole number of "
            "periods (the command of period k is sent on the tick of period k - 1 + "
            "latency * rate)", unit="s", lo=0.0, hi=1.0),
    Setting("clock_jump_max", "float", 1.0, "a /clock tick further than this from the last one "
            "(ahead, or back: a restart) is taken only when the next tick confirms it", unit="s",
            lo=0.0, lo_open=True, hi=3600.0),
)
