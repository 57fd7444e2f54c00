"""Trajectories the feedforward follows: a Chebyshev law s(t) on a path C(s), s in [0, 1]: the
straight segment C0 -> Cf or a smooth curve through waypoints.

The planner solves the law (fivebar_planner); this module only evaluates it, so that the
dynamics node can follow a published plan without the planner.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import chebyshev as cheb

from .dynamics import crossing_residual, wrench_jets
from .kinematics import leg_jets

CONDITION_TOL = 1e-9


class ChebLaw:
    """s(t) = sum c_j T_j(2 t / T - 1) on [0, T]; derivatives are Chebyshev series too."""

    def __init__(self, T: float, coef):
        self.T = float(T)
        self.cheb = np.asarray(coef, dtype=float)
        self.degree = len(self.cheb) - 1
        d = [self.cheb]
        for _ in range(self.degree):
            d.append(cheb.chebder(d[-1]))
        self._dcheb = [[float(v) for v in c] for c in d]
        self._table = np.zeros((self.degree + 1, self.degree + 1))   # [k, j]: the k-th's c_j
        for k, c in enumerate(self._dcheb):
            self._table[k, :len(c)] = c

    def taylor(self, t, order: int):
        """Normalised Taylor coefficients [s, s', s''/2, ...] at t (float or array), Clenshaw."""
        t = np.asarray(t, dtype=float) if isinstance(t, np.ndarray) else t
        u = 2.0 * t / self.T - 1.0
        if isinstance(u, np.ndarray) and order > 0:
            return self._coefficients(u, order)
        return [self._coefficient(u, k) for k in range(order + 1)]

    def _coefficients(self, u, order: int):
        """[_coefficient(u, k) for k <= order] for an array u, the orders' recurrences run
        together: at each j every order whose series has a j-th term takes the step it takes
        alone, so each value is the same to the bit."""
        K = min(order, self.degree)
        b1 = np.broadcast_to(0.0 * u, (K + 1,) + u.shape).copy()
        b2 = b1.copy()
        u2 = 2.0 * u
        for j in range(self.degree, 0, -1):
            m = min(K, self.degree - j) + 1         # orders k <= degree - j have a j-th term
            c = self._table[:m, j].reshape((m,) + (1,) * u.ndim)
            step = c + u2 * b1[:m] - b2[:m]
            b2[:m] = b1[:m]
            b1[:m] = step
        c0 = self._table[:K + 1, 0].reshape((K + 1,) + (1,) * u.ndim)
        scale = np.array([(2.0 / self.T) ** k / math.factorial(k) for k in range(K + 1)])
        out = list((c0 + u * b1 - b2) * scale.reshape((K + 1,) + (1,) * u.ndim))
        return out + [0.0 * u for _ in range(order - K)]

    def _coefficient(self, u, k: int):
        """s^(k) / k! at the scaled time u (Clenshaw on the k-th derivative's series)."""
        if k > self.degree:
            return 0.0 * u
        c = self._dcheb[k]
        b1 = 0.0 * u
        b2 = 0.0 * u
        u2 = 2.0 * u
        for j in range(len(c) - 1, 0, -1):
            b1, b2 = c[j] + u2 * b1 - b2, b1
        return (c[0] + u * b1 - b2) * ((2.0 / self.T) ** k / math.factorial(k))

    def derivative(self, t, k: int = 0):
        """s^(k)(t)."""
        t = np.asarray(t, dtype=float) if isinstance(t, np.ndarray) else t
        return self._coefficient(2.0 * t / self.T - 1.0, k) * math.factorial(k)

    def __call__(self, t):
        return self.taylor(t, 0)[0]


@dataclass
class CrossingInfo:
    t_s: float
    condition_met: bool


class LinePath:
    """The straight segment C(s) = C0 + s (Cf - C0), s in [0, 1]."""

    def __init__(self, start, goal):
        self.start = (float(start[0]), float(start[1]))
        self.goal = (float(goal[0]), float(goal[1]))

    def point(self, s):
        (x0, y0), (xf, yf) = self.start, self.goal
        return x0 + s * (xf - x0), y0 + s * (yf - y0)

    def jet(self, s):
        """Jet of C from the normalised Taylor coefficients s = [s, s', s''/2, ...]."""
        (x0, y0), (xf, yf) = self.start, self.goal
        dx, dy = xf - x0, yf - y0
        return ([x0 + s[0] * dx] + [c * dx for c in s[1:]],
                [y0 + s[0] * dy] + [c * dy for c in s[1:]])


class WaypointPath:
    """The polynomial curve through C0, the waypoints and Cf: per coordinate the polynomial of
    least degree in s with C(s_i) = P_i at chord-length knots s_i (s_0 = 0, s_n = 1). Smooth to
    every order, so its jets compose exactly with the law's (the crossing series needs order
    24)."""

    def __init__(self, points):
        pts = np.array([[float(v) for v in q] for q in points])
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3:
            raise ValueError("a waypoint path needs the start, at least one waypoint, the goal")
        chords = np.hypot(*np.diff(pts, axis=0).T)
        if np.any(chords <= 0):
            raise ValueError("consecutive waypoints must differ")
        self.points = [(float(q[0]), float(q[1])) for q in pts]
        self.knots = np.concatenate(([0.0], np.cumsum(chords) / chords.sum()))
        V = np.vander(self.knots, len(pts), increasing=True)
        self.coef = [np.linalg.solve(V, pts[:, i]) for i in range(2)]
        # normalised Taylor coefficients of each coordinate's derivatives, as polynomials in s
        self._d = []
        for c in self.coef:
            ders, cur = [], c
            for k in range(len(c)):
                ders.append(cur / math.factorial(k))
                cur = np.polynomial.polynomial.polyder(cur)
            self._d.append(ders)
        self.start, self.goal = self.points[0], self.points[-1]

    def point(self, s):
        pv = np.polynomial.polynomial.polyval
        return pv(s, self.coef[0]), pv(s, self.coef[1])

    def jet(self, s):
        """Jet of C(s(t)) from s's normalised Taylor coefficients: the Taylor series of the
        polynomial at s_0 composed with delta = s - s_0 (truncated products)."""
        pv = np.polynomial.polynomial.polyval
        order = len(s) - 1
        zero = 0.0 * s[0]
        delta = [zero] + list(s[1:])
        powers = [[1.0 + zero] + [zero] * order]
        for _ in range(1, len(self.coef[0])):
            prev = powers[-1]
            powers.append([sum(prev[i] * delta[m - i] for i in range(m + 1))
                           for m in range(order + 1)])
        out = []
        for ders in self._d:
            taylor = [pv(s[0], d) for d in ders]
            out.append([sum(taylor[k] * powers[k][m] for k in range(len(taylor)))
                        for m in range(order + 1)])
        return out[0], out[1]


class PathTrajectory:
    """C(t) = path(s(t)): a path in s in [0, 1] (LinePath, WaypointPath) and a law s(t)."""

    def __init__(self, path, law: ChebLaw, rigid: bool, crossings=()):
        self.path = path
        self.start, self.goal = path.start, path.goal
        self.law = law
        self.rigid = rigid
        self.crossings = list(crossings)

    @property
    def T(self) -> float:
        return self.law.T

    def plan_time(self, t):
        """Time within the plan, held at its ends: before 0 the robot waits at the start, after T
        at the goal."""
        return np.clip(np.asarray(t, dtype=float), 0.0, self.T)

    def c_jet(self, t, order: int):
        """Jet of C at t (float or array): ([x, x', x''/2, ...], [y, ...])."""
        return self.path.jet(self.law.taylor(t, order))

    def point(self, s):
        return self.path.point(s)


class LineTrajectory(PathTrajectory):
    """C(t) = C0 + s(t) (Cf - C0)."""

    def __init__(self, start, goal, law: ChebLaw, rigid: bool, crossings=()):
        super().__init__(LinePath(start, goal), law, rigid, crossings)


def condition_residual(p, traj, t_s: float):
    """t_s . W_p (N), the same relative to |W_p|, and the twist t_s at instant t_s."""
    lj = leg_jets(p, traj.c_jet(float(t_s), 2))
    res, rel = crossing_residual(p, wrench_jets(p, lj))
    return float(res), float(rel), (-lj.R[1][0] / p.L2, lj.R[0][0] / p.L2)
