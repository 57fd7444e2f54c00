"""Plans C0 -> Cf with polynomial laws, through type 2 singularities.

Path: C(s) = C0 + s (Cf - C0), s in [0, 1], or the polynomial curve through waypoints
(WaypointPath). Before planning the whole path is checked:
reachable in the working mode and free of type 1 singularities. Every type 2 crossing
(root of kappa_2(s), see fivebar_dynamics.kinematics) is found to 1e-12 in s. At a crossing
where the condition is imposed the law gets s(t_s) = s*, s'(t_s) = the chosen speed and the
s''(t_s) that makes t_s . W_p = 0 (eq. 7), computed from the point-mass model for any
geometry, point and speed (W_p is affine in s'' at fixed s*, s').

Models: 'rigid' ends rest-to-rest to acceleration (degree 5, +3 per crossing);
'flexible' also zero jerk and snap at the ends (degree 9, +3 per crossing).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from fivebar_dynamics.dynamics import wrench_jets
from fivebar_dynamics.kinematics import KinematicsError, leg_jets, type2_measure
from fivebar_dynamics.motion_check import (SAMPLES, TYPE1_MIN, MotionError, check_motion,
                                           check_rest, type1_fault)
from fivebar_dynamics.params import RobotParams
from fivebar_dynamics.trajectory import (CONDITION_TOL, LinePath, PathTrajectory, WaypointPath,
                                         condition_residual)

from .polylaw import PolyLaw

MODELS = ("rigid", "flexible")


class PlanError(ValueError):
    """The requested plan cannot be built; the message says which input and why."""


@dataclass(frozen=True)
class PlanSpec:
    """What to plan. crossing_times / crossing_speeds: one per type 2 crossing, or None for the
    defaults t_s = s* T and s'(t_s) = 2 / T (the paper's 1 s and 1 for T = 2 s).
    crossing_derivatives: per crossing, the values of s^(3), s^(4), ... at t_s (1/s^3, ...):
    extra conditions that raise the law's degree by as many (None: the minimum-degree law); the
    free parameters of the law optimisation.
    waypoints: points (m) between start and goal: the path is then the polynomial curve through
    them (fivebar_dynamics.trajectory.WaypointPath) instead of the segment."""

    start: tuple = (0.1, 0.345)
    goal: tuple = (-0.1, 0.145)
    duration: float = 2.0
    model: str = "flexible"
    impose_crossings: bool = True
    crossing_times: tuple | None = None
    crossing_speeds: tuple | None = None
    case: str = "custom"
    crossing_derivatives: tuple | None = None
    waypoints: tuple | None = None


@dataclass
class Crossing:
    """A type 2 crossing of the path: where (s*, point), when (t_s) and the law there."""

    s_star: float
    point: tuple
    t_s: float
    imposed: bool
    speed: float
    sddot: float | None
    residual: float = math.nan
    residual_rel: float = math.nan
    t_s_vector: tuple = (math.nan, math.nan)

    @property
    def condition_met(self) -> bool:
        return self.imposed and abs(self.residual_rel) < CONDITION_TOL


class Plan(PathTrajectory):
    """A solved plan: the spec, the robot, the path, the law and its crossings."""

    def __init__(self, spec: PlanSpec, params: RobotParams, law: PolyLaw, crossings=(),
                 path=None):
        super().__init__(path or path_of(spec), law, spec.model == "rigid", crossings)
        self.spec = spec
        self.params = params

    def summary(self) -> dict:
        return {
            "case": self.spec.case, "model": self.spec.model, "duration": self.T,
            "start": list(self.spec.start), "goal": list(self.spec.goal),
            "degree": self.law.degree,
            "coefficients": self.law.monomial_seconds().tolist(),
            "conditions": [[c.t, c.order, c.value] for c in self.law.conditions],
            "residuals": self.law.residuals.tolist(),
            "max_residual": float(np.max(np.abs(self.law.residuals))),
            "relative_residuals": self.law.relative_residuals.tolist(),
            "max_relative_residual": float(np.max(np.abs(self.law.relative_residuals))),
            "condition_number": self.law.condition_number,
            "crossings": [{
                "t_s": c.t_s, "s_star": c.s_star, "point": list(c.point), "imposed": c.imposed,
                "speed": c.speed, "sddot": c.sddot, "residual_N": c.residual,
                "residual_rel": c.residual_rel, "condition_met": c.condition_met,
                "t_s_vector": list(c.t_s_vector)} for c in self.crossings],
        }


def _check_point(name, v):
    if (not isinstance(v, (tuple, list)) or len(v) != 2
            or not all(isinstance(c, (int, float)) and math.isfinite(c) for c in v)):
        raise PlanError(f"{name} = {v!r} is invalid: must be two finite numbers (x, y) in m")
    return (float(v[0]), float(v[1]))


def path_of(spec) -> LinePath | WaypointPath:
    """The path of a spec: the segment start -> goal, or the curve through its waypoints."""
    start = _check_point("start", spec.start)
    goal = _check_point("goal", spec.goal)
    if not spec.waypoints:
        if start == goal:
            raise PlanError("start and goal are the same point: nothing to plan")
        return LinePath(start, goal)
    pts = [start] + [_check_point(f"waypoint {i + 1}", w)
                     for i, w in enumerate(spec.waypoints)] + [goal]
    try:
        return WaypointPath(pts)
    except ValueError as e:
        raise PlanError(f"waypoints {list(spec.waypoints)}: {e}") from None


def _describe(path) -> str:
    if isinstance(path, LinePath):
        return f"the segment {path.start} -> {path.goal}"
    return f"the path through {[tuple(round(v, 6) for v in q) for q in path.points]}"


def check_segment(p: RobotParams, path, s_lo: float = 0.0, s_hi: float = 1.0,
                  samples: int = SAMPLES):
    """Sampled (s, kappa_2(s)) along the path over [s_lo, s_hi]; PlanError at the first bad
    point (out of reach, or a type 1 singularity)."""
    s = np.linspace(s_lo, s_hi, samples)
    x, y = path.point(s)
    try:
        fault = type1_fault(p, x, y)
    except KinematicsError as e:
        raise PlanError(f"{_describe(path)} leaves the workspace: {e}") from None
    if fault is not None:
        leg, i, k1 = fault
        raise PlanError(f"{_describe(path)} meets a type 1 singularity of leg "
                        f"{leg} near s = {s[i]:.6g}, C = ({x[i]:.6g}, {y[i]:.6g}) m "
                        f"(kappa_1 = {k1:.3g}, limit {TYPE1_MIN})")
    return s, type2_measure(p, x, y)


_CROSSINGS: dict = {}
CROSSINGS_KEPT = 64         # paths whose crossings are remembered (the oldest is forgotten first)


def find_crossings(p: RobotParams, path, s_lo: float = 0.0, s_hi: float = 1.0):
    """s* of every sign change of kappa_2 along the path, each to 1e-12 or better; remembered
    per model, path and interval (an optimisation solves hundreds of laws on one path)."""
    if isinstance(path, LinePath):
        key = (p, "line", path.start, path.goal, float(s_lo), float(s_hi))
    elif isinstance(path, WaypointPath):
        key = (p, "waypoints", tuple(path.points), float(s_lo), float(s_hi))
    else:
        return _find_crossings(p, path, s_lo, s_hi)
    roots = _CROSSINGS.get(key)
    if roots is None:
        roots = tuple(_find_crossings(p, path, s_lo, s_hi))
        if len(_CROSSINGS) >= CROSSINGS_KEPT:
            del _CROSSINGS[next(iter(_CROSSINGS))]
        _CROSSINGS[key] = roots
    return list(roots)


def _find_crossings(p: RobotParams, path, s_lo: float, s_hi: float):
    s, k2 = check_segment(p, path, s_lo, s_hi)

    def f(si):
        return type2_measure(p, *path.point(si))

    # imported here: scipy.optimize costs 0.3-0.6 s of CPU that every `fivebar` command would pay
    from scipy.optimize import brentq
    roots = []
    for i in np.flatnonzero(np.sign(k2[:-1]) * np.sign(k2[1:]) <= 0):
        if k2[i] == 0.0 and i > 0 and roots and abs(roots[-1] - s[i]) < 1e-15:
            continue
        if k2[i] == 0.0:
            roots.append(float(s[i]))
        elif k2[i + 1] != 0.0:
            roots.append(float(brentq(f, s[i], s[i + 1], xtol=1e-15, rtol=1e-15, maxiter=200)))
    return roots


def crossing_sddot(p: RobotParams, path, s_star, sdot):
    """s''(t_s) with t_s . W_p = 0 at the crossing: W_p is affine in s'' at fixed s*, s'."""
    r = []
    for sdd in (0.0, 1.0):
        c = path.jet([s_star, sdot, 0.5 * sdd])
        w = wrench_jets(p, leg_jets(p, c))
        r.append(w.N2[0])
    slope = r[1] - r[0]
    if slope == 0.0:
        raise PlanError(f"at the crossing s* = {s_star:.12g} the wrench t_s . W_p does not depend "
                        f"on s'': the condition cannot be met by the law")
    return -r[0] / slope


