"""The model that identification fits: its unknowns (Layout) and its predictions, linear in
all of them but the kinematic error.

Sign conventions of params.py and harmonic_drive.py; i = joint 1, 2:
  link      W_i(q_d, qd_d, qdd_d; m) + s_i = 0                 W: link torque the links need
  motor     tau_i = I_a qdd_a,i + s_i de_i + tau_f,i(qd_a,i)
  spring    s_i = T_i(e_i) + T_h,i zeta_i,  e_i = q_d,i + q_a,i/n - eps_i,
            eps_i = a_i sin 2 q_a,i + b_i cos 2 q_a,i  (A = hypot(a, b), phi = atan2(b, a))
            de_i = de_i/dq_a,i = 1/n - 2 (a_i cos 2 q_a,i - b_i sin 2 q_a,i)
  friction  tau_f,i = F_c,i h + (F_s,i - F_c,i) h exp(-(w/w_s)^2) + c_i w,  h = tanh(w/w_eps)
W is linear in the point masses m = (m_B1, m_C1, m_C2, m_C3, m_D2) of eqs. (9)-(20), which are the
base (identifiable) combinations of the links' masses, first moments and inertias in the plane:
a planar body's kinetic energy through two of its points has three coefficients, the links on the
base one each, and coefficients on a shared joint add. T_i is the drive description's curve
with its breakpoints and smoothing bands (fixed) and its segment stiffnesses free; zeta_i is the
Dahl element's normalised state along the measured deflection (its loop width fixed by the
description, its level T_h,i free).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import harmonic_drive as hd
from .harmonic_drive import DriveParams
from .motion_signals import Signals, friction_shapes
from .params import RobotParams
from .regressor import chain, dahl_state, dahl_state_mean, link_regressor

MASSES = ("m_B1", "m_C1", "m_C2", "m_C3", "m_D2")


@dataclass
class Layout:
    """The unknowns: names, nominal values (for scaling and the written file) and columns."""

    names: list
    nominal: np.ndarray
    curve_bands: tuple          # per joint: (b, w) of the bands with a free stiffness step
    hysteresis: tuple           # per joint: True when the Dahl level is free
    drive: DriveParams
    p: RobotParams

    def index(self, name) -> int:
        return self.names.index(name)


def layout(p: RobotParams, drive: DriveParams, kinematic_error: bool = True) -> Layout:
    """Parameter vector for robot p with drive description `drive` (its curve's bands, its
    hysteresis width and friction law shape fixed)."""
    m = p.masses
    names = list(MASSES) + ["I_a"]
    nominal = [m.m_B1, m.m_C1, m.m_C2, m.m_C3, m.m_D2, p.I_a]
    bands, hyst = [], []
    for i in range(2):
        k0, b, dk, w = drive.curve(p.k, i)
        used = [j for j in range(len(b)) if dk[j] != 0.0]
        bands.append((b[used], w[used]))
        seg = [k0] + list(k0 + np.cumsum(dk[used]))
        top = len(seg) - 1
        for j in range(len(seg)):
            names.append(f"stiffness_{i + 1}" if j == top else f"stiffness_{i + 1}_segment_{j}")
            nominal.append(seg[j])
        th, _ = drive.hysteresis_terms(p.k, i)
        hyst.append(th > 0)
        if th > 0:
            names.append(f"hysteresis_torque_{i + 1}")
            nominal.append(th)
        names += [f"coulomb_{i + 1}", f"stribeck_{i + 1}", f"viscous_{i + 1}"]
        nominal += [drive.coulomb[i], drive.stribeck[i] if drive.stribeck[i] > 0 else
                    drive.coulomb[i], drive.viscous[i]]
        if kinematic_error:
            a = drive.kinematic_error[i]
            ph = drive.kinematic_error_phase[i]
            names += [f"kinematic_error_cos_{i + 1}", f"kinematic_error_sin_{i + 1}"]
            nominal += [a * math.cos(ph), a * math.sin(ph)]
    return Layout(names=names, nominal=np.array(nominal, dtype=float), curve_bands=tuple(bands),
                  hysteresis=tuple(hyst), drive=drive, p=p)


def segment_basis(bands, e):
    """phi (N, nseg) with T(e) = phi @ (segment stiffnesses) and its slope dphi/de: a curve with
    stiffness K_j above band j is K_0 e + sum_j (K_j - K_{j-1}) (band j's smoothed ramp)."""
    b, w = bands
    e = np.asarray(e, dtype=float)
    # hd.curve_derivatives of a unit stiffness step at each band (rows), its T and T' only
    s = (np.abs(e)[None, :] - b[:, None]) / w[:, None] + 0.5
    ramps = np.empty((len(b) + 1, len(e)))
    slopes = np.empty_like(ramps)
    ramps[0], slopes[0] = e, 1.0
    ramps[1:] = hd.smoothstep_integral(s, np.clip(s, 0.0, 1.0))
    ramps[1:] *= w[:, None]
    ramps[1:] *= np.where(e >= 0, 1.0, -1.0)
    slopes[1:] = hd.smoothstep_derivatives(s, 0)[0]
    # columns in segment stiffnesses K_j (difference form -> cumulative form)
    ramps[:-1] -= ramps[1:]
    slopes[:-1] -= slopes[1:]
    return ramps.T, slopes.T


def predict(lay: Layout, s: Signals, Y, theta, hyst_states, link_only: bool = False):
    """Predictions f (N, 4: link 1, link 2, motor 1, motor 2) and the Jacobian (N, 4, P);
    link_only: those of the link rows alone (N, 2), (N, 2, P)."""
    p = lay.p
    n = p.n
    N = len(s)
    P = len(lay.names)
    motor = not link_only
    f = np.zeros((N, 4 if motor else 2))
    J = np.zeros((N, 4 if motor else 2, P))
    im = [lay.index(x) for x in MASSES]
    f[:, 0:2] = (Y.reshape(-1, len(im)) @ theta[im]).reshape(N, 2)   # one gemv, not N
    J[:, 0:2, im] = Y
    ia = lay.index("I_a")
    if motor:
        f[:, 2:4] = theta[ia] * s.qdd_a
        J[:, 2:4, ia] = s.qdd_a
    for i in range(2):
        j = i + 1
        names = lay.names
        seg = segment_indices(lay, i)
        e = deflection(lay, s, theta, i)
        de = np.full(N, 1.0 / n)
        kc = f"kinematic_error_cos_{j}"
        has_ke = kc in names
        if has_ke:
            ic, is_ = names.index(kc), names.index(f"kinematic_error_sin_{j}")
            a, b = theta[ic], theta[is_]
            s2, c2 = s.harmonics[0][:, i], s.harmonics[1][:, i]
            de = de - 2.0 * (a * c2 - b * s2)
        phi, dphi = segment_basis(lay.curve_bands[i], e)
        K = dphi @ theta[seg]
        spring = phi @ theta[seg]
        dspring = {k: phi[:, c] for c, k in enumerate(seg)}
        ht = f"hysteresis_torque_{j}"
        if ht in names:
            ih = names.index(ht)
            zeta = hyst_states[i]
            spring = spring + theta[ih] * zeta
            dspring[ih] = zeta
        f[:, i] += spring
        for k, col in dspring.items():
            J[:, i, k] = col
        if has_ke:
            ds_da, ds_db = -K * s2, -K * c2
            J[:, i, ic], J[:, i, is_] = ds_da, ds_db
        if not motor:
            continue
        f[:, 2 + i] += spring * de
        for k, col in dspring.items():
            J[:, 2 + i, k] = col * de
        if has_ke:
            J[:, 2 + i, ic] = ds_da * de - 2.0 * spring * c2
            J[:, 2 + i, is_] = ds_db * de + 2.0 * spring * s2
        w = s.qd_a[:, i]
        if s.friction is not None:
            h, g = s.friction[:, i, 0], s.friction[:, i, 1]
        else:
            h, g = friction_shapes(w, lay.drive)
        icf, isf, ivf = (names.index(f"{x}_{j}") for x in ("coulomb", "stribeck", "viscous"))
        # F_c h + (F_s - F_c) g + c w = F_c (h - g) + F_s g + c w
        f[:, 2 + i] += theta[icf] * (h - g) + theta[isf] * g + theta[ivf] * w
        J[:, 2 + i, icf] = h - g
        J[:, 2 + i, isf] = g
        J[:, 2 + i, ivf] = w
    return f, J


def segment_indices(lay: Layout, i: int) -> list:
    """Indices of joint i's curve segment stiffnesses, in the order of segment_basis's
    columns."""
    j = i + 1
    names = lay.names
    seg = [k for k, nm in enumerate(names) if nm == f"stiffness_{j}"
           or nm.startswith(f"stiffness_{j}_segment_")]
    return sorted(seg, key=lambda k: (names[k] == f"stiffness_{j}", names[k]))


def deflection(lay: Layout, s: Signals, theta, i: int):
    """Joint i's spring deflection e_i along s with theta's kinematic error."""
    e = s.q_d[:, i] + s.q_a[:, i] / lay.p.n
    kc = f"kinematic_error_cos_{i + 1}"
    if kc in lay.names:
        a = theta[lay.index(kc)]
        b = theta[lay.index(f"kinematic_error_sin_{i + 1}")]
        e = e - (a * s.harmonics[0][:, i] + b * s.harmonics[1][:, i])
    return e


def deflections(lay: Layout, s: Signals, theta):
    return [deflection(lay, s, theta, i) for i in range(2)]


def hysteresis_state(lay: Layout, s: Signals, theta, bounds, i: int):
    """Joint i's zeta along each recording's deflections (restarted at each recording), or
    None when its Dahl level is not fitted. Where the signals carry draws of the link
    encoders' noise (Signals.link_noise) the state is extrapolated to no noise from the
    readings' and the readings' with as much noise again (their mean over the draws):
    2 zeta(e) - mean zeta(e + u), the simulation-extrapolation of errors-in-variables (Cook and
    Stefanski 1994), linear in the noise's variance."""
    if not lay.hysteresis[i]:
        return None
    e = deflection(lay, s, theta, i)
    width, ratio = lay.drive.hysteresis[i], lay.drive.hysteresis_stiffness
    z = np.empty(len(s))
    for a, b in zip(bounds[:-1], bounds[1:]):
        z[a:b] = dahl_state(e[a:b], width, ratio)
        if s.link_noise is not None:
            z[a:b] = 2.0 * z[a:b] - dahl_state_mean(e[a:b], s.link_noise[a:b, i, :], width, ratio)
    return z


def hysteresis_states(lay: Layout, s: Signals, theta, bounds):
    """zeta per joint along each recording's deflections (restarted at each recording)."""
    if not any(lay.hysteresis):
        return (None, None)
    return tuple(hysteresis_state(lay, s, theta, bounds, i) for i in range(2))


def spring_columns(lay: Layout, s: Signals, theta, bounds, i: int):
    """(indices, columns (N, m)): joint i's spring torque in its link row, linear in the
    link-side parameters at theta's kinematic error: its curve segments' columns (phi) and its
    hysteresis level's (zeta), as in predict's Jacobian."""
    idx = segment_indices(lay, i)
    cols = [segment_basis(lay.curve_bands[i], deflection(lay, s, theta, i))[0]]
    zeta = hysteresis_state(lay, s, theta, bounds, i)
    if zeta is not None:
        idx = idx + [lay.index(f"hysteresis_torque_{i + 1}")]
        cols.append(zeta[:, None])
    return idx, np.hstack(cols)


def regressor_condition(p: RobotParams, drive: DriveParams, s: Signals) -> float:
    """Condition number of the column-scaled regressor at the nominal model along signals s
    (row groups weighted by the inverse rms of their prediction): what an excitation design
    minimises."""
    lay = layout(p, drive, any(a > 0 for a in drive.kinematic_error))
    ch = chain(p, s)
    Y = link_regressor(ch)
    hyst = hysteresis_states(lay, s, lay.nominal, np.array([0, len(s)]))
    f, J = predict(lay, s, Y, lay.nominal, hyst)
    g = np.sqrt(np.mean(f ** 2, axis=0))
    A = (J / np.where(g > 0, g, 1.0)[None, :, None]).reshape(-1, len(lay.names))
    col = np.linalg.norm(A, axis=0)
    sv = np.linalg.svd(A / np.where(col > 0, col, 1.0), compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
