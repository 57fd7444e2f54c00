"""The robot's parameters (robot.*) and its drives' (drive.*) declared on a node, from their
tables (fivebar_dynamics.settings): read-only, with the model's ranges."""
from __future__ import annotations

from fivebar_common.ros_node import Params

from .harmonic_drive import DriveParams
from .params import ParameterError, RobotParams
from .settings import DRIVE, ROBOT


def declare_robot(params: Params) -> RobotParams:
    """robot.* parameters (paper defaults, read-only); ParameterError names a bad one."""
    vals = {k[len("robot."):]: v for k, v in params.declare_all(ROBOT).items()}
    try:
        return RobotParams.from_dict(vals)
    except ParameterError as e:
        raise ParameterError(str(e).replace("parameter '", "parameter 'robot.", 1)) from None


def declare_drive(params: Params) -> DriveParams:
    """drive.* parameters (harmonic_drive; defaults: the paper's linear springs; read-only)."""
    return DriveParams.from_dict({k[len("drive."):]: v
                                  for k, v in params.declare_all(DRIVE).items()})