def build_plan(spec: PlanSpec, p: RobotParams | None = None) -> Plan:
    """Solve the law of a PlanSpec, with the crossing conditions where imposed."""
    p = p or RobotParams()
    path = path_of(spec)
    T = spec.duration
    if not (isinstance(T, (int, float)) and math.isfinite(T) and T > 0):
        raise PlanError(f"duration = {T!r} is invalid: must be a finite number > 0 (s)")
    if spec.model not in MODELS:
        raise PlanError(f"model = {spec.model!r} is invalid: must be one of {MODELS}")
    roots = find_crossings(p, path)
    try:
        check_rest(p, path.start, path.goal)
    except MotionError as e:
        raise PlanError(str(e)) from None
    end_order = 2 if spec.model == "rigid" else 4
    conds = []
    for k in range(end_order + 1):
        conds.append((0.0, k, 0.0))
        conds.append((float(T), k, 1.0 if k == 0 else 0.0))
    times = _per_crossing("crossing_times", spec.crossing_times, roots, [r * T for r in roots])
    speeds = _per_crossing("crossing_speeds", spec.crossing_speeds, roots, [2.0 / T] * len(roots))
    extra = None
    if spec.crossing_derivatives is not None:
        need = len(roots) if spec.impose_crossings else 0
        extra = _split_derivatives(spec.crossing_derivatives, need)
        if len(extra) != need:
            raise PlanError(f"crossing_derivatives has {len(extra)} list(s): need one per "
                            f"imposed type 2 crossing ({need})")
        if not all(math.isfinite(v) for e in extra for v in e):
            raise PlanError(f"crossing_derivatives {extra} must be finite numbers")
    crossings = []
    if spec.impose_crossings:
        for i, (r, ts, sd) in enumerate(zip(roots, times, speeds)):
            if not (0.0 < ts < T) or not math.isfinite(sd) or sd <= 0:
                raise PlanError(f"crossing {i + 1} (s* = {r:.6g}): need 0 < t_s = {ts} < {T} s "
                                f"and a finite speed s'(t_s) = {sd} > 0")
            sdd = crossing_sddot(p, path, r, sd)
            conds += [(ts, 0, r), (ts, 1, sd), (ts, 2, sdd)]
            conds += [(ts, 3 + j, v) for j, v in enumerate(extra[i] if extra else ())]
            crossings.append(Crossing(s_star=r, point=_pt(path, r), t_s=ts, imposed=True,
                                      speed=sd, sddot=sdd))
        if len(set(times)) != len(times):
            raise PlanError(f"crossing_times {times} must be distinct")
    law = PolyLaw(T, conds)
    if extra is not None:
        spec = dataclasses.replace(spec, crossing_derivatives=tuple(extra))
    plan = Plan(spec=spec, params=p, law=law, crossings=crossings, path=path)
    if not spec.impose_crossings:
        for r in roots:
            ts = _first_time(law, r)
            plan.crossings.append(Crossing(s_star=r, point=_pt(path, r), t_s=ts,
                                           imposed=False, speed=float(law.derivative(ts, 1)),
                                           sddot=None))
    _check_law(plan, roots)
    for c in plan.crossings:
        c.residual, c.residual_rel, c.t_s_vector = condition_residual(p, plan, c.t_s)
        if c.imposed and not c.condition_met:
            raise PlanError(f"the crossing condition t_s . W_p = 0 at t_s = {c.t_s:.9g} s cannot "
                            f"be met at this duration (relative residual {c.residual_rel:.3g}, "
                            f"tolerance {CONDITION_TOL:g})")
    try:
        check_motion(p, plan)
    except MotionError as e:
        raise PlanError(str(e)) from None
    return plan


