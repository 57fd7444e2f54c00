"""Exact kinematics of the 5R manipulator: IK in a working mode, DK in both assembly modes,
the matrices A, B of eqs. (21)-(23), singularity measures and the uncontrollable twist.

Vectors (see params for the frame): P = B - A, R = C - B, Q = D - E, S = C - D.
Angles: q_1 = angle of AB, q_2 = angle of ED, psi_1 = angle of BC, psi_2 = angle of DC, all
from +x, counter-clockwise positive.

Closure: |R|^2 = L2^2, |S|^2 = L3^2, so that A v = B qdot_d with
  A = 2 [R^T; S^T],  B = diag(2 (P x R), 2 (Q x S))            (x: z part of the cross product)
which is eqs. (22)-(23) written with vectors.

Singularity measures (dimensionless, in [-1, 1]):
  type 2: kappa_2 = (R x S) / (L2 L3) = sin of the angle from BC to DC; 0 when legs 2 and 3 are
          aligned (det A = 4 L2 L3 kappa_2). Its sign is the assembly mode: > 0 ('left')
          when C lies to the left of the directed line B->D.
  type 1: kappa_1,1 = (P x R) / (L1 L2), kappa_1,2 = (Q x S) / (L4 L3); 0 when a leg is
          stretched or folded (det B = 4 L1 L2 L3 L4 kappa_1,1 kappa_1,2).
Uncontrollable twist at a type 2 singularity: t_s = perp(R) / L2 = (-sin psi_1, cos psi_1),
eq. (26), the unit vector with A t_s = 0.
"""
from __future__ import annotations

import math
import numpy as np

from . import jet
from .params import RobotParams


class KinematicsError(ValueError):
    """A point is out of reach or the closed chain cannot be assembled."""


def base_points(p: RobotParams):
    return (-p.a, 0.0), (p.a, 0.0)


def _sqrt(x):
    return np.sqrt(x) if isinstance(x, np.ndarray) else math.sqrt(x)


def _first_bad(mask, x, y):
    idx = int(np.flatnonzero(mask)[0]) if isinstance(mask, np.ndarray) else 0
    xs = np.ravel(x)[idx] if isinstance(x, np.ndarray) else x
    ys = np.ravel(y)[idx] if isinstance(y, np.ndarray) else y
    return idx, float(xs), float(ys)


def circle_point(ox, oy, px, py, r_o, r_p, sigma):
    """The point at distance r_o from O and r_p from P, on side sigma (+1 = left of O->P): a
    leg's elbow, the one IK of the suite (leg_point checks the reach first; the plant's kernels
    compile this function with numba). Floats or arrays; P must be within reach of O, P != O."""
    dx = px - ox
    dy = py - oy
    d2 = dx * dx + dy * dy
    d = np.sqrt(d2)
    along = (r_o * r_o - r_p * r_p + d2) / (2.0 * d)
    h = np.sqrt(np.maximum(r_o * r_o - along * along, 0.0))
    ux = dx / d
    uy = dy / d
    return ox + along * ux - sigma * h * uy, oy + along * uy + sigma * h * ux


def _circle_point(ox, oy, px, py, r_o, r_p, sigma, what):
    """circle_point, or KinematicsError (what's message) where P is out of reach or on O."""
    d = _sqrt((px - ox) ** 2 + (py - oy) ** 2)
    lo, hi = abs(r_o - r_p), r_o + r_p
    tol = 1e-12 * hi
    bad = (d > hi + tol) | (d < lo - tol) | (d == 0)
    if bad is True or (bad is not False and np.any(bad)):
        idx, bx, by = _first_bad(bad, px, py)
        dd = float(np.ravel(d)[idx]) if isinstance(d, np.ndarray) else d
        raise KinematicsError(what(idx, bx, by, dd, lo, hi))
    bx, by = circle_point(ox, oy, px, py, r_o, r_p, sigma)
    if not isinstance(bx, np.ndarray):
        return float(bx), float(by)
    return bx, by


