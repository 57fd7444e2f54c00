"""The robot's parameters (robot.*) and its drives' (drive.*) declared on a node, read-only, with
the model's ranges."""
from __future__ import annotations

from fivebar_common.ros_node import Params

from .harmonic_drive import CURVES, DriveParams
from .params import ParameterError, RobotParams


def declare_robot(params: Params) -> RobotParams:
    """robot.* parameters (paper defaults, read-only); ParameterError names a bad one."""
    vals = {}
    units = {"L": "m", "a": "m", "r": "fraction of the link length", "m": "kg", "I": "kg m^2"}
    for k, v in RobotParams().to_dict().items():
        if k in ("mode_1", "mode_2"):
            vals[k] = params.declare(f"robot.{k}", v, "str", f"working mode of leg {k[-1]}",
                                     choices=("left", "right"))
        elif k == "k":
            vals[k] = params.declare("robot.k", float(v), "float",
                                     "joint stiffness, N m/rad (.inf: rigid joints)",
                                     lo=0.0, lo_open=True, allow_inf=True)
        else:
            unit = {"I_a": "kg m^2 (motor and harmonic "
                    "drive)", "n": "gear ratio"}.get(k, units.get(k[0], ""))
            vals[k] = params.declare(f"robot.{k}", float(v), "float", f"{k}, {unit}", lo=0.0,
                                     lo_open=True)
    try:
        return RobotParams.from_dict(vals)
    except ParameterError as e:
        raise ParameterError(str(e).replace("parameter '", "parameter 'robot.", 1)) from None


_DRIVE_DOC = {
    "stiffness_curve": "torque-deflection curve: linear (the paper's spring k) or catalog "
                       "(three segments, level from robot.k)",
    "curve_torques": "catalog curve T1, T2, N m (scaled by robot.k / K3)",
    "curve_stiffness": "catalog curve K1, K2, K3, N m/rad (shape; level from robot.k)",
    "curve_smoothing": "smoothing band width / shorter neighbouring segment",
    "stiffness_scale": "per joint: the curve's level times robot.k",
    "lost_motion": "per joint: lost motion at the output, rad (0: none)",
    "lost_motion_stiffness": "lost-motion zone stiffness / the next segment's",
    "hysteresis": "per joint: hysteresis loop width at zero torque, rad (0: none)",
    "hysteresis_stiffness": "Dahl slope / the curve's first stiffness",
    "coulomb": "per joint: motor Coulomb friction, N m (0: none)",
    "stribeck": "per joint: motor breakaway torque, N m (0: no Stribeck peak)",
    "stribeck_velocity": "Stribeck velocity, rad/s of the motor",
    "viscous": "per joint: motor viscous friction, N m s/rad",
    "friction_smoothing": "rate that smooths sgn(w) as tanh(w / w_eps), rad/s",
    "kinematic_error": "per joint: transmission error amplitude at the output, rad (0: none)",
    "kinematic_error_phase": "per joint: phase of the transmission error, rad",
}


def declare_drive(params: Params) -> DriveParams:
    """drive.* parameters (harmonic_drive; defaults: the paper's linear springs; read-only)."""
    vals = {}
    for k, v in DriveParams().to_dict().items():
        name = f"drive.{k}"
        if k == "stiffness_curve":
            vals[k] = params.declare(name, v, "str", _DRIVE_DOC[k], choices=CURVES)
        elif isinstance(v, list):
            kw = {} if k == "kinematic_error_phase" else {"lo": 0.0}
            vals[k] = tuple(params.declare(name, [float(x) for x in v], "floats",
                                           _DRIVE_DOC[k], length=len(v), **kw))
        else:
            vals[k] = params.declare(name, float(v), "float", _DRIVE_DOC[k], lo=0.0,
                                     lo_open=True)
    return DriveParams.from_dict(vals)
