"""Trajectories the feedforward follows: a Chebyshev law s(t) on a straight segment C0 -> Cf.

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

    def taylor(self, t, order: int):
        """Normalised Taylor coefficients [s, s', s''/2, ...] at t (float or array), Clenshaw."""
        t = np.asarray(t, dtype=float) if isinstance(t, np.ndarray) else t
        u = 2.0 * t / self.T - 1.0
        g = 2.0 / self.T
        out = []
        for k in range(order + 1):
            if k > self.degree:
                out.append(0.0 * u)
                continue
            c = self._dcheb[k]
            b1 = 0.0 * u
            b2 = 0.0 * u
            u2 = 2.0 * u
            for j in range(len(c) - 1, 0, -1):
                b1, b2 = c[j] + u2 * b1 - b2, b1
            out.append((c[0] + u * b1 - b2) * (g ** k / math.factorial(k)))
        return out

    def derivative(self, t, k: int = 0):
        """s^(k)(t)."""
        return self.taylor(t, k)[k] * math.factorial(k)

    def __call__(self, t):
        return self.taylor(t, 0)[0]


@dataclass
class CrossingInfo:
    t_s: float
    condition_met: bool


class LineTrajectory:
    """C(t) = C0 + s(t) (Cf - C0)."""

    def __init__(self, start, goal, law: ChebLaw, rigid: bool, crossings=()):
        self.start = (float(start[0]), float(start[1]))
        self.goal = (float(goal[0]), float(goal[1]))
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
        s = self.law.taylor(t, order)
        (x0, y0), (xf, yf) = self.start, self.goal
        dx, dy = xf - x0, yf - y0
        return ([x0 + s[0] * dx] + [c * dx for c in s[1:]],
                [y0 + s[0] * dy] + [c * dy for c in s[1:]])

    def point(self, s):
        (x0, y0), (xf, yf) = self.start, self.goal
        return x0 + s * (xf - x0), y0 + s * (yf - y0)


def condition_residual(p, traj, t_s: float):
    """t_s . W_p (N), the same relative to |W_p|, and the twist t_s at instant t_s."""
    lj = leg_jets(p, traj.c_jet(float(t_s), 2))
    res, rel = crossing_residual(p, wrench_jets(p, lj))
    return float(res), float(rel), (-lj.R[1][0] / p.L2, lj.R[0][0] / p.L2)