def leg_point(p: RobotParams, leg: int, x, y):
    """Elbow B (leg 1) or D (leg 2) for C = (x, y) in the working mode. Floats or arrays."""
    (ax, ay), (ex, ey) = base_points(p)
    if leg == 1:
        ox, oy, r_o, r_p, sg, name = ax, ay, p.L1, p.L2, p.sigma[0], "leg 1 (A-B-C)"
    else:
        ox, oy, r_o, r_p, sg, name = ex, ey, p.L4, p.L3, p.sigma[1], "leg 2 (E-D-C)"

    def what(idx, bx, by, d, lo, hi):
        at = f" (instant index {idx})" if isinstance(x, np.ndarray) else ""
        if d == 0:
            return (f"point C = ({bx:.6g}, {by:.6g}) m{at} is on the base joint of {name}: the "
                    f"leg's angle is undefined there (C must differ from the base joint)")
        return (f"point C = ({bx:.6g}, {by:.6g}) m{at} is out of reach of {name}: its distance "
                f"to the base joint is {d:.6g} m, reachable range [{lo:.6g}, {hi:.6g}] m")

    return _circle_point(ox, oy, x, y, r_o, r_p, sg, what)


class LegJets:
    """Jets of the link vectors and angles for a jet of C (see the module docstring).

    q1, q2 are computed at once; the passive angles psi1, psi2 when first asked for.
    """

    def __init__(self, p, C, P, R, Q, S):
        self.C, self.P, self.R, self.Q, self.S = C, P, R, Q, S
        self._p = p
        self.q1 = _angle_jet(P, p.L1 ** 2)
        self.q2 = _angle_jet(Q, p.L4 ** 2)

    @property
    def psi1(self):
        return _angle_jet(self.R, self._p.L2 ** 2)

    @property
    def psi2(self):
        return _angle_jet(self.S, self._p.L3 ** 2)


def _angle_jet(v, length2):
    """Jet of atan2(v_y, v_x) for a vector of constant length: theta' = (v x v') / |v|^2."""
    ang = np.arctan2(v[1][0], v[0][0]) if isinstance(v[0][0], np.ndarray) else math.atan2(v[1][0],
                                                                                          v[0][0])
    if len(v[0]) == 1:
        return [ang]
    rate = jet.scale(jet.vcross(v, jet.vderiv(v)), 1.0 / length2)
    return jet.integrate(rate, ang)


def _leg_vectors(c, base, r_p_len, elbow0):
    """Jets of P = elbow - base and R = C - elbow from |P| = const, |R| = const, order by order.

    At order k the unknown P_k enters linearly through [P_0^T; R_0^T] (singular only at a type 1
    singularity): P_0 . P_k = -1/2 sum_{i=1}^{k-1} P_i . P_{k-i} and
    R_0 . P_k = R_0 . C_k + 1/2 sum_{i=1}^{k-1} R_i . R_{k-i}.
    """
    cx, cy = c
    K = len(cx) - 1
    px = [elbow0[0] - base[0]]
    py = [elbow0[1] - base[1]]
    rx = [cx[0] - elbow0[0]]
    ry = [cy[0] - elbow0[1]]
    det = px[0] * ry[0] - py[0] * rx[0]
    inv = 1.0 / det
    for k in range(1, K + 1):
        sp = 0.0
        sr = 0.0
        for i in range(1, k):
            sp = sp + px[i] * px[k - i] + py[i] * py[k - i]
            sr = sr + rx[i] * rx[k - i] + ry[i] * ry[k - i]
        b1 = -0.5 * sp
        b2 = rx[0] * cx[k] + ry[0] * cy[k] + 0.5 * sr
        pkx = (ry[0] * b1 - py[0] * b2) * inv
        pky = (px[0] * b2 - rx[0] * b1) * inv
        px.append(pkx)
        py.append(pky)
        rx.append(cx[k] - pkx)
        ry.append(cy[k] - pky)
    return (px, py), (rx, ry)


def leg_jets(p: RobotParams, c) -> LegJets:
    """IK of a jet of C (pair of coefficient lists) in the working mode, to the jet's order."""
    A, E = base_points(p)
    bx, by = leg_point(p, 1, c[0][0], c[1][0])
    dx, dy = leg_point(p, 2, c[0][0], c[1][0])
    P, R = _leg_vectors(c, A, p.L1, (bx, by))
    Q, S = _leg_vectors(c, E, p.L4, (dx, dy))
    return LegJets(p, c, P, R, Q, S)


def ik(p: RobotParams, x, y):
    """Actuated link angles (q_1, q_2) of C = (x, y) in the working mode. Floats or arrays."""
    lj = leg_jets(p, ([x], [y]))
    return lj.q1[0], lj.q2[0]