def _split_derivatives(v, crossings):
    """Per-crossing lists of a crossing_derivatives value: a list per crossing, or one flat list
    of as many values for every crossing, one crossing after the other (a ROS parameter)."""
    v = list(v)
    if v and all(isinstance(e, (int, float)) for e in v):
        if crossings == 0 or len(v) % crossings:
            raise PlanError(f"crossing_derivatives has {len(v)} value(s): need the same number "
                            f"for each of the {crossings} imposed type 2 crossing(s)")
        m = len(v) // crossings
        v = [v[i * m:(i + 1) * m] for i in range(crossings)]
    try:
        return [tuple(float(c) for c in e) for e in v]
    except (TypeError, ValueError):
        raise PlanError(f"crossing_derivatives {v!r} must be lists of numbers") from None


def _pt(path, s):
    x, y = path.point(s)
    return (float(x), float(y))


def _per_crossing(name, given, roots, default):
    if given is None:
        return default
    given = [float(v) for v in given]
    if len(given) != len(roots):
        raise PlanError(f"{name} has {len(given)} value(s) but the path has {len(roots)} type 2 "
                        f"crossing(s) at s* = {[round(r, 9) for r in roots]}")
    return given


def _first_time(law: PolyLaw, s_star):
    from scipy.optimize import brentq
    t = np.linspace(0.0, law.T, SAMPLES)
    v = law(t) - s_star
    i = int(np.flatnonzero(np.sign(v[:-1]) * np.sign(v[1:]) <= 0)[0])
    return float(brentq(lambda tt: law(tt) - s_star, t[i], t[i + 1], xtol=1e-15, rtol=1e-15))


