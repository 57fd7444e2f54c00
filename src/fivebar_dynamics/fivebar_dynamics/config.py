"""ROS 2 parameter files (the `/**: ros__parameters:` YAML form) read without rclpy."""
from __future__ import annotations

import math

import yaml

from fivebar_common.settings import flatten as _flatten

from .harmonic_drive import DriveParams
from .params import ParameterError, RobotParams


def read_yaml_mapping(path, what: str, error=ParameterError) -> dict:
    """A YAML file that must hold a mapping; `error` (naming `what`) if unreadable or not one."""
    try:
        with open(path) as f:
            doc = yaml.safe_load(f) or {}
    except OSError as e:
        raise error(f"cannot read {what} {path}: {e.strerror}") from None
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        text = getattr(e, "problem", None) or " ".join(str(e).split())
        raise error(f"{what} {path} is not valid YAML{where}: {text}") from None
    if not isinstance(doc, dict):
        raise error(f"{what} {path} must hold a mapping")
    return doc


def node_sections(path, doc):
    """(section name, flat parameters) of each node section; ParameterError on anything else."""
    for pattern, body in doc.items():
        if (not isinstance(body, dict) or "ros__parameters" not in body
                or not isinstance(body["ros__parameters"], (dict, type(None)))):
            raise ParameterError(f"section {str(pattern)!r} of {path} is not a node section with "
                                 f"ros__parameters (a ROS 2 parameter file: '/**:' or "
                                 f"'node_name:', then 'ros__parameters:')")
        yield str(pattern), _flatten(body["ros__parameters"] or {})


def _agreed(path, what: str, prefixes) -> dict:
    """The parameters named with one of `prefixes` from every node section of a parameter file
    (`what` names it in errors); ParameterError when two sections give one different values."""
    doc = read_yaml_mapping(path, what)
    vals, where = {}, {}
    for name, flat in node_sections(path, doc):
        for k, v in flat.items():
            if k.startswith(prefixes):
                if k in vals and vals[k] != v:
                    raise ParameterError(f"{path}: {k} is {vals[k]!r} in section "
                                         f"{where[k]!r} but {v!r} in {name!r}")
                vals[k], where[k] = v, name
    return vals


def load_robot_file(path) -> RobotParams:
    """The robot.* parameters of a parameter file, from any of its node sections (they must
    agree); ParameterError when the file is not a parameter file or holds none."""
    vals = _agreed(path, "robot file", ("robot.",))
    if not vals:
        raise ParameterError(f"{path} holds no robot.* parameter (expected e.g. "
                             "'/**: ros__parameters: robot.k: 100.0')")
    return robot_from_flat(vals)


def robot_from_flat(flat: dict, prefix: str = "robot.") -> RobotParams:
    """RobotParams from flat parameters named `robot.<name>`; absent ones keep the defaults."""
    vals = {}
    for k, v in flat.items():
        if k.startswith(prefix):
            name = k[len(prefix):]
            if isinstance(v, float) and math.isinf(v):
                v = math.inf
            vals[name] = v
    return RobotParams.from_dict(vals)


def load_robot(path=None) -> RobotParams:
    return RobotParams() if path is None else load_robot_file(path)


def drive_from_flat(flat: dict, prefix: str = "drive.") -> DriveParams | None:
    """DriveParams from flat parameters named `drive.<name>` (None when there is none)."""
    vals = {k[len(prefix):]: v for k, v in flat.items() if k.startswith(prefix)}
    if not vals:
        return None
    for k, v in vals.items():
        if isinstance(v, list):
            vals[k] = tuple(v)
    return DriveParams.from_dict(vals)


def load_parameter_file(path) -> tuple:
    """(RobotParams or None, DriveParams or None) of a parameter file's robot.* and drive.*
    parameters, from any of its node sections (they must agree)."""
    vals = _agreed(path, "parameter file", ("robot.", "drive."))
    has_robot = any(k.startswith("robot.") for k in vals)
    return (robot_from_flat(vals) if has_robot else None), drive_from_flat(vals)
