"""The harmonic-drive plant's kernels (numba): the layout of its state, inputs and parameters, and
the forward dynamics of the flexible-joint 5R through type 2
singularities.

Coordinates. The link side is integrated in the task coordinates x = (x_C, y_C) and their rates,
with the link angles from inverse kinematics in the working mode. The closed chain then holds
exactly (it is built from x), and the equations stay regular at a type 2 singularity:
  M_x(x) xdd + b(x, xd) = K^T Q,   K = dq_d/dx = B^-1 A (rows R/(P x R), S/(Q x S)),
where M_x = G_B^T m_B1 G_B + m_C1 (G_B + G_B^T) + m_C2 I + m_C3 (G_D + G_D^T) + G_D^T m_D2 G_D is
the link kinetic-energy metric (G_B = dB/dx = perp(P) R^T / (P x R), likewise G_D), positive
definite wherever the legs are not stretched or folded, type 2 singularities included. There K
loses rank: no spring torque can push C along t_s, which is what lets the machine cross, or
throws it back, according to its momentum. The limit of the formulation is the type 1
singularity (P x R or Q x S -> 0): the integration stops there with an error (|kappa_1| below
TYPE1_STOP), and when C leaves the reach of a leg.

Generalised forces Q on q_d: springs -k (q_d + q_a/n) and link friction -c_link qd_d.
Motors: I_a qdd_a = tau - (k/n)(q_d + q_a/n) - c_motor qd_a (eq. 12b). Rigid joints (k = inf):
q_a = -n q_d, the motor inertia n^2 I_a reflected on q_d, Q = -n tau - (n^2 c_motor + c_link) qd_d.
With harmonic-drive effects (fivebar_dynamics.harmonic_drive: torque-deflection curve, lost
motion, hysteresis, motor friction, kinematic error) the spring torque is -(T(e) + z) on the link
and -(T(e) + z) de/dq_a on the motor, and the motor friction tau_f(qd_a) opposes the motor.

State y = [x, y, xd, yd, q_a1, q_a2, qd_a1, qd_a2, work, dissipated, z_1, z_2]: work and
dissipated integrate the power of the motor torques and of friction and hysteresis, for the energy
balance; z_i is joint i's hysteresis torque. In rigid mode the motor entries are derived from the
links after each step.

Integration: classical RK4 with fixed substeps inside each control period; the torque at the
stage instants (every half substep) comes from the hold (zero- or first-order) or from a
function of time. The kernels are plain Python compiled by numba when it is installed.
"""
from __future__ import annotations

import math

import numpy as np


try:
    from numba import njit
except ImportError:  # pragma: no cover - numba is in requirements; this keeps the core usable
    def njit(*args, **kwargs):
        if args and callable(args[0]):
            return args[0]
        return lambda f: f

from fivebar_dynamics import harmonic_drive as hd
from fivebar_dynamics import kinematics
from fivebar_dynamics.harmonic_drive import DriveParams
from fivebar_dynamics.params import RobotParams

TYPE1_STOP = 1e-3
N_STATE = 12
N_INPUT = 10
STATUS = {0: "ok", 1: "leg 1 is at a type 1 singularity (stretched or folded)",
          2: "leg 2 is at a type 1 singularity (stretched or folded)",
          3: "C left the reach of leg 1", 4: "C left the reach of leg 2",
          5: "the state became non-finite"}

# offsets in the flat parameter array of the kernels (see pack)
L1_, L2_, L3_, L4_, A_ = 0, 1, 2, 3, 4
MB1_, MC1_, MC2_, MC3_, MD2_ = 5, 6, 7, 8, 9
IA_, K_, N_, SIG1_, SIG2_ = 10, 11, 12, 13, 14
CM_, CL_, RIGID_, T1STOP_ = 15, 16, 17, 18
KP1_, KP2_, KD1_, KD2_, TLIM_, BRAKE_ = 19, 20, 21, 22, 23, 24
# per joint j, from D0_ + NJ * j: curve K_0, b[3], dK[3], w[3]; hysteresis T_h, sigma;
# friction F_c, F_s, w_s, w_eps, c; kinematic error A, phi; link-law gains kp_link, kd_link;
# the motor reference's offset from the drive's start (Plant.rebase)
D0_, NJ = 25, 22
DB_, DDK_, DW_, DTH_, DSIG_, DFC_, DFS_, DWS_, DWE_, DCV_, DKA_, DKP_, DKPL_, DKDL_, DQO_ = (
    1, 4, 7, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21)
