"""Kinematics: IK/DK round trips, A and B against the closure equations, singularities, jets."""
import math

import mpmath as mp
import numpy as np
import pytest

from fivebar_dynamics import jet
from fivebar_dynamics.kinematics import (KinematicsError, assembly_mode, dk, ik, joint_positions,
                                         leg_jets, matrices_AB, type1_measures, type2_measure,
                                         uncontrollable_twist)
from fivebar_dynamics.params import RobotParams

OTHER = RobotParams(L1=0.22, L2=0.31, L3=0.27, L4=0.24, a=0.17, r1=0.3, r2=0.62, r3=0.41,
                    m2=1.2, I2=0.008)


def _points(rng, n=200):
    return rng.uniform(-0.08, 0.08, n), rng.uniform(0.2, 0.38, n)


@pytest.mark.parametrize("p", [RobotParams(), OTHER], ids=["paper", "other"])
def test_ik_dk_round_trip_both_assembly_modes(p, rng):
    x, y = _points(rng)
    q1, q2 = ik(p, x, y)
    modes = np.where(type2_measure(p, x, y) > 0, "left", "right")
    for mode in ("left", "right"):
        sel = modes == mode
        xc, yc = dk(p, q1[sel], q2[sel], mode)
        assert np.allclose(xc, x[sel], atol=1e-13) and np.allclose(yc, y[sel], atol=1e-13)
    # link lengths hold and the working modes are the documented ones
    A, B, C, D, E = joint_positions(p, x, y)
    assert np.allclose(np.hypot(B[0] - A[0], B[1] - A[1]), p.L1, rtol=1e-14)
    assert np.allclose(np.hypot(C[0] - B[0], C[1] - B[1]), p.L2, rtol=1e-14)
    assert np.allclose(np.hypot(C[0] - D[0], C[1] - D[1]), p.L3, rtol=1e-14)
    assert np.allclose(np.hypot(D[0] - E[0], D[1] - E[1]), p.L4, rtol=1e-14)
    left_B = (C[0] - A[0]) * (B[1] - A[1]) - (C[1] - A[1]) * (B[0] - A[0]) > 0   # (C-A) x (B-A)
    right_D = (C[0] - E[0]) * (D[1] - E[1]) - (C[1] - E[1]) * (D[0] - E[0]) < 0
    assert left_B.all() and right_D.all()


def test_dk_both_assembly_modes_are_distinct_solutions(paper):
    q1, q2 = ik(paper, 0.1, 0.345)
    cl = dk(paper, q1, q2, "left")
    cr = dk(paper, q1, q2, "right")
    assert cl == pytest.approx((0.1, 0.345), abs=1e-14)
    assert assembly_mode(paper, *cl) == "left" and assembly_mode(paper, *cr) == "right"
    assert ik(paper, *cr) == pytest.approx((q1, q2), abs=1e-12)


@pytest.mark.parametrize("p", [RobotParams(), OTHER], ids=["paper", "other"])
def test_A_B_against_finite_differences_of_closure(p, rng):
    """A v = B qdot from f(q, x) = (|C - B(q1)|^2 - L2^2, |C - D(q2)|^2 - L3^2) = 0."""
    (ax, ay), (ex, ey) = (-p.a, 0.0), (p.a, 0.0)

    def f(q1, q2, x, y):
        bx, by = ax + p.L1 * math.cos(q1), ay + p.L1 * math.sin(q1)
        dx, dy = ex + p.L4 * math.cos(q2), ey + p.L4 * math.sin(q2)
        return np.array([(x - bx) ** 2 + (y - by) ** 2 - p.L2 ** 2,
                         (x - dx) ** 2 + (y - dy) ** 2 - p.L3 ** 2])

    h = 1e-6
    for x, y in zip(*_points(rng, 20)):
        q1, q2 = ik(p, x, y)
        A, B = matrices_AB(p, x, y)
        fx = np.column_stack([(f(q1, q2, x + h, y) - f(q1, q2, x - h, y)) / (2 * h),
                              (f(q1, q2, x, y + h) - f(q1, q2, x, y - h)) / (2 * h)])
        fq = np.column_stack([(f(q1 + h, q2, x, y) - f(q1 - h, q2, x, y)) / (2 * h),
                              (f(q1, q2 + h, x, y) - f(q1, q2 - h, x, y)) / (2 * h)])
        assert np.allclose(A, fx, atol=1e-8) and np.allclose(B, -fq, atol=1e-8)


