"""The suite's ROS interface in standard message types: names, encodings, checks.

No rclpy here: these functions fill and read message objects, so they are testable offline.

Windows. Setpoints and commands are streamed ahead of time as trajectory_msgs/JointTrajectory
windows: header.stamp = the instant (sim time) of the first point, points[i].time_from_start =
the offset of point i from it, one point per control period; frame_id = 'base'.

Setpoint window (`fivebar/setpoint`): joint_names = SETPOINT_CHANNELS and each point's
`positions` holds their values at its instant: C and its derivatives 1..4 (m, m/s, ... m/s^4),
the actuated link setpoints q_1, q_2 (joint_a, joint_e) with derivatives 1..4 (rad, rad/s, ...),
and the path parameter s with derivatives 1..4.

Command window (`fivebar/joint_command`): joint_names = motor_1, motor_2; for the control period
that starts at each point's instant: positions = the motor reference q_ref (rad), velocities =
its rate (rad/s), effort = the feedforward torque tau_ff (N m).

Plan (`fivebar/plan`, std_msgs/String, transient local): a JSON document, see plan_document().
"""
from __future__ import annotations

import hashlib
import json
import math
import struct

import numpy as np

from . import cdr


MOTORS = ("motor_1", "motor_2")
JOINTS = ("motor_1", "motor_2", "joint_a", "joint_e", "joint_b", "joint_d")
DERIV_SUFFIX = ("", "_d1", "_d2", "_d3", "_d4")
SETPOINT_ORDER = 4
SETPOINT_CHANNELS = tuple(
    [f"c_x{d}" for d in DERIV_SUFFIX] + [f"c_y{d}" for d in DERIV_SUFFIX]
    + [f"joint_a{d}" for d in DERIV_SUFFIX] + [f"joint_e{d}" for d in DERIV_SUFFIX]
    + [f"s{d}" for d in DERIV_SUFFIX])
FRAME = "base"


class MessageError(ValueError):
    """A message that does not follow the interface; the text says what is wrong."""


def stamp_to_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def set_stamp_ns(stamp, ns: int):
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)


def sec_to_ns(t: float) -> int:
    return int(round(t * 1e9))


def _stamp_of(pt_time, base_ns):
    return base_ns + int(pt_time.sec) * 1_000_000_000 + int(pt_time.nanosec)


def window_stamps(msg):
    """Absolute instants (ns) of a window's points, without checks (recordings, monitors)."""
    base = stamp_to_ns(msg.header.stamp)
    return [_stamp_of(pt.time_from_start, base) for pt in msg.points]


_FIELD = {"positions": 0, "velocities": 1, "accelerations": 2, "effort": 3}


def window_points(data: bytes, names, fields, max_points):
    """(stamps_ns, {field: array (points, len(names))}) of a serialized JointTrajectory window, the
    joint values reordered to `names`; MessageError if it does not decode, the names are not
    exactly `names` (any order), a field has the wrong length, a value is not finite, or the window
    is empty, longer than max_points or not increasing in time."""
    try:
        base, _, jn, offsets, cols = cdr.decode_window(data, max_points)
    except (cdr.CdrError, struct.error) as e:
        raise MessageError(f"window does not decode as "
                           f"trajectory_msgs/JointTrajectory: {e}") from None
    if jn == list(names):
        order = None
    elif sorted(jn) == sorted(names) and len(jn) == len(names):
        order = [jn.index(n) for n in names]
    else:
        raise MessageError(f"window joint_names {jn[:4]}{'...' if len(jn) > 4 else ''} must be "
                           f"exactly {list(names)[:4]}{'...' if len(names) > 4 else ''} "
                           f"({len(names)} names)")
    if not 0 < len(offsets) <= max_points:
        raise MessageError(f"window has {len(offsets)} points, need 1..{max_points}")
    off = np.array(offsets, dtype=np.int64)
    if off[0] < 0 or np.any(np.diff(off) <= 0):
        raise MessageError("window points must have time_from_start >= 0, strictly increasing")
    m = len(names)
    out = {}
    for f in fields:
        col = cols[_FIELD[f]]
        if any(len(c) != m for c in col):
            raise MessageError(f"window point {f} has "
                               f"{[len(c) for c in col if len(c) != m][0]} values, need {m}")
        v = np.concatenate(col).reshape(len(col), m)
        if order is not None:
            v = v[:, order]
        if not np.isfinite(v).all():
            raise MessageError(f"window point {f} has values that are not finite")
        out[f] = v
    return base + off, out


_INV_FACT = [1.0 / math.factorial(j) for j in range(len(DERIV_SUFFIX))]


def setpoint_jet(values):
    """C jet (Taylor coefficient lists) from the channel values of one setpoint."""
    n = len(DERIV_SUFFIX)
    cx = [values[j] * _INV_FACT[j] for j in range(n)]
    cy = [values[n + j] * _INV_FACT[j] for j in range(n)]
    return cx, cy


def _list_or_none(v):
    return None if v is None else list(v)


