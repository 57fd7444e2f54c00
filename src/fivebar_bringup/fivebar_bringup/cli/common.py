"""Arguments shared by the subcommands: robot parameters and the plan (case or custom)."""
from __future__ import annotations

import json
import math

import numpy as np

from fivebar_dynamics.config import load_robot, read_yaml_mapping
from fivebar_dynamics.params import ParameterError
from fivebar_planner.plan import PlanSpec, build_plan, case_spec


class UsageError(ValueError):
    """Bad command-line input: printed without a traceback, exit status 2."""


PLAN_KEYS = ("start", "goal", "duration", "model", "impose_crossings", "crossing_times",
             "crossing_speeds", "crossing_derivatives", "waypoints")


def add_robot_args(ap):
    ap.add_argument("--robot", metavar="YAML", help="ROS 2 parameter file with robot.* "
                    "(default: the paper's values, as in config/fivebar.yaml)")


def add_plan_args(ap, default_case="D"):
    g = ap.add_argument_group("plan", "a paper case, or a custom plan by options or --plan-file")
    g.add_argument("--case", default=None, help=f"A1, A2, B, C or D (default {default_case})")
    g.add_argument("--plan-file", metavar="YAML",
                   help=f"custom plan: a mapping with any of {', '.join(PLAN_KEYS)}")
    g.add_argument("--start", nargs=2, type=float, metavar=("X", "Y"), help="C0 in m")
    g.add_argument("--goal", nargs=2, type=float, metavar=("X", "Y"), help="Cf in m")
    g.add_argument("--duration", type=float, help="T in s")
    g.add_argument("--model", choices=("rigid", "flexible"))
    g.add_argument("--no-crossing-condition", action="store_true",
                   help="do not impose t_s . W_p = 0 at the type 2 crossings")
    g.add_argument("--crossing-times", nargs="+", type=float, metavar="T_S")
    g.add_argument("--crossing-speeds", nargs="+", type=float, metavar="SDOT")
    ap.set_defaults(_default_case=default_case)


def writable(path, what, directory=False):
    """UsageError (naming the option) unless `path` can be written: a file whose directory exists
    and is writable, or a directory that exists writable or can be made."""
    import os
    if path is None:
        return
    target = os.path.abspath(path)
    if directory:
        if os.path.exists(target) and not os.path.isdir(target):
            raise UsageError(f"{what} {path} exists and is not a directory")
        while not os.path.exists(target):
            target = os.path.dirname(target)
    elif os.path.isdir(target):
        raise UsageError(f"{what} {path} is a directory")
    else:
        target = os.path.dirname(target)
    if not os.path.isdir(target) or not os.access(target, os.W_OK | os.X_OK):
        raise UsageError(f"{what} {path}: {target} is not a writable directory")


def robot_from_args(args):
    """The model's robot parameters: the --robot file's robot.* (the paper's values where it
    gives none, e.g. a file of drive.* only, as config/harmonic_drives.yaml)."""
    from fivebar_dynamics.config import load_parameter_file
    from fivebar_dynamics.params import RobotParams
    path = getattr(args, "robot", None)
    if path is None:
        return load_robot(None)
    p, drive = load_parameter_file(path)
    if p is None and drive is None:
        raise UsageError(f"--robot {path} holds no robot.* or drive.* parameter (expected e.g. "
                         f"'/**: ros__parameters: robot.k: 100.0')")
    return p if p is not None else RobotParams()


def drive_from_args(args):
    """The harmonic drives of the --robot file's drive.* (None: the paper's linear springs), so
    that every command taking --robot uses the whole drive description."""
    from fivebar_dynamics.config import load_parameter_file
    path = getattr(args, "robot", None)
    return None if path is None else load_parameter_file(path)[1]


def add_drive_args(ap, controllers=True):
    """The plant apart from the model, the harmonic drives' effects and the drives' control."""
    g = ap.add_argument_group("plant and drives", "the model is --robot (and its drive.*); the "
                              "plant may differ")
    g.add_argument("--plant-robot", metavar="YAML", help="ROS 2 parameter file with the plant's "
                   "robot.* and drive.* (default: the model's)")
    g.add_argument("--drive-effects", choices=("on", "off"), default=None,
                   help="on: real harmonic drives (catalog curve, 1 arcmin of lost motion, "
                   "hysteresis and kinematic error, motor friction) in model and plant, unless "
                   "a file gives drive.*; off: the paper's linear springs (default)")
    if controllers:
        g.add_argument("--controller", choices=("ff", "pd", "link"), default="ff",
                       help="ff: pure feedforward (the paper); pd: + motor PD; link: + link PD "
                       "(recommended gains unless --kp/--kd/--kp-link/--kd-link)")
        for name, unit in (("kp", "N m/rad"), ("kd", "N m s/rad"), ("kp-link", "N m/rad"),
                           ("kd-link", "N m s/rad")):
            g.add_argument(f"--{name}", nargs=2, type=float, metavar=("J1", "J2"),
                           help=f"drive gain per joint, {unit}")


def model_and_plant(args, p):
    """(model drive, plant robot, plant drive) from add_drive_args' options; p: the model."""
    from fivebar_dynamics.config import load_parameter_file
    from fivebar_dynamics.harmonic_drive import DriveParams
    model_drive = drive_from_args(args)
    effects = DriveParams.catalog() if args.drive_effects == "on" else None
    if model_drive is None:
        model_drive = effects
    plant_p, plant_drive = p, model_drive
    if args.plant_robot:
        fp, fd = load_parameter_file(args.plant_robot)
        if fp is None and fd is None:
            raise UsageError(f"--plant-robot {args.plant_robot} holds no robot.* or drive.* "
                             f"parameter")
        plant_p = fp if fp is not None else p
        plant_drive = fd if fd is not None else model_drive
    return model_drive, plant_p, plant_drive


