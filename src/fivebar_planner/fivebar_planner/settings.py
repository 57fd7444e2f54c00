"""The planner node's settings: the plan spec as ROS parameters and the setpoint stream. One
table, no rclpy (descriptors, validation and docs/parameters.md come from it)."""
from __future__ import annotations

from fivebar_common.limits import RATE_MAX
from fivebar_common.settings import Setting

from .plan import CASES, MODELS

PLAN = (
    Setting("case", "str", "D", "the paper's case, or custom (then start, goal, duration, "
            "model, crossing_*)", choices=tuple(CASES) + ("custom",)),
    Setting("start", "floats", None, "C at the start", unit="m", length=2, optional=True),
    Setting("goal", "floats", None, "C at the goal", unit="m", length=2, optional=True),
    Setting("duration", "float", None, "duration T of the motion", unit="s", lo=0.0,
            lo_open=True, optional=True),
    Setting("model", "str", None, "rigid or flexible joints in the law's conditions",
            choices=MODELS, optional=True),
    Setting("impose_crossings", "bool", True, "impose t_s . W_p = 0 at each type 2 crossing"),
    Setting("crossing_times", "floats", None, "times of the type 2 crossings", unit="s",
            optional=True),
    Setting("crossing_speeds", "floats", None, "s'(t_s) at each crossing", unit="1/s",
            optional=True),
    Setting("crossing_derivatives", "floats", None,
            "s^(3), s^(4), ... at each crossing's t_s, 1/s^3, 1/s^4, ... (the same number for "
            "every crossing, one crossing after the other: an optimised law)", optional=True),
    Setting("waypoints", "floats", None, "points between start and goal, x1, y1, x2, y2, ...: "
            "the path is then the polynomial curve through them", unit="m", optional=True),
)

STREAM = (
    Setting("rate", "float", 1000.0, "setpoint grid = control rate", unit="Hz", lo=0.0,
            lo_open=True, hi=RATE_MAX),
    Setting("t_start", "float", 0.0, "sim time at which the plan starts (on the grid)",
            unit="s", lo=0.0),
    Setting("horizon", "float", 1.0, "setpoints are sent this far ahead of sim time (at most "
            "the drives' command_horizon_max)", unit="s", lo=0.0, lo_open=True, hi=10.0),
    Setting("clock_jump_max", "float", 1.0, "a /clock tick further than this from the last one "
            "(ahead, or back: a restart) is taken only when the next tick confirms it", unit="s",
            lo=0.0, lo_open=True, hi=3600.0),
    Setting("window", "int", 100, "control periods per setpoint message", lo=1, hi=10000),
    Setting("diagnostics_period", "float", 1.0, "diagnostics period, of sim time", unit="s",
            lo=0.0, lo_open=True, dynamic=True),
)

GOAL = (
    Setting("goal_duration", "float", 2.0, "duration of the motion to a goal taken at run time "
            "(fivebar/goal)", unit="s", lo=0.0, lo_open=True, hi=3600.0, dynamic=True),
    Setting("goal_torque_limit", "float", 0.0, "a goal's motion is the shortest that keeps "
            "|tau| within this (the paper's law time-scaled; 0: goal_duration)", unit="N m",
            lo=0.0, dynamic=True),
    Setting("goal_lead", "float", 0.1, "a goal's motion starts this long after the last "
            "setpoint already sent (the dynamics node has its plan before its first setpoint)",
            unit="s", lo=0.0, lo_open=True, hi=10.0, dynamic=True),
)

SETTINGS = PLAN + STREAM + GOAL
