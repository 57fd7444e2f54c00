"""The drives' hysteresis along a plan, predicted from a known start (the drive homed, its spring
unloaded): what lets a feedforward put the hysteresis deflection into the motor references.

The Dahl element of harmonic_drive (dz/dt = sigma de/dt (1 - s z / T_h), s = sgn(de/dt)) is a
function of the deflection between reversals of de/dt:
  Z(e) = s T_h - (s T_h - z_r) exp(-sigma s (e - e_r) / T_h)
from the state (e_r, z_r) at the last reversal. The link equation W + T(e) + z = 0 gives the
deflection as the root of F(e) = T(e) + Z(e) = -W, F increasing (F' = T' + sigma (1 - s z/T_h)
> 0), so de/dt = -dW/dt / F' and the reversals of e are those of the plan's link torque W. W
is the plan's (link side, independent of the drive), so the branches of a plan are found once:
the sign changes of dW/dt, refined to 1e-12 s, each with its state from the branch before.

The correction. What the feedforward adds to the deflection of its curve without lost motion
(delta = T^-1(W), q_a = -n (q_d + delta)) is d(t) = E_0(W) - E(W), E the deflection with the
lost motion and the hysteresis branches, E_0 without. Taken exactly, d has the lost motion's
and the reversals' fast steps (within a few 0.1 ms): the motor would have to jump n d there,
measured up to 2.7x the plan's peak torque on the study's identified plants. So d is smoothed
by a Gaussian of drive.hysteresis_smoothing s (a zero-phase low pass: the rest's deflection is
kept), with its rates and accelerations from the kernel's derivatives, so that the motor
reference, its rate and its torque stay one function. Measured on 8 identified plants of the
study (pd, the paper's law): the peak torque 9.7-20.8 -> 9.7-11.3 N m at 5 ms, the tracking
error and the goal distance within 0.005 mm of the exact correction's. A longer smoothing lowers
the motor's torque where the lost motion is crossed (as 1 / sigma^2) for a larger tracking
error: docs/robustness.md. No rclpy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import harmonic_drive as hd

GRID = 4000                  # samples of dW/dt over the plan to find its sign changes
NEWTON_STEPS = 60
STEPS = 25                   # samples of d per standard deviation of the Gaussian
REACH = 8.0                  # kernel half-width in standard deviations (tail below 1e-14)


@dataclass(frozen=True)
class Branches:
    """One joint's hysteresis branches along a plan: branch j holds from t0[j] (s) on, with
    direction s[j] (+1: e increasing) from the state (e_r[j] rad, z_r[j] N m) at its start.
    T_h, sigma: the Dahl element (N m, N m/rad); curve: the torque-deflection curve."""

    t0: np.ndarray
    s: np.ndarray
    e_r: np.ndarray
    z_r: np.ndarray
    T_h: float
    sigma: float
    curve: tuple

    def at(self, t):
        """(s, e_r, z_r) arrays of the branch that holds at times t."""
        j = np.clip(np.searchsorted(self.t0, np.asarray(t, dtype=float), side="right") - 1,
                    0, len(self.t0) - 1)
        return self.s[j], self.e_r[j], self.z_r[j]


def _z(br, s, e_r, z_r, e):
    """Z(e) on the branch and its slope dZ/de = sigma (1 - s Z / T_h)."""
    Z = s * br.T_h - (s * br.T_h - z_r) * np.exp(-br.sigma * s / br.T_h * (e - e_r))
    return Z, br.sigma * (1.0 - s * Z / br.T_h)


def solve_deflection(br, s, e_r, z_r, W):
    """e with T(e) + Z(e) = -W on the given branches (arrays): Newton from e_0 = T^-1(-W - z_r),
    kept inside the bracket e_0 -+ 2 T_h / K_0 (|z - z_r| <= 2 T_h, and the curve is nowhere
    softer than K_0) on the branch's side of e_r (it moves one way), bisecting where a step
    would leave it; each entry stops once its step is below 1e-15 of its size."""
    W = np.asarray(W, dtype=float)
    s, e_r, z_r = (np.broadcast_to(x, W.shape) for x in (s, e_r, z_r))
    e = hd.inverse_curve(br.curve, -W - z_r)
    reach = 2.0 * br.T_h / br.curve[0] * (1.0 + 1e-9)
    lo, hi = e - reach, e + reach
    lo = np.where(s > 0, np.minimum(np.maximum(lo, e_r), hi), lo)
    hi = np.where(s < 0, np.maximum(np.minimum(hi, e_r), lo), hi)
    e = np.clip(e, lo, hi)
    act = np.arange(W.size)
    for _ in range(NEWTON_STEPS):
        ea = e[act]
        T, T1 = hd.curve_torque_stiffness(br.curve, ea)
        Z, dz = _z(br, s[act], e_r[act], z_r[act], ea)
        f = T + Z + W[act]
        la = np.where(f < 0, ea, lo[act])
        ha = np.where(f > 0, ea, hi[act])
        lo[act], hi[act] = la, ha
        new = ea - f / (T1 + dz)
        new = np.where((new <= la) | (new >= ha), 0.5 * (la + ha), new)
        e[act] = new
        act = act[np.abs(new - ea) > 1e-15 * np.maximum(np.abs(ea), 1e-12)]
        if act.size == 0:
            break
    return e


def branches(drive, k: float, i: int, W_of_t, T: float, z0: float = 0.0,
             samples=None) -> Branches | None:
    """Joint i's branches along a plan of duration T (s) whose link torque of joint i is
    W_of_t(t) -> (W, dW/dt) (arrays), from the hysteresis torque z0 (N m) at rest at t = 0;
    None when the drive has no hysteresis. samples: (t, dW/dt) inside (0, T) where the sign
    changes are looked for (default: GRID of them)."""
    T_h, sigma = drive.hysteresis_terms(k, i)
    if T_h <= 0:
        return None
    curve = drive.curve(k, i)
    probe = Branches(np.zeros(1), np.ones(1), np.zeros(1), np.zeros(1), T_h, sigma, curve)
    W0 = float(W_of_t(np.array([0.0]))[0][0])
    e0 = float(hd.inverse_curve(curve, np.array([-W0 - z0]))[0])     # at rest: T(e) = -W - z
    if samples is None:
        t = np.linspace(0.0, T, GRID + 1)[1:-1]
        wd = W_of_t(t)[1]
    else:
        t, wd = samples
    sg = np.sign(wd)
    nz = np.flatnonzero(sg != 0)
    t0, s, e_r, z_r = [0.0], [], [e0], [z0]
    if nz.size == 0:
        return Branches(np.array(t0), np.ones(1), np.array(e_r), np.array(z_r), T_h, sigma,
                        curve)
    from scipy.optimize import brentq     # here: a linear drive's nodes never import it
    s.append(-sg[nz[0]])
    for a, b in zip(nz[:-1], nz[1:]):
        if sg[a] == sg[b]:
            continue
        tr = brentq(lambda x: float(W_of_t(np.array([x]))[1][0]), t[a], t[b], xtol=1e-12)
        Wr = float(W_of_t(np.array([tr]))[0][0])
        er = float(solve_deflection(probe, np.array([s[-1]]), np.array([e_r[-1]]),
                                    np.array([z_r[-1]]), np.array([Wr]))[0])
        zr = float(_z(probe, s[-1], e_r[-1], z_r[-1], er)[0])
        t0.append(tr)
        s.append(-sg[b])
        e_r.append(er)
        z_r.append(zr)
    return Branches(np.array(t0), np.array(s, dtype=float), np.array(e_r), np.array(z_r),
                    T_h, sigma, curve)


def import_solvers() -> None:
    """Import what a correction is built with (scipy's root finder and Gaussian filter, imported
    where used so that a linear drive's commands and nodes never pay their 0.7 s): a node whose
    drive has a history calls it at start-up, and its first plan does not pay it."""
    import scipy.ndimage  # noqa: F401
    import scipy.optimize  # noqa: F401


class HysteresisCorrection:
    """The smoothed deflection correction d(t) of both joints along one plan (module doc):
    jets(t, order) gives, per joint, [d, d', ...] (rad, rad/s, ...) at plan times t, or None
    for a joint with nothing to correct. Built once per plan and model; z0: the hysteresis
    torques (N m) at rest at the plan's start (0: homed, unloaded); z_end: those at rest at its
    goal, the next plan's z0."""

    def __init__(self, p, traj, drive, W_of_t, z0=(0.0, 0.0)):
        from scipy.ndimage import gaussian_filter1d     # as brentq in branches()
        dm = drive.model_part()
        base = dm.invertible_part()
        self.step = step = dm.hysteresis_smoothing / STEPS
        m0 = int(math.ceil(REACH * STEPS)) + 1
        self.t0 = -m0 * step
        self.t = self.t0 + step * np.arange(int(math.ceil(traj.T / step)) + 2 * m0 + 1)
        tp = np.clip(self.t, 0.0, traj.T)
        W = W_of_t(tp)
        inside = (self.t > 0) & (self.t < traj.T)
        self.smooth, self.z_end = [], []
        for i in range(2):
            if dm.lost_motion[i] <= 0 and dm.hysteresis[i] <= 0:
                self.smooth.append(None)
                self.z_end.append(0.0)
                continue
            br = branches(dm, p.k, i, lambda x, i=i: tuple(w[i] for w in W_of_t(x)), traj.T,
                          z0[i], (self.t[inside], W[1][i][inside]))
            if br is None:
                e = hd.inverse_curve(dm.curve(p.k, i), -W[0][i])
                self.z_end.append(0.0)
            else:                    # the grid ends at rest at the goal: its last state
                sj, ej, zj = br.at(tp)
                e = solve_deflection(br, sj, ej, zj, W[0][i])
                self.z_end.append(float(_z(br, sj[-1], ej[-1], zj[-1], e[-1])[0]))
            d = hd.inverse_curve(base.curve(p.k, i), -W[0][i]) - e
            self.smooth.append([gaussian_filter1d(d, STEPS, order=m, mode="nearest",
                                                  truncate=REACH) / step ** m
                                for m in range(3)])

    def jets(self, t, order: int):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        x = np.clip((t - self.t0) / self.step, 0.0, len(self.t) - 1.0)
        j = np.minimum(x.astype(np.int64), len(self.t) - 2)
        u = x - j
        return [None if g is None else _quintic_hermite(g, j, u, order, self.step)
                for g in self.smooth]


def _quintic_hermite(g, j, u, order, h):
    """[f, f', ...] (up to `order`, at most 2) at t_j + u h of the quintic Hermite
    interpolant of the grid's values and first two derivatives g = (f, f', f''): C^2, so the
    reference, its rate and the torque's acceleration are one function."""
    y0, y1 = g[0][j], g[0][j + 1]
    v0, v1 = g[1][j] * h, g[1][j + 1] * h
    a0, a1 = g[2][j] * h * h, g[2][j + 1] * h * h
    c = [y0, v0, 0.5 * a0,
         10 * (y1 - y0) - 6 * v0 - 4 * v1 - 1.5 * a0 + 0.5 * a1,
         -15 * (y1 - y0) + 8 * v0 + 7 * v1 + 1.5 * a0 - a1,
         6 * (y1 - y0) - 3 * (v0 + v1) - 0.5 * (a0 - a1)]
    out = []
    for m in range(min(order, 2) + 1):
        acc = 0.0 * u
        for k in range(5, m - 1, -1):
            acc = acc * u + c[k] * math.perm(k, m)
        out.append(acc / h ** m)
    return out