def gains_from_args(args):
    from fivebar_sim.simulate import GAINS, Gains
    g = GAINS[args.controller]
    kw = {k: tuple(getattr(args, k)) for k in ("kp", "kd", "kp_link", "kd_link")
          if getattr(args, k, None) is not None}
    if kw and args.controller == "ff":
        raise UsageError("--kp/--kd/--kp-link/--kd-link need --controller pd or link")
    if args.controller == "pd" and ("kp_link" in kw or "kd_link" in kw):
        raise UsageError("--kp-link/--kd-link need --controller link")
    d = g.to_dict()
    d.update(kw)
    try:
        return Gains(**{k: tuple(float(x) for x in v) for k, v in d.items()})
    except (TypeError, ValueError) as e:
        raise UsageError(str(e)) from None


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _plan_value(key, v):
    """A plan file's or option's value in the type PlanSpec takes; UsageError naming the key."""
    if v is None and key in ("crossing_times", "crossing_speeds", "crossing_derivatives",
                             "waypoints"):
        return None
    if key == "waypoints":
        if not isinstance(v, (list, tuple)) or not v or not all(
                isinstance(w, (list, tuple)) and len(w) == 2 and all(_is_number(c) for c in w)
                for w in v):
            raise UsageError(f"waypoints = {v!r} is invalid: must be a list of points [x, y] "
                             f"(m) between start and goal")
        return tuple(tuple(float(c) for c in w) for w in v)
    if key == "crossing_derivatives":
        if not isinstance(v, (list, tuple)) or not all(
                isinstance(e, (list, tuple)) and all(_is_number(c) for c in e) for e in v):
            raise UsageError(f"crossing_derivatives = {v!r} is invalid: must be one list per "
                             f"crossing of s^(3), s^(4), ... at t_s (finite numbers)")
        return tuple(tuple(float(c) for c in e) for e in v)
    if key in ("start", "goal"):
        if not isinstance(v, (list, tuple)) or len(v) != 2 or not all(_is_number(c) for c in v):
            raise UsageError(f"{key} = {v!r} is invalid: must be two finite numbers [x, y] (m)")
        return tuple(float(c) for c in v)
    if key in ("crossing_times", "crossing_speeds"):
        if not isinstance(v, (list, tuple)) or not all(_is_number(c) for c in v):
            raise UsageError(f"{key} = {v!r} is invalid: must be a list "
                             f"of finite numbers, one per crossing")
        return tuple(float(c) for c in v)
    if key == "duration":
        if not _is_number(v) or v <= 0:
            raise UsageError(f"duration = {v!r} is invalid: must be a finite number > 0 (s)")
        return float(v)
    if key == "model" and v not in ("rigid", "flexible"):
        raise UsageError(f"model = {v!r} is invalid: must be rigid or flexible")
    if key == "impose_crossings" and not isinstance(v, bool):
        raise UsageError(f"impose_crossings = {v!r} is invalid: must be true or false")
    if key == "case" and not isinstance(v, str):
        raise UsageError(f"case = {v!r} is invalid: must be a string")
    return v


def spec_from_args(args) -> PlanSpec:
    custom = {}
    if args.plan_file:
        doc = read_yaml_mapping(args.plan_file, "--plan-file", UsageError)
        for k in doc:
            if k not in PLAN_KEYS + ("case",):
                raise UsageError(f"--plan-file: unknown key {k!r}; "
                                 f"valid keys: {', '.join(PLAN_KEYS)}")
        custom.update(doc)
    for name in ("start", "goal", "duration", "model", "crossing_times", "crossing_speeds"):
        v = getattr(args, name, None)
        if v is not None:
            custom[name] = v
    if args.no_crossing_condition:
        custom["impose_crossings"] = False
    for k, v in list(custom.items()):
        custom[k] = _plan_value(k, v)
    case = args.case or custom.pop("case", None)
    if case is None and not custom:
        case = args._default_case
    if case is not None:
        return case_spec(case, **custom)
    base = dict(case="custom")
    base.update(custom)
    return PlanSpec(**base)


def spec_from_plan_file(path, case=None) -> PlanSpec:
    """The spec of a plan file (as --plan-file takes it), or of a case with it."""
    import argparse
    ns = argparse.Namespace(plan_file=path, case=case, start=None, goal=None, duration=None,
                            model=None, crossing_times=None, crossing_speeds=None,
                            no_crossing_condition=False, _default_case="D")
    return spec_from_args(ns)


def plan_from_args(args):
    p = robot_from_args(args)
    return p, build_plan(spec_from_args(args), p)


def to_jsonable(obj):
    if isinstance(obj, dict):
        return {k: to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else str(v)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


_JSON_OUT = []


def keep_stdout_for_json():
    """From here on, what C libraries write to stdout (Fast DDS logs) goes to stderr, so that
    --json output stays a JSON document; dump_json writes to the original stdout."""
    import os
    import sys
    if not _JSON_OUT:
        sys.stdout.flush()
        _JSON_OUT.append(os.fdopen(os.dup(1), "w"))
        os.dup2(2, 1)


def dump_json(obj):
    out = _JSON_OUT[0] if _JSON_OUT else None
    print(json.dumps(to_jsonable(obj), indent=1), file=out, flush=True)


__all__ = ["UsageError", "ParameterError", "writable", "add_plan_args", "add_robot_args",
           "plan_from_args", "robot_from_args", "spec_from_args", "dump_json", "to_jsonable"]
