"""Truncated Taylor arithmetic in one variable (time), for exact time derivatives.

A jet of order K is a list [c_0, ..., c_K] of normalised Taylor coefficients,
c_j = f^(j)(t) / j!. Each coefficient is a float (one instant) or a numpy array (a batch
of instants): the same code serves both. Binary operations truncate to the shorter
operand, so a quantity only carries the orders it can be known to. A planar vector is a
pair (x_jet, y_jet).
"""
from __future__ import annotations

import math

import numpy as np


def const(value, order):
    """The jet of a constant."""
    return [value] + [0.0 * value] * order


def from_derivatives(derivs):
    """[f, f', f'', ...] -> normalised Taylor coefficients."""
    return [d / math.factorial(j) for j, d in enumerate(derivs)]


def to_derivatives(jet):
    """Normalised Taylor coefficients -> [f, f', f'', ...]."""
    return [c * math.factorial(j) for j, c in enumerate(jet)]


def add(a, b):
    return [x + y for x, y in zip(a, b)]


def sub(a, b):
    return [x - y for x, y in zip(a, b)]


def scale(a, s):
    return [x * s for x in a]


def mul(a, b):
    """Cauchy product, truncated to the shorter jet (unrolled for the short jets used most)."""
    n = min(len(a), len(b))
    if n == 3:
        a0, a1, a2 = a[0], a[1], a[2]
        b0, b1, b2 = b[0], b[1], b[2]
        return [a0 * b0, a0 * b1 + a1 * b0, a0 * b2 + a1 * b1 + a2 * b0]
    if n == 4:
        a0, a1, a2, a3 = a[0], a[1], a[2], a[3]
        b0, b1, b2, b3 = b[0], b[1], b[2], b[3]
        return [a0 * b0, a0 * b1 + a1 * b0, a0 * b2 + a1 * b1 + a2 * b0,
                a0 * b3 + a1 * b2 + a2 * b1 + a3 * b0]
    out = []
    for k in range(n):
        acc = a[0] * b[k]
        for i in range(1, k + 1):
            acc = acc + a[i] * b[k - i]
        out.append(acc)
    return out


def div(a, b):
    """Series division a / b for b_0 != 0."""
    n = min(len(a), len(b))
    inv0 = 1.0 / b[0]
    out = []
    for k in range(n):
        acc = a[k]
        for i in range(1, k + 1):
            acc = acc - b[i] * out[k - i]
        out.append(acc * inv0)
    return out


def div_removable(a, b):
    """The limit of a / b where a_0 = b_0 = 0 and b_1 != 0 (a removable 0/0).

    Divides the shifted series (a_1 + a_2 h + ...) / (b_1 + b_2 h + ...); the result has one
    order less than the operands. a_0 and b_0 are not used: the caller checks they vanish.
    """
    return div(a[1:], b[1:])


def deriv(a):
    """Jet of the time derivative (one order less)."""
    return [j * a[j] for j in range(1, len(a))]


def integrate(a, c0):
    """Jet of the antiderivative with value c0 (one order more)."""
    return [c0] + [a[j] / (j + 1) for j in range(len(a))]


def sqrt(a):
    """Square root of a jet with a_0 > 0."""
    sq = np.sqrt if isinstance(a[0], np.ndarray) else math.sqrt
    r0 = sq(a[0])
    out = [r0]
    half_inv = 0.5 / r0
    for k in range(1, len(a)):
        acc = a[k]
        for i in range(1, k):
            acc = acc - out[i] * out[k - i]
        out.append(acc * half_inv)
    return out


def shift(a, h, count=None):
    """Re-expand the Taylor polynomial sum a_j t^j about t = h (exact for a polynomial): its
    first `count` coefficients (default all). With scalar a_j and an array h the rows are
    evaluated together, each with the same operations in the same order as alone."""
    n = len(a)
    count = n if count is None else min(count, n)
    if isinstance(h, np.ndarray) and not any(isinstance(v, np.ndarray) for v in a):
        acc = np.full((count,) + h.shape, 0.0 * a[0])
        for j in range(n - 1, -1, -1):
            m = min(j + 1, count)
            acc[:m] = acc[:m] * h + np.array([math.comb(j, i) for i in range(m)],
                                             dtype=float).reshape((m,) + (1,) * h.ndim) * a[j]
        return list(acc)
    out = []
    for i in range(count):
        acc = 0.0 * a[0]
        for j in range(n - 1, i - 1, -1):
            acc = acc * h + math.comb(j, i) * a[j]
        out.append(acc)
    return out


# Planar vectors of jets.

def vlin(*terms):
    """Linear combination sum(c_i * u_i) of vector jets, truncated to the shortest."""
    n = min(len(u[0]) for _, u in terms)
    xs = [0.0] * n
    ys = [0.0] * n
    for c, u in terms:
        for j in range(n):
            xs[j] = xs[j] + c * u[0][j]
            ys[j] = ys[j] + c * u[1][j]
    return (xs, ys)


def vcross(u, v):
    """z component of u x v."""
    ux, uy = u
    vx, vy = v
    n = min(len(ux), len(vx))
    out = []
    for k in range(n):
        acc = ux[0] * vy[k] - uy[0] * vx[k]
        for i in range(1, k + 1):
            acc = acc + (ux[i] * vy[k - i] - uy[i] * vx[k - i])
        out.append(acc)
    return out


def vderiv(u):
    return (deriv(u[0]), deriv(u[1]))


def compose(derivs, u):
    """Jet of f(u) from the derivatives [f(u_0), f'(u_0), ...] at u's value (Faa di Bruno by
    powers of u - u_0); the result has the orders of u, at most len(derivs) - 1."""
    n = min(len(u), len(derivs))
    du = [0.0 * u[0]] + list(u[1:n])
    out = [derivs[0] + 0.0 * u[0]] + [0.0 * u[0]] * (n - 1)
    power = const(1.0 + 0.0 * u[0], n - 1)
    for j in range(1, n):
        power = mul(power, du)
        c = derivs[j] / math.factorial(j)
        out = [o + c * pw for o, pw in zip(out, power)]
    return out
