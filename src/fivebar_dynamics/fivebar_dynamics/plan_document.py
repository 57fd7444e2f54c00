"""The plan as a JSON document (`fivebar/plan`, std_msgs/String, transient local): what is
executed, from when, and how it was solved; written by the planner, read back into the model's
trajectory by the dynamics node and the analysis. No rclpy here."""
from __future__ import annotations

import hashlib
import json
import math
import re
from typing import NamedTuple

from fivebar_common.limits import MAX_PERIODS, RATE_MAX
from fivebar_common.ros_interface import MessageError

from .motion_check import MotionError, check_motion
from .params import RobotParams
from .trajectory import (CONDITION_TOL, ChebLaw, CrossingInfo, LineTrajectory, PathTrajectory,
                         WaypointPath, condition_residual)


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
    if getattr(plan.spec, "waypoints", None):
        doc["spec"]["waypoints"] = [[float(v) for v in w] for w in plan.spec.waypoints]
    extra = getattr(plan.spec, "crossing_derivatives", None)
    if extra:
        doc["spec"]["crossing_derivatives"] = [[float(v) for v in e] for e in extra]
    in_spec = ("case", "model", "duration", "start", "goal")
    doc.update({k: v for k, v in plan.summary().items() if k not in in_spec})
    body = json.dumps({k: doc[k] for k in ("spec", "robot", "chebyshev", "t_start", "rate")},
                      sort_keys=True)
    doc["plan_id"] = hashlib.sha256(body.encode()).hexdigest()[:16]
    return doc


# a plan's table is evaluated whole: bound the work before it starts
MAX_PLAN_PERIODS = MAX_PERIODS
MAX_PLAN_DEGREE = 200
MAX_WAYPOINTS = 20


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
    if not isinstance(doc.get("robot"), dict):
        raise MessageError("plan robot is not a mapping")
    return RobotParams(**{k: (math.inf if v == "inf" else v) for k, v in doc["robot"].items()})


MAX_DOCUMENT_BYTES = 1_000_000      # a plan document of the largest law and waypoint path: ~30 kB
PLAN_ID = re.compile(r"[0-9A-Za-z._-]{1,64}")


def parse_document(text) -> dict:
    """The JSON object of a fivebar/plan message; MessageError saying what was expected."""
    n = len(text)
    head = " ".join(repr(text[:40]).split())
    if n > MAX_DOCUMENT_BYTES:
        raise MessageError(f"plan message of {n} characters: a plan document (JSON, format "
                           f"fivebar.plan/1) has at most {MAX_DOCUMENT_BYTES}")
    try:
        doc = json.loads(text)
    except ValueError as e:
        raise MessageError(f"plan message is not JSON ({e}; it starts {head}): expected a plan "
                           f"document, format fivebar.plan/1") from None
    if not isinstance(doc, dict):
        raise MessageError(f"plan message is JSON but not an object (it starts {head}): "
                           f"expected a plan document, format fivebar.plan/1")
    return doc


class PlanTrajectory(NamedTuple):
    """A plan document made a trajectory: the trajectory (plan time from 0 to its T, s), the
    sim time its plan time 0 is at (t_start, s), the control rate (Hz) and the plan's id."""
    traj: object
    t_start: float
    rate: float
    plan_id: str


def trajectory_from_document(doc, p) -> PlanTrajectory:
    """The PlanTrajectory of a plan document, for robot parameters p.

    Every field is checked (finite numbers, duration > 0, rate, t_start on the rate's grid, at
    most MAX_PLAN_PERIODS periods, the robot equal to p's); the law is rebuilt from its Chebyshev
    coefficients and must go from s = 0 to s = 1; each crossing's condition is checked again with
    p. MessageError says what is wrong.
    """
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
        rate = _number(doc["rate"], "rate", 0.0, RATE_MAX, lo_open=True)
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
        if not isinstance(plan_id, str) or not PLAN_ID.fullmatch(plan_id):
            raise MessageError(f"plan plan_id {plan_id!r:.80} is invalid: must be 1..64 of "
                               f"0-9 A-Z a-z . _ -")
        wps = sp.get("waypoints")
        if wps is None:
            traj = LineTrajectory(start, goal, law, sp["model"] == "rigid")
        else:
            if not isinstance(wps, list) or not 1 <= len(wps) <= MAX_WAYPOINTS:
                raise MessageError(f"plan spec.waypoints is not a list of "
                                   f"1..{MAX_WAYPOINTS} points")
            pts = [start] + [_point(w, "spec.waypoints") for w in wps] + [goal]
            try:
                path = WaypointPath(pts)
            except ValueError as e:
                raise MessageError(f"plan spec.waypoints: {e}") from None
            traj = PathTrajectory(path, law, sp["model"] == "rigid")
        crossings = doc.get("crossings", [])
        if not isinstance(crossings, list):
            raise MessageError("plan crossings is not a list")
        for c in crossings:
            t_s = _number(c["t_s"], "crossing t_s", 0.0, T)
            _, rel, _ = condition_residual(p, traj, t_s)
            traj.crossings.append(CrossingInfo(t_s,
                                               bool(c["imposed"]) and abs(rel) < CONDITION_TOL))
        try:
            check_motion(p, traj)
        except MotionError as e:
            raise MessageError(f"plan motion: {e}") from None
        return PlanTrajectory(traj, t_start, rate, plan_id)
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        if isinstance(e, MessageError):
            raise
        raise MessageError(f"plan document is malformed: {type(e).__name__}: {e}") from None
