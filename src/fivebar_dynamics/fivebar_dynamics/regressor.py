"""The identification's regressors: the chain's vectors and accelerations from measured link
motion, the link torque as a linear map of the point masses (eqs. 9-20), and the Dahl element's
state along a measured deflection. No rclpy."""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import math

import numpy as np

from .kinematics import base_points
from .lazy_jit import jit_on_first_call
from .params import RobotParams

if TYPE_CHECKING:
    from .motion_signals import Signals


def cross(u, v):
    """z part of u x v for arrays of planar vectors (last axis)."""
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _perp(u):
    return np.stack([-u[..., 1], u[..., 0]], axis=-1)


@dataclass
class Chain:
    """The chain's vectors and the accelerations of B, C, D per sample (arrays (N, 2))."""

    P: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    S: np.ndarray
    G_B: np.ndarray
    G_C: np.ndarray
    G_D: np.ndarray
    kappa2: np.ndarray
    kappa1: np.ndarray


def chain(p: RobotParams, s: Signals) -> Chain:
    """Velocities and accelerations of B, C, D from the link angles' derivatives by the closure
    |R| = L2, |S| = L3 (differentiated twice): R.(V_C - V_B) = 0, R.(G_C - G_B) = -|V_C - V_B|^2,
    and likewise for S with D."""
    (ax, ay), (ex, ey) = base_points(p)
    q1, q2 = s.q_d[:, 0], s.q_d[:, 1]
    P = np.column_stack([p.L1 * np.cos(q1), p.L1 * np.sin(q1)])
    Q = np.column_stack([p.L4 * np.cos(q2), p.L4 * np.sin(q2)])
    B = P + (ax, ay)
    D = Q + (ex, ey)
    R = s.c - B
    S = s.c - D
    w1, w2 = s.qd_d[:, :1], s.qd_d[:, 1:]
    a1, a2 = s.qdd_d[:, :1], s.qdd_d[:, 1:]
    V_B, V_D = w1 * _perp(P), w2 * _perp(Q)
    G_B = a1 * _perp(P) - w1 ** 2 * P
    G_D = a2 * _perp(Q) - w2 ** 2 * Q
    det = cross(R, S)
    M = np.stack([R, S], axis=1)                   # rows R^T, S^T
    rhs_v = np.stack([np.sum(R * V_B, 1), np.sum(S * V_D, 1)], axis=1)
    V_C = np.linalg.solve(M, rhs_v[..., None])[..., 0]
    rhs_a = np.stack([np.sum(R * G_B, 1) - np.sum((V_C - V_B) ** 2, 1),
                      np.sum(S * G_D, 1) - np.sum((V_C - V_D) ** 2, 1)], axis=1)
    G_C = np.linalg.solve(M, rhs_a[..., None])[..., 0]
    k1 = np.minimum(np.abs(cross(P, R)) / (p.L1 * p.L2), np.abs(cross(Q, S)) / (p.L4 * p.L3))
    return Chain(P=P, Q=Q, R=R, S=S, G_B=G_B, G_C=G_C, G_D=G_D,
                 kappa2=det / (p.L2 * p.L3), kappa1=k1)


def link_regressor(ch: Chain) -> np.ndarray:
    """Y (N, 2, 5): W_i = Y[:, i, :] @ m, m = MASSES, from eqs. (13)-(19):
    W = (P x F_B + (P x R) nu_1, Q x F_D + (Q x S) nu_2), nu_1 = (W_p x S)/(R x S),
    nu_2 = (R x W_p)/(R x S), F_B = m_B1 G_B + m_C1 G_C, F_D = m_D2 G_D + m_C3 G_C,
    W_p = m_C1 G_B + m_C2 G_C + m_C3 G_D."""
    P, Q, R, S = ch.P, ch.Q, ch.R, ch.S
    det = cross(R, S)
    PxR, QxS = cross(P, R), cross(Q, S)

    def through_bars(wp):
        return np.stack([PxR * cross(wp, S) / det, QxS * cross(R, wp) / det], axis=1)

    zero = np.zeros(len(P))
    Y = np.empty((len(P), 2, 5))
    Y[:, :, 0] = np.stack([cross(P, ch.G_B), zero], axis=1)
    Y[:, :, 1] = np.stack([cross(P, ch.G_C), zero], axis=1) + through_bars(ch.G_B)
    Y[:, :, 2] = through_bars(ch.G_C)
    Y[:, :, 3] = np.stack([zero, cross(Q, ch.G_C)], axis=1) + through_bars(ch.G_D)
    Y[:, :, 4] = np.stack([zero, cross(Q, ch.G_D)], axis=1)
    return Y


def take_chain(ch: Chain, keep) -> Chain:
    return Chain(**{k: getattr(ch, k)[keep] for k in ch.__dataclass_fields__})


def _dahl_steps(decay, sign, z):
    cur = 0.0
    for k in range(len(decay)):
        if sign[k] != 0.0:
            cur = sign[k] + (cur - sign[k]) * decay[k]
        z[k + 1] = cur
    return z


def _dahl_mean(e, u, lam, z):
    """z += the mean over the columns j of u of the Dahl state along e + u[:, j] (as
    _dahl_steps, the steps' decay and sign formed in the loop)."""
    n, m = u.shape
    for j in range(m):
        cur = 0.0
        prev = e[0] + u[0, j]
        for k in range(1, n):
            x = e[k] + u[k, j]
            d = x - prev
            prev = x
            if d > 0.0:
                cur = 1.0 + (cur - 1.0) * math.exp(-lam * d)
            elif d < 0.0:
                cur = -1.0 + (cur + 1.0) * math.exp(lam * d)
            z[k] += cur / m
    return z


_dahl_steps = jit_on_first_call(_dahl_steps)
_dahl_mean = jit_on_first_call(_dahl_mean)


def dahl_state(e, width: float, slope_ratio: float) -> np.ndarray:
    """zeta = z / T_h of a Dahl element along deflections e (one joint): dzeta/de =
    (2 slope_ratio / width) (1 - sgn(de) zeta), solved exactly for each straight step of e
    (the element is rate independent), from zeta = 0."""
    lam = 2.0 * slope_ratio / width
    de = np.diff(np.asarray(e, dtype=float))
    z = np.zeros(len(e))
    return _dahl_steps(np.exp(-lam * np.abs(de)), np.sign(de), z)


def dahl_state_mean(e, u, width: float, slope_ratio: float) -> np.ndarray:
    """The mean of dahl_state(e + u[:, j]) over the columns of u (N, m): one compiled pass."""
    return _dahl_mean(np.ascontiguousarray(e, dtype=float), np.ascontiguousarray(u, dtype=float),
                      2.0 * slope_ratio / width, np.zeros(len(e)))
