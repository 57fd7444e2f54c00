"""The robot's parameters (robot.*) declared on a node, read-only, with the model's ranges."""
from __future__ import annotations

from fivebar_common.ros_node import Params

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
