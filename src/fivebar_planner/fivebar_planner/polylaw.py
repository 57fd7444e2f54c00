"""Polynomial motion laws s(t) solved from boundary conditions.

A condition is (instant t_i in s, derivative order k_i, value v_i): s^(k_i)(t_i) = v_i. With m
conditions the law has the minimum degree m - 1. It is solved in the Chebyshev basis of the
scaled time u = 2 t / T - 1 on [0, T] (each row scaled to d^k/du^k), which keeps the system
well conditioned up to high degree; the residual of every condition is reported in the
condition's own units (s^-k).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import chebyshev as cheb
from numpy.polynomial import polynomial as poly

from fivebar_dynamics.trajectory import ChebLaw


class LawError(ValueError):
    """The boundary conditions do not define a unique polynomial."""


@dataclass(frozen=True)
class Condition:
    t: float
    order: int
    value: float


RELATIVE_RESIDUAL_TOL = 1e-9


@functools.lru_cache(maxsize=None)
def _basis_derivative(j: int, k: int) -> np.ndarray:
    """The Chebyshev series of d^k T_j / du^k (read-only: shared by every law)."""
    e = np.zeros(j + 1)
    e[j] = 1.0
    d = cheb.chebder(e, k)
    d.flags.writeable = False
    return d


class PolyLaw(ChebLaw):
    """s(t) on [0, T] of minimum degree through a set of conditions."""

    def __init__(self, T: float, conditions):
        if not (isinstance(T, (int, float)) and math.isfinite(T) and T > 0):
            raise LawError(f"duration T = {T!r} is invalid: must be a finite number > 0 (s)")
        conds = [c if isinstance(c, Condition) else Condition(*c) for c in conditions]
        if not conds:
            raise LawError("at least one boundary condition is needed")
        for c in conds:
            if not (0.0 <= c.t <= T) or not math.isfinite(c.value) or c.order < 0:
                raise LawError(f"condition {c} is invalid: need 0 <= t "
                               f"<= T = {T} s, order >= 0, finite value")
        T = float(T)
        self.conditions = tuple(conds)
        n = len(conds)
        M = np.zeros((n, n))
        rhs = np.zeros(n)
        for i, c in enumerate(conds):
            u = 2.0 * c.t / T - 1.0
            for j in range(c.order, n):
                M[i, j] = cheb.chebval(u, _basis_derivative(j, c.order))
            rhs[i] = c.value * (T / 2.0) ** c.order
        rs = np.max(np.abs(M), axis=1)
        rs[rs == 0] = 1.0
        M = M / rs[:, None]
        rhs = rhs / rs
        self.condition_number = float(np.linalg.cond(M))
        if not np.isfinite(self.condition_number) or self.condition_number > 1e13:
            raise LawError(f"the {n} conditions do not define a unique law of degree {n - 1} "
                           f"(condition number {self.condition_number:.3g}): check for repeated "
                           f"or conflicting conditions")
        coef = np.linalg.solve(M, rhs)
        coef = coef + np.linalg.solve(M, rhs - M @ coef)
        super().__init__(T, coef)
        self.residuals = np.array([self.derivative(c.t, c.order) - c.value for c in conds])
        # each residual relative to the size of its derivative over [0, T] (at least 1)
        on_grid = self.taylor(np.linspace(0.0, T, 201), max(c.order for c in conds))
        scale = [max(1.0, abs(c.value),
                     float(np.max(np.abs(on_grid[c.order] * math.factorial(c.order)))))
                 for c in conds]
        self.relative_residuals = self.residuals / np.array(scale)
        worst = float(np.max(np.abs(self.relative_residuals)))
        if not worst <= RELATIVE_RESIDUAL_TOL:
            raise LawError(f"the law misses its conditions by {worst:.3g} of the "
                           f"derivatives' size (tolerance {RELATIVE_RESIDUAL_TOL:g}): "
                           f"T = {T:g} s cannot be met in floating point")

    def monomial_seconds(self) -> np.ndarray:
        """Coefficients c_j of s(t) = sum c_j t^j with t in seconds (for display)."""
        g = 2.0 / self.T
        # u = g t - 1: compose the u-power series with the affine map.
        out = np.zeros(1)
        for j, aj in enumerate(cheb.cheb2poly(self.cheb)):
            out = poly.polyadd(out, aj * poly.polypow([-1.0, g], j))
        return np.pad(out, (0, self.degree + 1 - len(out)))[: self.degree + 1]