def plan_document(plan, t_start: float, rate: float) -> dict:
    """The plan as published: what is executed, from when, and how it was solved."""
    doc = {
        "format": "fivebar.plan/1",
        "t_start": float(t_start),
        "rate": float(rate),
        "spec": {
            "case": plan.spec.case, "start": list(plan.spec.start), "goal": list(plan.spec.goal),
            "duration": plan.T, "model": plan.spec.model,
            "impose_crossings": plan.spec.impose_crossings,
            "crossing_times": _list_or_none(plan.spec.crossing_times),
            "crossing_speeds": _list_or_none(plan.spec.crossing_speeds)},
        "robot": {k: (v if not (isinstance(v, float) and math.isinf(v)) else "inf")
                  for k, v in plan.params.to_dict().items()},
        "chebyshev": [float(c) for c in plan.law.cheb],
    }
    in_spec = ("case", "model", "duration", "start", "goal")
    doc.update({k: v for k, v in plan.summary().items() if k not in in_spec})
    body = json.dumps({k: doc[k] for k in ("spec", "robot", "chebyshev", "t_start", "rate")},
                      sort_keys=True)
    doc["plan_id"] = hashlib.sha256(body.encode()).hexdigest()[:16]
    return doc


# a plan's table is evaluated whole: bound the work before it starts
MAX_PLAN_PERIODS = 10_000_000
MAX_PLAN_DEGREE = 200


def _number(v, what, lo=None, hi=None, lo_open=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise MessageError(f"plan {what} = {v!r} is not a finite number")
    if (lo is not None and (v < lo or (lo_open and v == lo))) or (hi is not None and v > hi):
        rng = f"{'>' if lo_open else '>='} {lo:g}" if lo is not None else ""
        rng += (" and " if rng and hi is not None else "") + (f"<= {hi:g}" if hi is not None
                                                              else "")
        raise MessageError(f"plan {what} = {v!r} is out of range: must be {rng}")
    return float(v)


def _point(v, what):
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise MessageError(f"plan {what} = {v!r} is not a point [x, y]")
    return tuple(_number(c, what) for c in v)


def robot_from_document(doc: dict):
    """The RobotParams a plan document was made for (its k = inf travels as "inf" in JSON)."""
    from .params import RobotParams
    if not isinstance(doc.get("robot"), dict):
        raise MessageError("plan robot is not a mapping")
    return RobotParams(**{k: (math.inf if v == "inf" else v) for k, v in doc["robot"].items()})


def trajectory_from_document(doc, p):
    """(trajectory, t_start, rate, plan_id) from a plan document, for robot parameters p.

    Every field is checked (finite numbers, duration > 0, rate, t_start on the rate's grid, at
    most MAX_PLAN_PERIODS periods, the robot equal to p's); the law is rebuilt from its Chebyshev
    coefficients and must go from s = 0 to s = 1; each crossing's condition is checked again with
    p. MessageError says what is wrong.
    """
    from .trajectory import (CONDITION_TOL, ChebLaw, CrossingInfo, LineTrajectory,
                             condition_residual)

    if not isinstance(doc, dict):
        raise MessageError("plan document is not a JSON object")
    try:
        if doc.get("format") != "fivebar.plan/1":
            raise MessageError(f"plan format {doc.get('format')!r} is not fivebar.plan/1")
        theirs = robot_from_document(doc)
        if theirs.to_dict() != p.to_dict():
            diff = [k for k, v in p.to_dict().items() if theirs.to_dict()[k] != v]
            raise MessageError(f"the plan was made for other robot parameters ({', '.join(diff)})")
        sp = doc["spec"]
        if not isinstance(sp, dict):
            raise MessageError("plan spec is not a mapping")
        rate = _number(doc["rate"], "rate", 0.0, 20000.0, lo_open=True)
        T = _number(sp["duration"], "spec.duration", 0.0, MAX_PLAN_PERIODS / rate, lo_open=True)
        t_start = _number(doc["t_start"], "t_start", 0.0, 1e9)
        if abs(t_start * rate - round(t_start * rate)) > 1e-6:
            raise MessageError(f"plan t_start = {t_start!r} is not "
                               f"on the grid of rate {rate:g} Hz")
        start, goal = _point(sp["start"], "spec.start"), _point(sp["goal"], "spec.goal")
        if sp["model"] not in ("rigid", "flexible"):
            raise MessageError(f"plan spec.model = {sp['model']!r} is not rigid or flexible")
        coef = doc["chebyshev"]
        if not isinstance(coef, list) or not 1 <= len(coef) <= MAX_PLAN_DEGREE + 1:
            raise MessageError(f"plan chebyshev is not a list of "
                               f"1..{MAX_PLAN_DEGREE + 1} coefficients")
        law = ChebLaw(T, [_number(c, "chebyshev coefficient") for c in coef])
        s0, s1 = float(law.taylor(0.0, 0)[0]), float(law.taylor(T, 0)[0])
        if abs(s0) > 1e-9 or abs(s1 - 1.0) > 1e-9:
            raise MessageError(f"plan law does not go from s = 0 to 1 "
                               f"(s(0) = {s0:.3g}, s(T) = {s1:.3g})")
        plan_id = doc["plan_id"]
        if not isinstance(plan_id, str) or not plan_id:
            raise MessageError("plan plan_id is not a string")
        traj = LineTrajectory(start, goal, law, sp["model"] == "rigid")
        crossings = doc.get("crossings", [])
        if not isinstance(crossings, list):
            raise MessageError("plan crossings is not a list")
        for c in crossings:
            t_s = _number(c["t_s"], "crossing t_s", 0.0, T)
            _, rel, _ = condition_residual(p, traj, t_s)
            traj.crossings.append(CrossingInfo(t_s,
                                               bool(c["imposed"]) and abs(rel) < CONDITION_TOL))
        return traj, t_start, rate, plan_id
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        if isinstance(e, MessageError):
            raise
        raise MessageError(f"plan document is malformed: {type(e).__name__}: {e}") from None