def dk(p: RobotParams, q1, q2, assembly: str = "left"):
    """C for link angles (q_1, q_2) in an assembly mode ('left': C left of B->D, kappa_2 > 0)."""
    if assembly not in ("left", "right"):
        raise ValueError(f"assembly mode {assembly!r} is invalid: must be 'left' or 'right'")
    cos = np.cos if isinstance(q1, np.ndarray) else math.cos
    sin = np.sin if isinstance(q1, np.ndarray) else math.sin
    (ax, ay), (ex, ey) = base_points(p)
    bx, by = ax + p.L1 * cos(q1), ay + p.L1 * sin(q1)
    ddx, ddy = ex + p.L4 * cos(q2), ey + p.L4 * sin(q2)
    sg = 1.0 if assembly == "left" else -1.0

    def what(idx, x_, y_, d, lo, hi):
        return (f"link angles give |BD| = {d:.6g} m outside [{lo:.6g}, "
                f"{hi:.6g}] m: legs 2 and 3 cannot close the chain")

    return _circle_point(bx, by, ddx, ddy, p.L2, p.L3, sg, what)


def chain_c(p: RobotParams, q1, rel_b):
    """C from leg 1's link angle q_1 and its passive joint rel_b = psi_1 - q_1 (joint_b):
    C = B + L2 (cos psi_1, sin psi_1), exact, with no assembly mode to choose. Floats or
    arrays."""
    cos = np.cos if isinstance(q1, np.ndarray) else math.cos
    sin = np.sin if isinstance(q1, np.ndarray) else math.sin
    (ax, ay), _ = base_points(p)
    psi1 = q1 + rel_b
    bx, by = ax + p.L1 * cos(q1), ay + p.L1 * sin(q1)
    return bx + p.L2 * cos(psi1), by + p.L2 * sin(psi1)


def continuing_mode(points, last, prev) -> int:
    """Of C in each assembly mode (points, from dk), the index of the one nearest 2 last - prev,
    the linear extrapolation of the last two C's: the mode that continues the motion, through a
    type 2 crossing too (where the two modes meet)."""
    gx, gy = 2.0 * last[0] - prev[0], 2.0 * last[1] - prev[1]
    d = [(float(c[0]) - gx) ** 2 + (float(c[1]) - gy) ** 2 for c in points]
    return d.index(min(d))


def joint_positions(p: RobotParams, x, y):
    """A, B, C, D, E for C = (x, y) in the working mode (each a pair)."""
    A, E = base_points(p)
    return A, leg_point(p, 1, x, y), (x, y), leg_point(p, 2, x, y), E


def vectors(p: RobotParams, x, y):
    """(P, R, Q, S) at C = (x, y), each a pair of floats or arrays."""
    (ax, ay), (ex, ey) = base_points(p)
    bx, by = leg_point(p, 1, x, y)
    dx, dy = leg_point(p, 2, x, y)
    return (bx - ax, by - ay), (x - bx, y - by), (dx - ex, dy - ey), (x - dx, y - dy)


def _cross(u, v):
    return u[0] * v[1] - u[1] * v[0]


def matrices_AB(p: RobotParams, x, y):
    """A and B of eqs. (21)-(23) at C = (x, y): A v = B qdot_d."""
    P, R, Q, S = vectors(p, x, y)
    A = 2.0 * np.array([[R[0], R[1]], [S[0], S[1]]])
    B = np.array([[2.0 * _cross(P, R), 0.0 * x], [0.0 * x, 2.0 * _cross(Q, S)]])
    return A, B


def type2_measure(p: RobotParams, x, y):
    """kappa_2 = (R x S)/(L2 L3): 0 at a type 2 singularity, sign = assembly mode."""
    _, R, _, S = vectors(p, x, y)
    return _cross(R, S) / (p.L2 * p.L3)


def type1_measures(p: RobotParams, x, y):
    """(kappa_1,1, kappa_1,2): 0 when leg 1 (resp. 2) is stretched or folded."""
    P, R, Q, S = vectors(p, x, y)
    return _cross(P, R) / (p.L1 * p.L2), _cross(Q, S) / (p.L4 * p.L3)


def mode_of(kappa2) -> str:
    """Assembly mode from the type 2 measure: 'left' (C left of B->D) where kappa_2 > 0."""
    return "left" if kappa2 > 0 else "right"


def assembly_mode(p: RobotParams, x, y) -> str:
    return mode_of(type2_measure(p, x, y))


def uncontrollable_twist(p: RobotParams, x, y):
    """t_s = perp(R)/L2: the unit direction with A t_s = 0 at a type 2 singularity."""
    _, R, _, _ = vectors(p, x, y)
    return (-R[1] / p.L2, R[0] / p.L2)