def _check_law(plan: Plan, roots):
    """Where the law overshoots the segment, the extension is checked as the segment was; each
    s* is met only at its crossing instant when the condition is imposed there."""
    law = plan.law
    t = np.linspace(0.0, law.T, SAMPLES)
    s = law(t)
    lo, hi = min(float(s.min()), 0.0), max(float(s.max()), 1.0)
    if lo < 0.0 or hi > 1.0:
        try:
            ext = find_crossings(plan.params, plan.path, lo, hi)
        except PlanError as e:
            raise PlanError(f"the law overshoots the segment to s in "
                            f"[{lo:.6g}, {hi:.6g}]: {e}") from None
        if len(ext) != len(roots):
            raise PlanError(f"the law overshoots the segment to s in [{lo:.6g}, {hi:.6g}] and "
                            f"meets another type 2 singularity there")
    for c, r in zip(plan.crossings, roots):
        v = s - r
        idx = np.flatnonzero(np.sign(v[:-1]) * np.sign(v[1:]) <= 0)
        times = t[idx]
        others = times[np.abs(times - c.t_s) > 2 * law.T / SAMPLES]
        if c.imposed and len(others):
            raise PlanError(f"the law passes the singularity s* = {r:.9g} again at t = "
                            f"{others[0]:.6g} s where the crossing condition is not imposed")


CASES = {
    "A1": dict(goal=(-0.1, 0.345), model="rigid", impose_crossings=False),
    "A2": dict(model="rigid", impose_crossings=False),
    "B": dict(model="rigid", impose_crossings=True),
    "C": dict(model="flexible", impose_crossings=False),
    "D": dict(model="flexible", impose_crossings=True),
}

PAPER_COEFFICIENTS = {
    "A1": [0, 0, 0, 1.25, -0.9375, 0.1875],
    "A2": [0, 0, 0, 1.25, -0.9375, 0.1875],
    "B": [0, 0, 0, -0.25851, 3.84228, -5.72792, 3.58909, -1.07101, 0.12606],
    "C": [0, 0, 0, 0, 0, 3.94, -6.56, 4.22, -1.23, 0.14],
    "D": [0, 0, 0, 0, 0, 7.28, -14.22, 6.80, 6.41, -9.77, 5.15, -1.28, 0.13],
}


def case_spec(name: str, **overrides) -> PlanSpec:
    """The paper's case as a PlanSpec (C0 = (0.1, 0.345), T = 2 s, t_s = 1 s, s'(t_s) = 1)."""
    key = name.upper()
    if key not in CASES:
        raise PlanError(f"case {name!r} is unknown: valid cases {', '.join(CASES)}")
    kw = dict(start=(0.1, 0.345), goal=(-0.1, 0.145), duration=2.0, case=key)
    kw.update(CASES[key])
    if kw["impose_crossings"]:
        kw.update(crossing_times=(1.0,), crossing_speeds=(1.0,))
    kw.update(overrides)
    return PlanSpec(**kw)