N_PRM = D0_ + 2 * NJ


def pack(p: RobotParams, c_motor: float = 0.0, c_link: float = 0.0,
         drive: DriveParams | None = None) -> np.ndarray:
    """Parameters as the flat array the kernels take (offsets: the *_ constants above); the servo
    gains, torque limit and brake slots start at 0 (Plant.set_gains, set_torque_limit, brake)."""
    m = p.masses
    s1, s2 = p.sigma
    rigid = 1.0 if p.rigid else 0.0
    k = 0.0 if p.rigid else p.k
    prm = np.zeros(N_PRM)
    prm[:D0_] = [p.L1, p.L2, p.L3, p.L4, p.a, m.m_B1, m.m_C1, m.m_C2, m.m_C3, m.m_D2,
                 p.I_a, k, p.n, s1, s2, c_motor, c_link, rigid, TYPE1_STOP,
                 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    dp = drive or DriveParams()
    for j in range(2):
        o = D0_ + NJ * j
        if p.rigid:
            prm[o] = 0.0
            prm[o + DW_:o + DW_ + 3] = 1.0
            continue
        k0, b, dk_, w = dp.curve(p.k, j)
        prm[o] = k0
        prm[o + DB_:o + DB_ + 3] = b
        prm[o + DDK_:o + DDK_ + 3] = dk_
        prm[o + DW_:o + DW_ + 3] = w
        prm[o + DTH_], prm[o + DSIG_] = dp.hysteresis_terms(p.k, j)
        prm[o + DFC_] = dp.coulomb[j]
        prm[o + DFS_] = dp.stribeck[j]
        prm[o + DWS_] = dp.stribeck_velocity
        prm[o + DWE_] = dp.friction_smoothing
        prm[o + DCV_] = dp.viscous[j]
        prm[o + DKA_] = dp.kinematic_error[j]
        prm[o + DKP_] = dp.kinematic_error_phase[j]
    return prm


_curve_torque = njit(cache=True)(hd.curve_torque)
_friction = njit(cache=True)(hd.friction_torque)


@njit(cache=True)
def _spring(prm, j, q, w, qa, wa, z, n):
    """Joint j's transmission: (spring torque T(e) + z, de/dq_a, dz/dt, hysteresis loss power,
    stored energy) at link angle/rate q, w, motor angle/rate qa, wa, hysteresis torque z."""
    o = D0_ + NJ * j
    A = prm[o + DKA_]
    if A != 0.0:
        ph = 2.0 * qa + prm[o + DKP_]
        e = q + qa / n - A * math.sin(ph)
        de = 1.0 / n - 2.0 * A * math.cos(ph)
    else:
        e = q + qa / n
        de = 1.0 / n
    ed = w + wa * de
    T, V, _ = _curve_torque(prm[o], prm[o + DB_:o + DB_ + 3], prm[o + DDK_:o + DDK_ + 3],
                            prm[o + DW_:o + DW_ + 3], e)
    th = prm[o + DTH_]
    zd = 0.0
    loss = 0.0
    if th > 0.0:
        sig = prm[o + DSIG_]
        sg = 1.0 if ed > 0.0 else (-1.0 if ed < 0.0 else 0.0)
        zd = sig * ed * (1.0 - sg * z / th)
        loss = abs(ed) * z * z / th
        V += 0.5 * z * z / sig
    return T + z, de, zd, loss, V


@njit(cache=True)
def _motor_friction(prm, j, wa):
    o = D0_ + NJ * j
    if prm[o + DFC_] == 0.0 and prm[o + DFS_] == 0.0 and prm[o + DCV_] == 0.0:
        return 0.0
    return _friction(prm[o + DFC_], prm[o + DFS_], prm[o + DWS_], prm[o + DWE_], prm[o + DCV_],
                     wa)


_circle_point = njit(cache=True)(kinematics.circle_point)


@njit(cache=True)
def _elbow(ox, Lp, Ld, sg, x, y):
    """The elbow of the leg on base joint (ox, 0) for C = (x, y), and whether C is strictly
    within its reach."""
    d = math.sqrt((x - ox) * (x - ox) + y * y)
    if not (d < Lp + Ld and d > abs(Lp - Ld)):
        return 0.0, 0.0, False
    bx, by = _circle_point(ox, 0.0, x, y, Lp, Ld, sg)
    return bx, by, True


@njit(cache=True)
def _links(prm, x, yy):
    """(status, P, R, Q, S as 8 floats) for C = (x, yy) in the working mode; status 3/4: out of
    reach of leg 1/2."""
    a = prm[A_]
    bx, by, ok = _elbow(-a, prm[L1_], prm[L2_], prm[SIG1_], x, yy)
    if not ok:
        return 3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    ex, ey, ok = _elbow(a, prm[L4_], prm[L3_], prm[SIG2_], x, yy)
    if not ok:
        return 4, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    return 0, bx + a, by, x - bx, yy - by, ex - a, ey, x - ex, yy - ey


@njit(cache=True)
def _leg_terms(px, py, rx, ry, vx, vy):
    """Link rate, elbow velocity, elbow acceleration at xdd = 0, and G = perp(P) R^T / (P x R)."""
    c = px * ry - py * rx
    w = (rx * vx + ry * vy) / c
    vbx = -py * w
    vby = px * w
    r1x = vx - vbx
    r1y = vy - vby
    b1 = -0.5 * (vbx * vbx + vby * vby)
    b2 = 0.5 * (r1x * r1x + r1y * r1y)
    gx = 2.0 * (ry * b1 - py * b2) / c
    gy = 2.0 * (px * b2 - rx * b1) / c
    g11 = -py * rx / c
    g12 = -py * ry / c
    g21 = px * rx / c
    g22 = px * ry / c
    return c, w, vbx, vby, gx, gy, g11, g12, g21, g22


@njit(cache=True)
def motor_pd(kp, kd, u, i, qa, wa, offset):
    """The drive's PD on motor i's angle: kp (q_ref + offset - q_a) + kd (qd_ref - qd_a), u the
    inputs (see rhs), offset the reference's re-basing at the drive's start (Plant.rebase). The
    one definition, for the stage and the period update alike."""
    return kp * (u[2 + i] + offset - qa) + kd * (u[4 + i] - wa)


@njit(cache=True)
def link_pd(kpl, kdl, u, i, q, w):
    """The link law's PD on link i: kp_link (q_d,ref - q_d) + kd_link (qd_d,ref - qd_d); the drive
    applies -n times it (the link error in motor coordinates)."""
    return kpl * (u[6 + i] - q) + kdl * (u[8 + i] - w)


@njit(cache=True)
def _servo(prm, u, i, qa, wa, q, w):
    """Torque demand of drive i (before the limit): feedforward, PD on the motor angle, and the
    link law's PD on the link error in motor coordinates, -n (q_ref - q_d) (see Plant)."""
    kp = prm[KP1_ + i]
    kd = prm[KD1_ + i]
    tau = u[i]
    o = D0_ + NJ * i
    if kp != 0.0 or kd != 0.0:
        tau += motor_pd(kp, kd, u, i, qa, wa, prm[o + DQO_])
    kpl = prm[o + DKPL_]
    kdl = prm[o + DKDL_]
    if kpl != 0.0 or kdl != 0.0:
        tau -= prm[N_] * link_pd(kpl, kdl, u, i, q, w)
    return tau


@njit(cache=True)
def _saturate(lim, tau):
    if lim > 0.0:
        if tau > lim:
            return lim
        if tau < -lim:
            return -lim
    return tau


@njit(cache=True)
def rhs(prm, y, u, dy, tau):
    """dy/dt into dy; tau gets the applied motor torques and, in tau[2], the largest demand
    before the limit. Returns a status code (see STATUS).

    u = [tau_ff1, tau_ff2, q_ref1, q_ref2, qd_ref1, qd_ref2]: feedforward torque and motor
    reference of the drive servo at this instant (gains and limit in prm). With the brake on the
    motor shafts are locked (no motion, no torque).
    """
    L1, L2, L3, L4 = prm[L1_], prm[L2_], prm[L3_], prm[L4_]
    mB1, mC1, mC2, mC3, mD2 = prm[MB1_], prm[MC1_], prm[MC2_], prm[MC3_], prm[MD2_]
    Ia, n, cm, cl = prm[IA_], prm[N_], prm[CM_], prm[CL_]
    rigid, t1stop, brake = prm[RIGID_], prm[T1STOP_], prm[BRAKE_] > 0.5
    x, yy, vx, vy = y[0], y[1], y[2], y[3]
    if not (math.isfinite(x) and math.isfinite(yy) and math.isfinite(vx) and math.isfinite(vy)):
        return 5
    st, px, py, rx, ry, qx, qy, sx, sy = _links(prm, x, yy)
    if st != 0:
        return st
    cb, w1, vbx, vby, gbx, gby, b11, b12, b21, b22 = _leg_terms(px, py, rx, ry, vx, vy)
    cd, w2, vdx, vdy, gdx, gdy, d11, d12, d21, d22 = _leg_terms(qx, qy, sx, sy, vx, vy)
    if abs(cb) < t1stop * L1 * L2:
        return 1
    if abs(cd) < t1stop * L4 * L3:
        return 2
    q1 = math.atan2(py, px)
    q2 = math.atan2(qy, qx)
    if brake:
        tau1 = 0.0
        tau2 = 0.0
    elif rigid > 0.5:
        tau1 = _servo(prm, u, 0, -n * q1, -n * w1, q1, w1)
        tau2 = _servo(prm, u, 1, -n * q2, -n * w2, q2, w2)
    else:
        tau1 = _servo(prm, u, 0, y[4], y[6], q1, w1)
        tau2 = _servo(prm, u, 1, y[5], y[7], q2, w2)
    tau[2] = max(abs(tau1), abs(tau2))
    tau1 = _saturate(prm[TLIM_], tau1)
    tau2 = _saturate(prm[TLIM_], tau2)
    tau[0] = tau1
    tau[1] = tau2
    if rigid > 0.5 and brake:
        for m in range(N_STATE):
            dy[m] = 0.0
        return 0
    # mass matrix and velocity terms
    m11 = (mB1 * (b11 * b11 + b21 * b21) + 2.0 * mC1 * b11 + mC2 + 2.0 * mC3 * d11
           + mD2 * (d11 * d11 + d21 * d21))
    m12 = (mB1 * (b11 * b12 + b21 * b22) + mC1 * (b12 + b21) + mC3 * (d12 + d21)
           + mD2 * (d11 * d12 + d21 * d22))
    m22 = (mB1 * (b12 * b12 + b22 * b22) + 2.0 * mC1 * b22 + mC2 + 2.0 * mC3 * d22
           + mD2 * (d12 * d12 + d22 * d22))
    h1 = mB1 * (b11 * gbx + b21 * gby) + mC1 * gbx + mD2 * (d11 * gdx + d21 * gdy) + mC3 * gdx
    h2 = mB1 * (b12 * gbx + b22 * gby) + mC1 * gby + mD2 * (d12 * gdx + d22 * gdy) + mC3 * gdy
    k11, k12 = rx / cb, ry / cb
    k21, k22 = sx / cd, sy / cd
    if rigid > 0.5:
        J = n * n * Ia
        m11 += J * (k11 * k11 + k21 * k21)
        m12 += J * (k11 * k12 + k21 * k22)
        m22 += J * (k12 * k12 + k22 * k22)
        qdd1 = (px * gby - py * gbx) / (L1 * L1)
        qdd2 = (qx * gdy - qy * gdx) / (L4 * L4)
        h1 += J * (k11 * qdd1 + k21 * qdd2)
        h2 += J * (k12 * qdd1 + k22 * qdd2)
        f1 = -n * tau1 - (n * n * cm + cl) * w1
        f2 = -n * tau2 - (n * n * cm + cl) * w2
        wa1 = -n * w1
        wa2 = -n * w2
        dy[4] = wa1
        dy[5] = wa2
        dy[6] = 0.0
        dy[7] = 0.0
        dy[10] = 0.0
        dy[11] = 0.0
        loss = 0.0
    else:
        wa1 = 0.0 if brake else y[6]
        wa2 = 0.0 if brake else y[7]
        s1, de1, zd1, l1, _ = _spring(prm, 0, q1, w1, y[4], wa1, y[10], n)
        s2, de2, zd2, l2, _ = _spring(prm, 1, q2, w2, y[5], wa2, y[11], n)
        f1 = -s1 - cl * w1
        f2 = -s2 - cl * w2
        fr1 = _motor_friction(prm, 0, wa1)
        fr2 = _motor_friction(prm, 1, wa2)
        if brake:
            dy[6] = 0.0
            dy[7] = 0.0
        else:
            dy[6] = (tau1 - s1 * de1 - fr1 - cm * wa1) / Ia
            dy[7] = (tau2 - s2 * de2 - fr2 - cm * wa2) / Ia
        dy[4] = wa1
        dy[5] = wa2
        dy[10] = zd1
        dy[11] = zd2
        loss = fr1 * wa1 + fr2 * wa2 + l1 + l2
    g1 = k11 * f1 + k21 * f2 - h1
    g2 = k12 * f1 + k22 * f2 - h2
    det = m11 * m22 - m12 * m12
    dy[0] = vx
    dy[1] = vy
    dy[2] = (m22 * g1 - m12 * g2) / det
    dy[3] = (m11 * g2 - m12 * g1) / det
    dy[8] = tau1 * wa1 + tau2 * wa2
    dy[9] = cm * (wa1 * wa1 + wa2 * wa2) + cl * (w1 * w1 + w2 * w2) + loss
    return 0


@njit(cache=True)
def integrate(prm, y, h, nsub, U, acc):
    """RK4 over nsub substeps of length h; U[j] = drive input (see rhs) at t0 + j h/2 (2 nsub + 1
    rows). acc gets the period mean of the applied torques (RK4 weights), in acc[2] 1.0 if the
    limit saturated any stage, in acc[3] the largest demand before the limit.

    Returns (status, substep index): on a non-zero status y holds the last good state.
    """
    k1 = np.empty(N_STATE)
    k2 = np.empty(N_STATE)
    k3 = np.empty(N_STATE)
    k4 = np.empty(N_STATE)
    tmp = np.empty(N_STATE)
    t1 = np.empty(3)
    t2 = np.empty(3)
    t3 = np.empty(3)
    t4 = np.empty(3)
    lim = prm[TLIM_]
    acc[0] = 0.0
    acc[1] = 0.0
    acc[2] = 0.0
    acc[3] = 0.0
    for i in range(nsub):
        j = 2 * i
        st = rhs(prm, y, U[j], k1, t1)
        if st != 0:
            return st, i
        for m in range(N_STATE):
            tmp[m] = y[m] + 0.5 * h * k1[m]
        st = rhs(prm, tmp, U[j + 1], k2, t2)
        if st != 0:
            return st, i
        for m in range(N_STATE):
            tmp[m] = y[m] + 0.5 * h * k2[m]
        st = rhs(prm, tmp, U[j + 1], k3, t3)
        if st != 0:
            return st, i
        for m in range(N_STATE):
            tmp[m] = y[m] + h * k3[m]
        st = rhs(prm, tmp, U[j + 2], k4, t4)
        if st != 0:
            return st, i
        for m in range(N_STATE):
            y[m] += h / 6.0 * (k1[m] + 2.0 * k2[m] + 2.0 * k3[m] + k4[m])
        for m in range(2):
            acc[m] += (t1[m] + 2.0 * t2[m] + 2.0 * t3[m] + t4[m]) / (6.0 * nsub)
        acc[3] = max(acc[3], t1[2], t2[2], t3[2], t4[2])
    if lim > 0.0 and acc[3] > lim:
        acc[2] = 1.0
    return 0, nsub


@njit(cache=True)
def outputs(prm, y, out):
    """Joint quantities of a state into out: q1, q2, psi1, psi2, qd1, qd2, psid1, psid2,
    kappa2, kappa11, kappa12, T_links, spring energy, motor energy, the transmissions' torques on
    the links (NaN with rigid joints); returns a status."""
    L1, L2, L3, L4 = prm[L1_], prm[L2_], prm[L3_], prm[L4_]
    mB1, mC1, mC2, mC3, mD2 = prm[MB1_], prm[MC1_], prm[MC2_], prm[MC3_], prm[MD2_]
    Ia, n, rigid = prm[IA_], prm[N_], prm[RIGID_]
    x, yy, vx, vy = y[0], y[1], y[2], y[3]
    st, px, py, rx, ry, qx, qy, sx, sy = _links(prm, x, yy)
    if st != 0:
        return st
    cb, w1, vbx, vby, _, _, _, _, _, _ = _leg_terms(px, py, rx, ry, vx, vy)
    cd, w2, vdx, vdy, _, _, _, _, _, _ = _leg_terms(qx, qy, sx, sy, vx, vy)
    out[0] = math.atan2(py, px)
    out[1] = math.atan2(qy, qx)
    out[2] = math.atan2(ry, rx)
    out[3] = math.atan2(sy, sx)
    out[4] = w1
    out[5] = w2
    out[6] = (rx * (vy - vby) - ry * (vx - vbx)) / (L2 * L2)
    out[7] = (sx * (vy - vdy) - sy * (vx - vdx)) / (L3 * L3)
    out[8] = (rx * sy - ry * sx) / (L2 * L3)
    out[9] = cb / (L1 * L2)
    out[10] = cd / (L4 * L3)
    out[11] = (0.5 * mB1 * (vbx * vbx + vby * vby) + mC1 * (vbx * vx + vby * vy)
               + 0.5 * mC2 * (vx * vx + vy * vy) + mC3 * (vdx * vx + vdy * vy)
               + 0.5 * mD2 * (vdx * vdx + vdy * vdy))
    if rigid > 0.5:
        out[12] = 0.0
        out[13] = 0.5 * Ia * n * n * (w1 * w1 + w2 * w2)
        out[14] = math.nan
        out[15] = math.nan
    else:
        s1, _, _, _, v1 = _spring(prm, 0, out[0], w1, y[4], y[6], y[10], n)
        s2, _, _, _, v2 = _spring(prm, 1, out[1], w2, y[5], y[7], y[11], n)
        out[12] = v1 + v2
        out[13] = 0.5 * Ia * (y[6] * y[6] + y[7] * y[7])
        out[14] = -s1
        out[15] = -s2
    return 0


OUT_NAMES = ("q1", "q2", "psi1", "psi2", "qd1", "qd2", "psid1", "psid2", "kappa2", "kappa11",
             "kappa12", "T_links", "V_springs", "T_motors", "spring1", "spring2")
N_OUT = len(OUT_NAMES)


@njit(cache=True)
def run_periods(prm, y, h, nsub, U_all, C, kappa2):
    """Integrate len(U_all) periods (U_all[k]: the stage inputs of period k, see integrate),
    writing C and kappa_2 after each into C[k + 1], kappa2[k + 1] (row 0: the initial state).
    Returns (status, periods done, largest torque demand): the loop of Plant.step in one call,
    for studies of many runs."""
    acc = np.empty(4)
    out = np.empty(N_OUT)
    outputs(prm, y, out)
    C[0, 0] = y[0]
    C[0, 1] = y[1]
    kappa2[0] = out[8]
    peak = 0.0
    for k in range(U_all.shape[0]):
        st, _ = integrate(prm, y, h, nsub, U_all[k], acc)
        if st != 0:
            return st, k, peak
        peak = max(peak, acc[3])
        outputs(prm, y, out)
        C[k + 1, 0] = y[0]
        C[k + 1, 1] = y[1]
        kappa2[k + 1] = out[8]
    return 0, U_all.shape[0], peak


@njit(cache=True)
def record_periods(prm, y, h, nsub, U_all, S, T):
    """run_periods that records what a bench records: after each period k, S[k + 1] = [x, y,
    q_a1, q_a2, q_d1, q_d2] (C, the motor and the link angles) and T[k + 1] the period's mean
    applied torques (row 0: the initial state, no torque). Returns (status, periods done)."""
    acc = np.empty(4)
    out = np.empty(N_OUT)
    outputs(prm, y, out)
    S[0, 0], S[0, 1], S[0, 2], S[0, 3], S[0, 4], S[0, 5] = y[0], y[1], y[4], y[5], out[0], out[1]
    T[0, 0] = 0.0
    T[0, 1] = 0.0
    for k in range(U_all.shape[0]):
        st, _ = integrate(prm, y, h, nsub, U_all[k], acc)
        if st != 0:
            return st, k
        outputs(prm, y, out)
        S[k + 1, 0] = y[0]
        S[k + 1, 1] = y[1]
        S[k + 1, 2] = y[4]
        S[k + 1, 3] = y[5]
        S[k + 1, 4] = out[0]
        S[k + 1, 5] = out[1]
        T[k + 1, 0] = acc[0]
        T[k + 1, 1] = acc[1]
    return 0, U_all.shape[0]


@njit(cache=True)
def fill_inputs(U, tau_prev, tau, ramp, ref0, ref1, has_ref1, period):
    """Drive inputs at the 2 nsub + 1 stage instants of a period into U (see rhs): the feedforward
    held (ramp false) or ramped from tau_prev to tau; the references (ref = [q_a1, q_a2, qd_a1,
    qd_a2, q_d1, q_d2, qd_d1, qd_d2], motor then link, rad and rad/s) on the cubic Hermite curve
    from ref0 to ref1, or extrapolated at their rates without ref1."""
    m = U.shape[0] - 1
    h = period
    for j in range(m + 1):
        s = j / m
        s2 = s * s
        s3 = s2 * s
        for i in range(2):
            U[j, i] = tau_prev[i] + s * (tau[i] - tau_prev[i]) if ramp else tau[i]
            for r in range(2):
                q0, v0 = ref0[4 * r + i], ref0[4 * r + 2 + i]
                if has_ref1:
                    q1, v1 = ref1[4 * r + i], ref1[4 * r + 2 + i]
                    U[j, 2 + 4 * r + i] = ((2 * s3 - 3 * s2 + 1) * q0 + (s3 - 2 * s2 + s) * h * v0
                                           + (-2 * s3 + 3 * s2) * q1 + (s3 - s2) * h * v1)
                    U[j, 4 + 4 * r + i] = ((6 * s2 - 6 * s) * q0 / h + (3 * s2 - 4 * s + 1) * v0
                                           + (-6 * s2 + 6 * s) * q1 / h + (3 * s2 - 2 * s) * v1)
                else:
                    U[j, 2 + 4 * r + i] = q0 + v0 * s * h
                    U[j, 4 + 4 * r + i] = v0


@njit(cache=True)
def advance(prm, y, h, nsub, U, acc, servo, link):
    """integrate over one period with the drives' gains acting only where the period has a
    reference: the motor PD without one (servo false), the link law without a link reference
    (link false) are off for this period (prm is restored)."""
    off = np.empty(8, dtype=np.int64)        # the gain slots turned off
    n = 0
    if not servo:
        for j in range(KP1_, KD2_ + 1):
            off[n] = j
            n += 1
    if not link:
        for jj in range(2):
            for j in range(D0_ + NJ * jj + DKPL_, D0_ + NJ * jj + DKDL_ + 1):
                off[n] = j
                n += 1
    saved = np.empty(n)
    for m in range(n):
        saved[m] = prm[off[m]]
        prm[off[m]] = 0.0
    st, i = integrate(prm, y, h, nsub, U, acc)
    for m in range(n):
        prm[off[m]] = saved[m]
    return st, i


@njit(cache=True)
def period_step(prm, y, h, nsub, U, acc, tau_prev, tau, ramp, ref0, ref1, has_ref1, period,
                servo, link):
    """fill_inputs then advance: one compiled call per period (the drives' hot path)."""
    fill_inputs(U, tau_prev, tau, ramp, ref0, ref1, has_ref1, period)
    return advance(prm, y, h, nsub, U, acc, servo, link)
