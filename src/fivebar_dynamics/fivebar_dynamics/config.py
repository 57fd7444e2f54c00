"""ROS 2 parameter files (the `/**: ros__parameters:` YAML form) read without rclpy."""
from __future__ import annotations

import fnmatch
import math

import yaml

from .params import ParameterError, RobotParams


def _flatten(d, prefix=""):
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def read_yaml_mapping(path, what: str, error=ParameterError) -> dict:
    """A YAML file that must hold a mapping; `error` (naming `what`) if unreadable or not one."""
    try:
        with open(path) as f:
            doc = yaml.safe_load(f) or {}
    except OSError as e:
        raise error(f"cannot read {what} {path}: {e.strerror}") from None
    except yaml.YAMLError as e:
        raise error(f"{what} {path} is not valid YAML: {e}") from None
    if not isinstance(doc, dict):
        raise error(f"{what} {path} must hold a mapping")
    return doc


def load_ros_params(path, node: str = "") -> dict:
    """Flat {dotted.name: value} of every section of a ROS 2 parameter file matching `node`."""
    doc = read_yaml_mapping(path, "parameter file")
    out = {}
    for pattern, body in doc.items():
        name = str(pattern)
        if not (name in ("/**", "**") or fnmatch.fnmatch("/" + node.lstrip("/"), name)
                or fnmatch.fnmatch(node, name)):
            continue
        if not isinstance(body, dict) or "ros__parameters" not in body:
            raise ParameterError(f"section {name!r} of {path} has no ros__parameters")
        out.update(_flatten(body["ros__parameters"] or {}))
    return out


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
    return RobotParams() if path is None else robot_from_flat(load_ros_params(path))
