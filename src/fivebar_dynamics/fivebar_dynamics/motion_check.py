"""The check of a whole motion C(s(t)), 0 <= t <= T, before anything runs it.

One definition for the planner (build_plan), the dynamics node (a plan document) and the CLI:
a motion is accepted only when, on a grid of `SAMPLES` instants plus the law's extrema,
- C stays within reach of both legs in the working mode (an overshoot of s beyond [0, 1] is
  allowed where the path's extension is reachable);
- no type 1 singularity is met: abs(kappa_1,i) >= TYPE1_MIN with the sign it starts with;
- it starts and ends at rest clear of type 2: abs(kappa_2) >= TYPE2_REST_MIN at t = 0 and T
  (at rest on the locus the springs cannot hold C along t_s);
- every sign change of kappa_2 in time is a crossing the plan declares (within one grid step),
  so no crossing goes without its condition or its flag;
- the start and the goal differ.
"""
from __future__ import annotations

import numpy as np

from .kinematics import KinematicsError, type1_measures, type2_measure

TYPE1_MIN = 1e-3            # abs(kappa_1,i) below this is a type 1 singularity
TYPE2_REST_MIN = 0.02       # abs(kappa_2) at rest at the start and the goal, at least
SAMPLES = 4001


class MotionError(ValueError):
    """The motion cannot run; the message names the instant, the point and the limit."""


def motion_grid(law, samples: int = SAMPLES):
    """Instants over [0, T]: a uniform grid and the law's interior extrema."""
    t = np.linspace(0.0, law.T, samples)
    ds = law.derivative(t, 1)
    turn = np.flatnonzero(np.sign(ds[:-1]) * np.sign(ds[1:]) < 0)
    return np.unique(np.concatenate([t, 0.5 * (t[turn] + t[turn + 1])]))


def type1_fault(p, x, y):
    """(leg, index, kappa_1) of the first sample at a type 1 singularity (abs(kappa_1,i) below
    TYPE1_MIN, or its sign changed from the first sample's), else None; KinematicsError when a
    sample is out of reach."""
    k11, k12 = type1_measures(p, x, y)
    for leg, k1 in ((1, k11), (2, k12)):
        bad = (np.abs(k1) < TYPE1_MIN) | (np.sign(k1) != np.sign(k1[0]))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            return leg, i, float(k1[i])
    return None


def check_rest(p, start, goal) -> None:
    """MotionError unless the start and the goal differ and each is clear of type 2 (at rest)."""
    if tuple(start) == tuple(goal):
        raise MotionError("start and goal are the same point: nothing to move")
    for (x, y), where in ((start, "starts"), (goal, "ends")):
        try:
            k2 = float(type2_measure(p, x, y))
        except KinematicsError as e:
            raise MotionError(f"the motion {where} out of reach: {e}") from None
        if abs(k2) < TYPE2_REST_MIN:
            raise MotionError(f"the motion {where} at rest at C = ({x:.9g}, {y:.9g}) m, "
                              f"{'on' if k2 == 0 else 'next to'} a type 2 singularity "
                              f"(kappa_2 = {k2:.3g}; at rest it must be at least "
                              f"{TYPE2_REST_MIN} in magnitude)")


def check_motion(p, traj, samples: int = SAMPLES) -> None:
    """MotionError unless the motion of `traj` (path and law, with its declared crossings)
    satisfies the module's rules for robot `p`."""
    check_rest(p, traj.start, traj.goal)
    t = motion_grid(traj.law, samples)
    s = traj.law(t)
    x, y = traj.point(s)
    try:
        fault = type1_fault(p, x, y)
    except KinematicsError as e:
        raise MotionError(f"the motion leaves the workspace: {e} (s = {_s_range(s)})") from None
    if fault is not None:
        leg, i, k1 = fault
        raise MotionError(f"the motion meets a type 1 singularity of leg {leg} at t = "
                          f"{t[i]:.6g} s, s = {s[i]:.6g}, C = ({x[i]:.6g}, {y[i]:.6g}) m "
                          f"(kappa_1 = {k1:.3g}, limit {TYPE1_MIN})")
    k2 = type2_measure(p, x, y)
    flips = np.flatnonzero(np.sign(k2[:-1]) * np.sign(k2[1:]) < 0)
    declared = [c.t_s for c in getattr(traj, "crossings", ())]
    step = 2.0 * traj.law.T / (samples - 1)
    for i in flips:
        tc = 0.5 * (t[i] + t[i + 1])
        if not any(abs(tc - ts) <= step for ts in declared):
            from scipy.optimize import brentq
            tc = brentq(lambda tt: float(type2_measure(p, *traj.point(traj.law(tt)))),
                        t[i], t[i + 1], xtol=1e-12)
            raise MotionError(f"the motion crosses a type 2 singularity at t = {tc:.6g} s, "
                              f"s = {float(traj.law(tc)):.6g}, that the plan does not declare "
                              f"(declared: {[round(v, 6) for v in declared] or 'none'})")


def _s_range(s) -> str:
    return f"{float(np.min(s)):.6g} .. {float(np.max(s)):.6g}"