def test_paper_singular_configuration(paper):
    y = 0.1 * math.sqrt(6)
    A_, B, C, D, E = joint_positions(paper, 0.0, y)
    assert type2_measure(paper, 0.0, y) == pytest.approx(0.0, abs=1e-15)
    # legs 2 and 3 aligned: B, C, D on the horizontal line through C, B = (-0.25, y)
    assert B == pytest.approx((-0.25, y), abs=1e-15) and D == pytest.approx((0.25, y), abs=1e-15)
    A, _ = matrices_AB(paper, 0.0, y)
    ts = uncontrollable_twist(paper, 0.0, y)
    assert np.linalg.norm(A @ np.array(ts)) < 1e-15 and ts == pytest.approx((0.0, 1.0), abs=1e-15)
    assert abs(np.linalg.det(A)) < 1e-15
    k1, k2 = type1_measures(paper, 0.0, y)
    assert abs(k1) > 0.1 and abs(k2) > 0.1


def test_type1_measure_vanishes_on_a_stretched_leg(paper):
    r = paper.L1 + paper.L2
    th = 0.9
    x, y = -paper.a + r * math.cos(th), r * math.sin(th)
    k1, _ = type1_measures(paper, x, y)
    assert abs(k1) < 1e-7


def test_out_of_reach_names_point_and_leg(paper):
    with pytest.raises(KinematicsError, match=r"C = \(0.4, 0.4\) m is out of reach of leg 1"):
        ik(paper, 0.4, 0.4)
    with pytest.raises(KinematicsError, match="leg 2"):
        ik(paper, -0.3, 0.3)
    with pytest.raises(KinematicsError, match="instant index 1"):
        ik(paper, np.array([0.0, 0.0]), np.array([0.3, 0.9]))


def _mp_ik_angles(p, x, y):
    """Closed-form IK in mpmath (angles of AB, ED, BC, DC)."""
    out = []
    for (bx, by, Lp, Ld, sg) in ((-p.a, 0, p.L1, p.L2, 1), (p.a, 0, p.L4, p.L3, -1)):
        dx, dy = x - bx, y - by
        d = mp.sqrt(dx * dx + dy * dy)
        phi = mp.atan2(dy, dx)
        alpha = mp.acos((Lp * Lp + d * d - Ld * Ld) / (2 * Lp * d))
        th = phi + sg * alpha
        ex, ey = bx + Lp * mp.cos(th), by + Lp * mp.sin(th)
        out += [th, mp.atan2(y - ey, x - ex)]
    return out[0], out[2], out[1], out[3]


def test_jets_against_high_precision_derivatives(paper):
    """q_d, psi jets to the 4th derivative vs mpmath differentiation of closed-form IK."""
    mp.mp.dps = 40
    x0, y0, vx, vy = 0.03, 0.3, -0.21, 0.17
    ax_, ay_ = 0.4, -0.9
    cx3, cy3 = 2.0, 1.5

    def path(t):
        return (x0 + vx * t + ax_ * t * t / 2 + cx3 * t ** 3,
                y0 + vy * t + ay_ * t * t / 2 + cy3 * t ** 3)

    c = ([x0, vx, ax_ / 2, cx3, 0.0], [y0, vy, ay_ / 2, cy3, 0.0])
    lj = leg_jets(paper, c)
    mine = [lj.q1, lj.q2, lj.psi1, lj.psi2]
    for i in range(4):
        ref = [mp.diff(lambda t: _mp_ik_angles(paper, *path(t))[i], 0, k) for k in range(5)]
        got = jet.to_derivatives(mine[i])
        for k in range(5):
            assert got[k] == pytest.approx(float(ref[k]), rel=1e-11, abs=1e-11), (i, k)
