"""The suite's ROS interface in standard message types: names, encodings, checks.

No rclpy here: these functions fill and read message objects, so they are testable offline.

Setpoint (`fivebar/setpoint`, sensor_msgs/JointState): header.stamp = the instant (sim time),
frame_id = 'base'; `name` lists channels and `position` holds their values (velocity and
effort are empty): SETPOINT_CHANNELS, i.e. C and its derivatives 1..4 (m, m/s, ... m/s^4),
the actuated link setpoints q_1, q_2 (joint_a, joint_e) with derivatives 1..4 (rad, rad/s, ...),
and the path parameter s with derivatives 1..4.

Plan (`fivebar/plan`, std_msgs/String, transient local): a JSON document, see plan_document().

Command (`fivebar/joint_command`, sensor_msgs/JointState): names motor_1, motor_2; effort = the
motor torques (N m) to apply over the control period that starts at header.stamp.
"""
from __future__ import annotations

import hashlib
import json
import math

import numpy as np

from . import jet as J
from .kinematics import leg_jets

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


def stamp_to_sec(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def stamp_to_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def set_stamp_ns(stamp, ns: int):
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)


def sec_to_ns(t: float) -> int:
    return int(round(t * 1e9))


def setpoint_values(plan, p, tau):
    """Channel values (in SETPOINT_CHANNELS order) at plan time tau, clipped to [0, T]."""
    tau = min(max(float(tau), 0.0), plan.T)
    s = plan.law.taylor(tau, SETPOINT_ORDER)
    c = plan.c_jet(tau, SETPOINT_ORDER)
    lj = leg_jets(p, c)
    out = []
    for j in (c[0], c[1], lj.q1, lj.q2, s):
        out += J.to_derivatives(j)
    return out


def fill_setpoint(msg, stamp_ns: int, values):
    """Fill a setpoint message (a message object may be reused: its names are kept)."""
    set_stamp_ns(msg.header.stamp, stamp_ns)
    if msg.header.frame_id != FRAME:
        msg.header.frame_id = FRAME
        msg.name = list(SETPOINT_CHANNELS)
    msg.position = values
    return msg


_CHANNELS = list(SETPOINT_CHANNELS)
_INV_FACT = [1.0 / math.factorial(j) for j in range(len(DERIV_SUFFIX))]


def read_setpoint(msg):
    """(stamp_ns, C jet as Taylor coefficient lists) from a setpoint; MessageError if malformed."""
    if msg.name != _CHANNELS:
        raise MessageError(f"setpoint channels {list(msg.name)[:4]}... are not the documented "
                           f"{len(SETPOINT_CHANNELS)} channels")
    vals = msg.position
    if len(vals) != len(_CHANNELS) or not all(math.isfinite(v) for v in vals):
        raise MessageError("setpoint values must be finite, one per channel")
    n = len(DERIV_SUFFIX)
    cx = [vals[j] * _INV_FACT[j] for j in range(n)]
    cy = [vals[n + j] * _INV_FACT[j] for j in range(n)]
    return stamp_to_ns(msg.header.stamp), (cx, cy)


def fill_command(msg, stamp_ns: int, tau):
    set_stamp_ns(msg.header.stamp, stamp_ns)
    msg.name = list(MOTORS)
    msg.effort = [float(tau[0]), float(tau[1])]
    return msg


_MOTORS = list(MOTORS)


def read_command(msg):
    """(stamp_ns, (tau_1, tau_2)) from a joint command; MessageError if malformed."""
    names = msg.name
    if names == _MOTORS and len(msg.effort) == 2:
        tau = (float(msg.effort[0]), float(msg.effort[1]))
        if math.isfinite(tau[0]) and math.isfinite(tau[1]):
            return stamp_to_ns(msg.header.stamp), tau
    names = list(names)
    if sorted(names) != sorted(MOTORS) or len(names) != 2:
        raise MessageError(f"joint command names {names} must be exactly {list(MOTORS)}")
    if len(msg.effort) != 2:
        raise MessageError(f"joint command effort has {len(msg.effort)} values, need 2 (N m)")
    eff = dict(zip(names, (float(v) for v in msg.effort)))
    tau = (eff["motor_1"], eff["motor_2"])
    if not all(math.isfinite(v) for v in tau):
        raise MessageError(f"joint command effort {list(tau)} is not finite")
    return stamp_to_ns(msg.header.stamp), tau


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
            "crossing_times": None if plan.spec.crossing_times is None else list(plan.spec.crossing_times),
            "crossing_speeds": None if plan.spec.crossing_speeds is None else list(plan.spec.crossing_speeds),
        },
        "robot": {k: (v if not (isinstance(v, float) and math.isinf(v)) else "inf")
                  for k, v in plan.params.to_dict().items()},
        "chebyshev": [float(c) for c in plan.law.cheb],
    }
    doc.update({k: v for k, v in plan.summary().items() if k not in ("case", "model", "duration",
                                                                       "start", "goal")})
    body = json.dumps({k: doc[k] for k in ("spec", "robot", "chebyshev", "t_start", "rate")}, sort_keys=True)
    doc["plan_id"] = hashlib.sha256(body.encode()).hexdigest()[:16]
    return doc


def trajectory_from_document(doc: dict, p):
    """(trajectory, t_start, rate, plan_id) from a plan document, for robot parameters p.

    The law is rebuilt from its Chebyshev coefficients; each crossing's condition is checked
    again with p. MessageError if the document is malformed or made for another robot.
    """
    from .params import RobotParams
    from .trajectory import CONDITION_TOL, ChebLaw, CrossingInfo, LineTrajectory, condition_residual

    try:
        if doc.get("format") != "fivebar.plan/1":
            raise MessageError(f"plan format {doc.get('format')!r} is not fivebar.plan/1")
        robot = {k: (math.inf if v == "inf" else v) for k, v in doc["robot"].items()}
        theirs = RobotParams(**robot)
        if theirs.to_dict() != p.to_dict():
            diff = [k for k, v in p.to_dict().items() if theirs.to_dict()[k] != v]
            raise MessageError(f"the plan was made for other robot parameters ({', '.join(diff)})")
        sp = doc["spec"]
        law = ChebLaw(float(sp["duration"]), doc["chebyshev"])
        traj = LineTrajectory(sp["start"], sp["goal"], law, sp["model"] == "rigid")
        for c in doc.get("crossings", []):
            _, rel, _ = condition_residual(p, traj, c["t_s"])
            traj.crossings.append(CrossingInfo(float(c["t_s"]), bool(c["imposed"]) and abs(rel) < CONDITION_TOL))
        return traj, float(doc["t_start"]), float(doc["rate"]), str(doc["plan_id"])
    except (KeyError, TypeError, ValueError) as e:
        if isinstance(e, MessageError):
            raise
        raise MessageError(f"plan document is malformed: {e}") from None
