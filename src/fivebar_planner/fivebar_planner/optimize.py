"""Law optimisation under the exact feedforward (no rclpy).

The free parameters of a plan (on its segment or waypoint path): per type 2 crossing its instant
t_s, its speed s'(t_s) and the values of s^(3), s^(4), ... at t_s (`extra` of them, PlanSpec
crossing_derivatives). Every boundary condition and every crossing condition (the s''(t_s) that
makes t_s . W_p = 0) is kept exactly by build_plan for any choice of them; the objective is the
peak motor torque of the flexible-joint feedforward (fivebar_dynamics.feedforward) over a grid.

- minimize_peak: the lowest peak |tau| for a given duration T: a coarse grid over (t_s, s'(t_s))
  of minimum-degree laws, then Nelder-Mead (deterministic) over all free parameters from the best
  grid point.
- minimize_time: the shortest T whose optimised law keeps |tau_i| <= tau_max for both motors
  over the whole motion (bisection on T; the check of each candidate is on a 10 kHz grid refined
  around its maxima).
- baseline_time: the same limit for the given spec's own law (the paper's), time-scaled:
  s_T(t) = s_T0(t T0 / T).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.optimize import minimize, minimize_scalar

from fivebar_common.limits import MAX_PERIODS
from fivebar_dynamics.feedforward import has_history, plan_history, torque_along
from fivebar_dynamics.params import RobotParams

from .plan import PlanError, PlanSpec, build_plan, find_crossings, path_of
from .polylaw import LawError

SEARCH_RATE = 2000.0            # Hz: the grid of the objective while searching
CHECK_RATE = 10000.0            # Hz: the grid of a final check, refined around its maxima
# the coarse grid the search starts from: every crossing at t_s = (s* + d) T and
# s'(t_s) = b 2 / T, for each d and b
GRID_TS_OFFSET = (-0.1, -0.05, 0.0, 0.05, 0.1)
GRID_SPEED = (0.6, 0.8, 1.0, 1.2, 1.4)
INFEASIBLE = 1e9                # objective of parameters that give no valid law


def _grid_size(T: float, rate: float) -> int:
    """Samples of a grid of `rate` over [0, T]; PlanError past MAX_PERIODS (a bound checked
    before the grid is allocated)."""
    n = int(math.ceil(T * rate)) + 1
    if n > MAX_PERIODS:
        raise PlanError(f"a duration of {T:g} s gives a search grid of {n} instants at "
                        f"{rate:g} Hz: at most {MAX_PERIODS} (a shorter duration)")
    return n


def peak_torque(plan, p: RobotParams, rate: float = SEARCH_RATE, drive=None) -> float:
    """max over both motors of |tau_i(t)| on a grid of the given rate over [0, T], N m; drive:
    the harmonic drives the feedforward knows (None: the paper's linear springs)."""
    n = max(2, _grid_size(plan.T, rate))
    tau = torque_along(p, plan, np.linspace(0.0, plan.T, n), drive=drive)
    return float(np.max(np.abs(tau)))


def checked_peak(plan, p: RobotParams, rate: float = CHECK_RATE, drive=None) -> tuple:
    """(peak |tau|, t at the peak): a grid of the given rate, each of its 8 largest local maxima
    refined by a bounded scalar search within one grid step."""
    n = max(3, _grid_size(plan.T, rate))
    t = np.linspace(0.0, plan.T, n)
    # the lost motion and hysteresis the drive follows along the plan: once for every instant
    history = plan_history(p, plan, drive) if has_history(drive) else None
    a = np.abs(torque_along(p, plan, t, drive=drive, history=history))
    best, t_best = float(a.max()), float(t[np.argmax(a.max(axis=1))])
    h = t[1] - t[0]
    for m in (0, 1):
        v = a[:, m]
        peaks = np.flatnonzero((v[1:-1] >= v[:-2]) & (v[1:-1] >= v[2:])) + 1
        for i in peaks[np.argsort(v[peaks])[::-1][:8]]:
            r = minimize_scalar(
                lambda tt: -abs(float(torque_along(p, plan, np.array([tt]), drive=drive,
                                                   history=history)[0, m])),
                bounds=(max(0.0, t[i] - h), min(plan.T, t[i] + h)), method="bounded",
                options={"xatol": 1e-9})
            if -r.fun > best:
                best, t_best = float(-r.fun), float(r.x)
    return best, t_best


@dataclasses.dataclass
class Optimum:
    """An optimised plan: its spec, the solved plan, its peak torque (search grid and checked)
    and the number of objective evaluations."""

    spec: PlanSpec
    plan: object
    peak: float
    checked_peak: float
    t_peak: float
    evaluations: int


def _spec(base: PlanSpec, roots, T: float, x, extra: int) -> PlanSpec:
    """The spec of free parameters x: per crossing t_s / T, s'(t_s) T / 2, then s^(3+j) T^(3+j)."""
    per = 2 + extra
    times, speeds, derivs = [], [], []
    for i in range(len(roots)):
        xi = x[i * per:(i + 1) * per]
        times.append(float(xi[0]) * T)
        speeds.append(float(xi[1]) * 2.0 / T)
        derivs.append(tuple(float(v) / T ** (3 + j) for j, v in enumerate(xi[2:])))
    return dataclasses.replace(base, duration=float(T), crossing_times=tuple(times),
                               crossing_speeds=tuple(speeds),
                               crossing_derivatives=tuple(derivs) if extra else None)


def grid_specs(base: PlanSpec, p: RobotParams, T: float | None = None):
    """The coarse grid's minimum-degree specs: each crossing at t_s = (s* + d) T with
    s'(t_s) = 2 b / T, d in GRID_TS_OFFSET, b in GRID_SPEED."""
    T = float(base.duration if T is None else T)
    roots = find_crossings(p, path_of(base))
    for d in GRID_TS_OFFSET:
        for b in GRID_SPEED:
            yield _spec(base, roots, T, np.array([v for r in roots for v in (r + d, b)]), 0)


def law_parameters(plan, extra: int):
    """Free parameters that reproduce a plan's law exactly (its own derivatives at t_s)."""
    T = plan.T
    x = []
    for c in plan.crossings:
        x += [c.t_s / T, c.speed * T / 2.0]
        x += [float(plan.law.derivative(c.t_s, 3 + j)) * T ** (3 + j) for j in range(extra)]
    return np.array(x)


def minimize_peak(base: PlanSpec, p: RobotParams, extra: int = 2, T: float | None = None,
                  x0=None, max_evaluations: int = 800, restarts: int = 1, drive=None) -> Optimum:
    """The lowest peak |tau| at duration T (default base.duration) over the free parameters:
    Nelder-Mead from x0 (default: the best point of the coarse grid), restarted `restarts`
    times from its result with a fresh simplex (each run at most max_evaluations)."""
    T = float(base.duration if T is None else T)
    roots = find_crossings(p, path_of(base))
    if not roots or not base.impose_crossings:
        raise PlanError("the law optimisation needs a path with imposed type 2 crossings")
    count = [0]

    def objective(x):
        count[0] += 1
        try:
            return peak_torque(build_plan(_spec(base, roots, T, x, extra), p), p, drive=drive)
        except (PlanError, LawError, ValueError):
            return INFEASIBLE

    if x0 is None:
        best = None
        for spec in grid_specs(base, p, T):
            try:
                plan = build_plan(spec, p)
            except (PlanError, LawError, ValueError):
                continue
            count[0] += 1
            f = peak_torque(plan, p, drive=drive)
            if best is None or f < best[0]:
                best = (f, plan)
        if best is None:
            raise PlanError(f"no law on the coarse grid is valid at T = {T:g} s")
        x0 = law_parameters(best[1], extra)
    x = np.asarray(x0, dtype=float)
    for _ in range(1 + restarts):
        scale = np.maximum(np.abs(x), 0.05)
        r = minimize(lambda z: objective(z * scale), x / scale, method="Nelder-Mead",
                     options={"maxfev": max_evaluations, "xatol": 1e-5, "fatol": 1e-6,
                              "adaptive": True})
        x = r.x * scale
    spec = _spec(base, roots, T, x, extra)
    plan = build_plan(spec, p)
    peak, t_peak = checked_peak(plan, p, drive=drive)
    # r.fun: the search-grid peak at x, as the objective computed it
    return Optimum(spec, plan, float(r.fun), peak, t_peak, count[0])


def planned_law(spec: PlanSpec, p: RobotParams, drive=None, evaluations: int = 100,
                start: RobotParams | None = None):
    """The plan of spec's motion with the law of least peak torque for model p and its drive
    (minimize_peak, at most `evaluations`), from spec's own law solved with `start` (default p):
    the crossing planned for an identified machine."""
    extra = len(spec.crossing_derivatives[0]) if spec.crossing_derivatives else 2
    x0 = law_parameters(build_plan(spec, p if start is None else start), extra)
    return minimize_peak(spec, p, extra, spec.duration, x0=x0, restarts=0,
                         max_evaluations=evaluations, drive=drive).plan


def _bisect(feasible, lo: float, hi: float, rel: float):
    """Shortest T in [lo, hi] with feasible(T), feasible(hi) known true (monotone in T)."""
    while hi - lo > rel * hi:
        mid = 0.5 * (lo + hi)
        if feasible(mid):
            hi = mid
        else:
            lo = mid
    return hi


def time_scaled(base: PlanSpec, p: RobotParams, T: float, plan0=None):
    """The plan of `base`'s law time-scaled to duration T: s_T(t) = s_T0(t T0 / T), i.e. each
    t_s scaled by T / T0 and s^(k)(t_s) by (T0 / T)^k (the crossing condition holds again: at
    fixed s*, W_p scales with (T0 / T)^2 as a whole). plan0: base already solved."""
    plan0 = build_plan(base, p) if plan0 is None else plan0
    g = plan0.T / T
    return build_plan(dataclasses.replace(
        base, duration=float(T), crossing_times=tuple(c.t_s / g for c in plan0.crossings),
        crossing_speeds=tuple(c.speed * g for c in plan0.crossings),
        crossing_derivatives=None if base.crossing_derivatives is None else tuple(
            tuple(v * g ** (3 + j) for j, v in enumerate(e))
            for e in plan0.spec.crossing_derivatives)), p)


def baseline_time(base: PlanSpec, p: RobotParams, tau_max: float, rel: float = 1e-4, drive=None):
    """(T, plan, checked peak) of base's law (the paper's) time-scaled to |tau| <= tau_max."""
    plan0 = build_plan(base, p)

    def plan_at(T):
        return time_scaled(base, p, T, plan0)

    hi = float(base.duration)
    while checked_peak(plan_at(hi), p, SEARCH_RATE, drive)[0] > tau_max:
        hi *= 2.0
        if hi > 1e4:
            raise PlanError(f"no duration up to 1e4 s keeps |tau| <= {tau_max:g} N m")
    T = _bisect(lambda T: checked_peak(plan_at(T), p, drive=drive)[0] <= tau_max, 0.0, hi, rel)
    plan = plan_at(T)
    return T, plan, checked_peak(plan, p, drive=drive)[0]


def minimize_time(base: PlanSpec, p: RobotParams, tau_max: float, extra: int = 2,
                  rel: float = 2e-3, progress=None, drive=None):
    """(T, Optimum, baseline (T, plan, peak)): the shortest T whose optimised law keeps
    |tau_i| <= tau_max over the whole motion (checked on a 10 kHz grid refined at its maxima)."""
    if not (tau_max > 0 and math.isfinite(tau_max)):
        raise PlanError(f"torque limit {tau_max!r} is invalid: must be a finite number > 0 N m")
    Tb, plan_b, peak_b = baseline_time(base, p, tau_max, drive=drive)
    found = {}
    warm = [None]

    def feasible(T):
        opt = minimize_peak(base, p, extra, T, x0=warm[0],
                            restarts=0 if warm[0] is not None else 1, drive=drive)
        if progress:
            progress(T, opt.checked_peak)
        if opt.checked_peak <= tau_max:
            found[T] = opt
            warm[0] = law_parameters(opt.plan, extra)
            return True
        return False

    if not feasible(Tb):
        raise PlanError(f"the optimised law at the baseline's T = {Tb:.6g} s exceeds "
                        f"{tau_max:g} N m")
    T = _bisect(feasible, 0.5 * Tb, Tb, rel)
    return T, found[T], (Tb, plan_b, peak_b)
