"""Identification of the flexible-joint 5R from measured motion: which parameters, how, how well.

Model (sign conventions of params.py and harmonic_drive.py; i = joint 1, 2):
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
description, its level T_h,i free). Everything is linear in the unknowns but the kinematic error
(a, b), which enters through e and de: its phase is searched first (_kinematic_error_start).
Every term is low-passed at the signals' band after it is formed (_Problem); the link rows are
weighted by their link torque, the row groups of the final residuals and standard errors by the
inverse of their residual rms.

The link rows fix the direction of the link-side parameters (_stage_link), the motor rows
their scale (_stage_motor). Standard errors: the delete-one-block jackknife (filtered
derivatives make neighbouring residuals correlated; the estimator has two stages). A
parameter the data does not determine (a direction of the column-scaled regressor with a
singular value below RANK_TOL of the largest, or a relative standard error above SE_MAX for the
essential ones) is reported by name; `identify` raises IdentificationError naming the
essential ones.

Fixed, not identified (they enter nonlinearly or cannot be separated here): the curve's
breakpoints and lost-motion width, w_s and w_eps of the friction law, the hysteresis loop's
width, the plant's extra viscous terms c_motor (the same regressor as drive.viscous) and c_link.
"""
from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field

import numpy as np

from .harmonic_drive import DriveParams
from .motion_signals import (BAND, IdentificationError, Signals, friction_shapes,  # noqa: F401
                             predicted_signals, signals_from_samples)
from .params import RobotParams
from .regressor import Chain, chain, dahl_state, link_regressor, take_chain  # noqa: F401

MASSES = ("m_B1", "m_C1", "m_C2", "m_C3", "m_D2")
ESSENTIAL = MASSES + ("I_a", "stiffness_1", "stiffness_2")
RANK_TOL = 1e-9
SE_MAX = 0.5                 # relative standard error above which an essential one is not found
KE_PROBE = math.radians(1.0 / 60.0)   # rad: the kinematic error's trial amplitude
START_PHASES = 16
START_REFINE = 8             # golden-section steps per joint and pass
JACKKNIFE_ITERATIONS = 3     # each replicate starts from the whole fit's estimate
EXCITED_TOL = 1e-2           # a link-side column below this of the largest: not reached
KAPPA_MIN = 0.05             # rows closer than this to a type 1 or 2 singularity are left out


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


def _segment_basis(bands, e):
    """phi (N, nseg) with T(e) = phi @ (segment stiffnesses) and its slope dphi/de: a curve with
    stiffness K_j above band j is K_0 e + sum_j (K_j - K_{j-1}) (band j's smoothed ramp)."""
    b, w = bands
    nseg = len(b) + 1
    ramps, slopes = [e], [np.ones_like(e)]
    sg = np.where(e >= 0, 1.0, -1.0)
    a = np.abs(e)
    for j in range(len(b)):
        # hd.curve_derivatives of a unit stiffness step at band j, its T and T' only
        s = (a - b[j]) / w[j] + 0.5
        si = np.clip(s, 0.0, 1.0)
        ramps.append(sg * (w[j] * np.where(s >= 1, s - 0.5, si ** 5 * (
            7 - 14 * si + 10 * si ** 2 - 2.5 * si ** 3))))
        slopes.append(si ** 4 * (35 - 84 * si + 70 * si ** 2 - 20 * si ** 3))
    ramps, slopes = np.column_stack(ramps), np.column_stack(slopes)
    # columns in segment stiffnesses K_j (difference form -> cumulative form)
    A = np.zeros((nseg, nseg))
    for j in range(nseg):
        A[j, j] = 1.0
        if j + 1 < nseg:
            A[j + 1, j] = -1.0
    return ramps @ A, slopes @ A


@dataclass
class Fit:
    """Estimates, standard errors and the residuals per row group."""

    names: list
    theta: np.ndarray
    se: np.ndarray
    nominal: np.ndarray
    residual_rms: dict
    residuals: dict
    rows_used: int
    rows_total: int
    singular_ratio: float
    unidentifiable: list
    iterations: int
    ratio_se: np.ndarray | None = None   # relative se of the link-side ratios (NaN elsewhere)
    scale: float = 1.0                   # alpha: theta_L / (the link rows' solution)
    scale_se: float = math.nan           # its standard error (relative to it)
    reference: str = ""                  # the link-side parameter the ratios are taken to
    fixed: list = field(default_factory=list)
    layout: Layout | None = None
    unexcited: list = field(default_factory=list)   # not reached by the motion (see _excited)

    def value(self, name) -> float:
        return float(self.theta[self.names.index(name)])

    def error(self, name) -> float:
        return float(self.se[self.names.index(name)])

    def relative_se(self) -> np.ndarray:
        """se relative to the description's value (to the estimate where that is 0)."""
        scale = np.where(self.nominal != 0, np.abs(self.nominal), np.abs(self.theta))
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(scale > 0, self.se / scale, np.inf)

    def table(self) -> list:
        rel = self.relative_se()
        rr = self.ratio_se if self.ratio_se is not None else np.full(len(self.names), math.nan)
        return [{"name": n, "value": float(v), "se": float(s), "nominal": float(m),
                 "relative_se": float(r), "ratio_relative_se": float(q),
                 "identified": n not in self.unidentifiable,
                 "reached": n not in self.unexcited}
                for n, v, s, m, r, q in zip(self.names, self.theta, self.se, self.nominal, rel,
                                            rr)]


def _model(lay: Layout, s: Signals, Y, theta, hyst_states):
    """Predictions f (N, 4: link 1, link 2, motor 1, motor 2) and the Jacobian (N, 4, P)."""
    p = lay.p
    n = p.n
    N = len(s)
    P = len(lay.names)
    f = np.zeros((N, 4))
    J = np.zeros((N, 4, P))
    im = [lay.index(x) for x in MASSES]
    f[:, 0:2] = Y @ theta[im]
    J[:, 0:2, im] = Y
    ia = lay.index("I_a")
    f[:, 2:4] = theta[ia] * s.qdd_a
    J[:, 2:4, ia] = s.qdd_a
    for i in range(2):
        j = i + 1
        names = lay.names
        seg = [k for k, nm in enumerate(names) if nm == f"stiffness_{j}"
               or nm.startswith(f"stiffness_{j}_segment_")]
        seg.sort(key=lambda k: (names[k] == f"stiffness_{j}", names[k]))
        qa = s.q_a[:, i]
        e = s.q_d[:, i] + qa / n
        de = np.full(N, 1.0 / n)
        kc = f"kinematic_error_cos_{j}"
        has_ke = kc in names
        if has_ke:
            ic, is_ = names.index(kc), names.index(f"kinematic_error_sin_{j}")
            a, b = theta[ic], theta[is_]
            s2, c2 = np.sin(2 * qa), np.cos(2 * qa)
            e = e - (a * s2 + b * c2)
            de = de - 2.0 * (a * c2 - b * s2)
        phi, dphi = _segment_basis(lay.curve_bands[i], e)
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
        f[:, 2 + i] += spring * de
        for k, col in dspring.items():
            J[:, i, k] = col
            J[:, 2 + i, k] = col * de
        if has_ke:
            ds_da, ds_db = -K * s2, -K * c2
            J[:, i, ic], J[:, i, is_] = ds_da, ds_db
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


def _deflections(lay: Layout, s: Signals, theta):
    out = []
    for i in range(2):
        e = s.q_d[:, i] + s.q_a[:, i] / lay.p.n
        kc = f"kinematic_error_cos_{i + 1}"
        if kc in lay.names:
            a = theta[lay.index(kc)]
            b = theta[lay.index(f"kinematic_error_sin_{i + 1}")]
            e = e - (a * np.sin(2 * s.q_a[:, i]) + b * np.cos(2 * s.q_a[:, i]))
        out.append(e)
    return out


def identify(p: RobotParams, drive: DriveParams, signals, kinematic_error: bool | None = None,
             iterations: int = 40, blocks: int = 10, progress=None) -> Fit:
    """Estimate the parameters of `layout(p, drive)` from one or more Signals (recordings).

    p, drive: the nominal description (start values, the curve's band layout, the fixed shapes).
    kinematic_error: fit a, b per joint (default: when the description has one). Raises
    IdentificationError naming the essential parameters the data cannot determine."""
    parts = [signals] if isinstance(signals, Signals) else list(signals)
    if not parts or sum(len(x) for x in parts) == 0:
        raise IdentificationError("no samples to identify from")
    kin = any(a > 0 for a in drive.kinematic_error) if kinematic_error is None else \
        kinematic_error
    lay = layout(p, drive, kin)
    prob = _problem(lay, parts)
    theta = lay.nominal.copy()
    theta[[lay.index(x) for x in lay.names if x.startswith("kinematic_error")]] = 0.0
    ref = _reference(prob, theta)
    theta = _kinematic_error_start(prob, theta)
    theta, ratios, alpha, it = _estimate(prob, theta, iterations, progress)
    f, J = prob.evaluate(theta)
    target = prob.target
    r = target - f
    rms = np.sqrt(np.mean(r ** 2, axis=0))
    weights = _weights(r, target, f)
    A = (J * weights[None, :, None]).reshape(-1, len(theta))
    col = np.linalg.norm(A, axis=0)
    col = np.where(col > 0, col, 1.0)
    sv = np.linalg.svd(A / col, compute_uv=False)
    ratio = float(sv[-1] / sv[0]) if sv[0] > 0 else 0.0
    se, se_ratios, se_alpha = _jackknife(prob, theta, blocks)
    info = _information_se(J, r, weights)
    se = np.maximum(se, info)
    L, _, _ = _groups(lay)
    rsel = np.full(len(theta), math.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        nom = np.where(lay.nominal[L] != 0, np.abs(lay.nominal[L]), np.abs(ratios[L]))
        rsel[L] = np.maximum(se_ratios[L] / np.abs(ratios[L]), info[L] / nom)
    scale_se = se_alpha / abs(alpha) if alpha != 0 else math.inf
    fit = Fit(names=lay.names, theta=theta, se=se, nominal=lay.nominal,
              residual_rms=dict(zip(("link_1", "link_2", "motor_1", "motor_2"), rms.tolist())),
              residuals={"t": prob.t, "r": r}, rows_used=len(prob.t),
              rows_total=prob.total,
              singular_ratio=ratio, unidentifiable=[], iterations=it, ratio_se=rsel,
              scale=alpha * lay.nominal[ref] / ratios[ref] if ratios[ref] else alpha,
              scale_se=scale_se, reference=lay.names[ref], fixed=fixed_parameters(drive),
              layout=lay)
    reached = _excited(lay, J, weights[0:2])
    fit.unexcited = [lay.names[k] for k in L if k not in reached]
    for n in fit.unexcited:
        fit.se[lay.index(n)] = math.inf
        fit.ratio_se[lay.index(n)] = math.inf
    fit.unidentifiable = _unidentifiable(A / col, fit)
    bad = [n for n in fit.unidentifiable if n in ESSENTIAL
           and not (n in fit.unexcited and n not in MASSES)]
    if bad:
        raise IdentificationError(
            "the data cannot identify " + ", ".join(bad) + _why(fit, bad)
            + ": use an exciting motion (fivebar plan --excitation)", fit)
    return fit


@dataclass
class _Problem:
    """The recordings as the fit sees them. The model is evaluated on every sample (the
    hysteresis state runs along each whole recording); its terms are then low-passed at the
    signals' band (each stretch of samples clear of the singularities on its own, its ends
    dropped) and taken every `step`-th sample: the fitted rows. mask: a subset of those (the
    jackknife's)."""

    lay: Layout
    s: Signals
    Y: np.ndarray
    bounds: np.ndarray
    runs: list                 # (a, b): stretches of samples clear of the singularities
    sos: np.ndarray | None
    edge: int
    step: int
    total: int
    zi: np.ndarray | None = None            # the filter's unit-step state (sosfilt_zi)
    varying: np.ndarray | None = None       # _varying(lay)
    mask: np.ndarray | None = None
    _target: np.ndarray | None = None
    _fixed_J: dict = field(default_factory=dict)  # rows -> the theta-independent Jacobian,
    #                                               filtered once

    def _filtered(self, x):
        out = []
        for a, b in self.runs:
            y = x[a:b] if self.sos is None else _zero_phase(self.sos, self.zi, x[a:b])
            out.append(y[self.edge:b - a - self.edge:self.step])
        return np.concatenate(out)

    def rows(self, x):
        """x (one row per sample) at the fitted rows."""
        y = self._filtered(x)
        return y if self.mask is None else y[self.mask]

    def jacobian_rows(self, J, first: int = 0):
        """rows(J) of a _model Jacobian (or of its rows first, first + 1, ...), filtering only
        its theta-dependent entries (_varying): the rest (masses, I_a, friction, and the zeros)
        is the data's, filtered once. The filter acts on each column alone, so this is rows(J)
        exactly."""
        N, R, P = J.shape
        var = self.varying - first * P
        var = var[(var >= 0) & (var < R * P)]
        if (first, R) not in self._fixed_J:
            fixed = J.reshape(N, R * P).copy()
            fixed[:, var] = 0.0
            self._fixed_J[first, R] = self._filtered(fixed)
        y = self._fixed_J[first, R].copy()
        y[:, var] = self._filtered(J.reshape(N, R * P)[:, var])
        y = y.reshape(-1, R, P)
        return y if self.mask is None else y[self.mask]

    def evaluate(self, theta, part: str = "all"):
        """(f, J) of _model at the fitted rows; part 'link' or 'motor': of those rows alone
        (f (n, 2), J (n, 2, P)), what each stage needs, at half the filtering."""
        f, J = _model(self.lay, self.s, self.Y, theta,
                      _hyst_states(self.lay, self.s, theta, self.bounds))
        if part == "all":
            return self.rows(f), self.jacobian_rows(J)
        a = {"link": 0, "motor": 2}[part]
        return self.rows(f[:, a:a + 2]), self.jacobian_rows(J[:, a:a + 2, :], a)

    @property
    def target(self):
        if self._target is None:
            tgt = np.zeros((len(self.s), 4))
            tgt[:, 2:4] = self.s.tau
            self._target = self.rows(tgt)
        return self._target

    @property
    def t(self):
        return self.rows(self.s.t)

    def subset(self, keep) -> "_Problem":
        """The same problem on the fitted rows where keep is True."""
        full = np.ones(len(self.t), dtype=bool) if self.mask is None else self.mask.copy()
        full[np.flatnonzero(full)] = keep
        return dataclasses.replace(self, mask=full, _target=None)


def _zero_phase(sos, zi, x):
    """scipy.signal.sosfiltfilt(sos, x, axis=0) (odd extension by 3 (2 sections + 1) samples,
    forward and backward from the steady state zi of each end), with zi computed once: the fit
    filters hundreds of times."""
    from scipy.signal import sosfilt
    n = 3 * (2 * len(sos) + 1)
    x = np.asarray(x)
    if len(x) <= n:
        raise ValueError(f"{len(x)} samples are too few for the {n}-sample padding")
    ext = np.concatenate([2 * x[0] - x[n:0:-1], x, 2 * x[-1] - x[-2:-(n + 2):-1]])
    z = zi.reshape((len(sos), 2) + (1,) * (x.ndim - 1))
    y, _ = sosfilt(sos, ext, axis=0, zi=z * ext[0])
    y, _ = sosfilt(sos, y[::-1], axis=0, zi=z * y[-1])
    return y[::-1][n:-n]


def _varying(lay: Layout) -> np.ndarray:
    """Flat indices (row * P + parameter) of the _model Jacobian's entries that depend on theta:
    joint j's curve segments, hysteresis level and kinematic error, in its link and motor rows
    (through the deflection and its hysteresis state)."""
    P = len(lay.names)
    out = []
    for k, name in enumerate(lay.names):
        m = re.match(r"(stiffness|hysteresis_torque|kinematic_error_cos|kinematic_error_sin)_"
                     r"(\d)", name)
        if m:
            j = int(m.group(2))
            out += [(j - 1) * P + k, (j + 1) * P + k]
    return np.array(sorted(out), dtype=int)


def _problem(lay: Layout, parts) -> _Problem:
    """The fit's rows from recordings `parts`: samples within KAPPA_MIN of a type 1 or 2
    singularity are left out (the regressor divides by kappa_2) and split the recording."""
    from scipy.signal import butter, sosfilt_zi
    s = Signals.concat(parts)
    ch = chain(lay.p, s)
    ok = (np.abs(ch.kappa2) > KAPPA_MIN) & (ch.kappa1 > KAPPA_MIN)
    Y = link_regressor(ch)
    Y[~ok] = 0.0
    bounds = np.cumsum([0] + [len(x) for x in parts])
    band, h = s.band, s.period
    if band is None:
        sos, edge, step = None, 0, 1
    else:
        sos = butter(4, band, fs=1.0 / h, output="sos")
        edge = int(math.ceil(3.0 / band / h))
        step = max(1, int(1.0 / (10.0 * band * h)))
    runs = []
    for a0, b0 in zip(bounds[:-1], bounds[1:]):
        edges = np.flatnonzero(np.diff(np.r_[0, ok[a0:b0].astype(int), 0]))
        for a, b in zip(edges[0::2], edges[1::2]):
            if b - a > 2 * edge + 8:
                runs.append((a0 + a, a0 + b))
    if not runs:
        raise IdentificationError(
            f"no stretch of samples clear of kappa {KAPPA_MIN} of a type 1 or type 2 singularity"
            + (f" and longer than {2 * edge * h:.3g} s (the {band:g} Hz band's ends)"
               if band else "") + ": no row to identify from")
    return _Problem(lay=lay, s=s, Y=Y, bounds=bounds, runs=runs, sos=sos, edge=edge,
                    step=step, total=len(s), zi=None if sos is None else sosfilt_zi(sos),
                    varying=_varying(lay))


def _groups(lay: Layout):
    """Indices of the link-side parameters (they make the homogeneous link rows: masses, curve
    stiffnesses, hysteresis levels), the motor-only ones (I_a, friction) and the kinematic
    error's."""
    kin = [k for k, n in enumerate(lay.names) if n.startswith("kinematic_error")]
    motor = [k for k, n in enumerate(lay.names) if n == "I_a" or n.split("_")[0] in
             ("coulomb", "stribeck", "viscous")]
    link = [k for k in range(len(lay.names)) if k not in kin and k not in motor]
    return link, motor, kin


def _reference(prob, theta) -> int:
    """The link-side parameter whose column in the link rows is largest (D-scaled): the one the
    link rows' solution is normalised on."""
    lay = prob.lay
    L, _, _ = _groups(lay)
    _, J = prob.evaluate(theta, "link")
    D = np.maximum(np.abs(lay.nominal[L]), 1e-12)
    cn = np.linalg.norm(J[:, 0:2, L].reshape(-1, len(L)) * D, axis=0)
    return L[int(np.argmax(cn))]


def _stage_link(prob, theta, iterations, progress=None):
    """The link rows, W + s = 0, are homogeneous in the link-side parameters theta_L: they fix
    its direction (the ratios of masses, stiffnesses and hysteresis levels), never its scale.
    For a given kinematic error they are linear in theta_L, so theta_L is their direction of
    least residual: the last right singular vector of the column-scaled link rows, over the
    parameters the motion reaches (_excited; the others follow the description at the same
    scale), fitted in scale to the description's values D, each weighted by how strongly its
    column is seen. Gauss-Newton steps on the kinematic error go between. No entry is held:
    holding one (the former way) lets the others shrink towards 0 when its column is weak
    (measured: m_D2 held, every other link-side value at 1.4 % of the truth)."""
    lay = prob.lay
    L, _, K = _groups(lay)
    D = np.maximum(np.abs(lay.nominal[L]), 1e-12)
    theta = theta.copy()
    cost = math.inf
    it = 0
    w = None
    for it in range(1, iterations + 1):
        f, J = prob.evaluate(theta, "link")
        if w is None or it == 4:      # weights from the start, then from a settled fit
            w = _link_weights(lay, J, theta)
            cost = math.inf
        on = np.isin(L, _excited(lay, J, w))
        Lx, Dx = np.asarray(L)[on], D[on]
        A = (J[:, 0:2, Lx] * w[None, :, None]).reshape(-1, len(Lx))
        col = np.linalg.norm(A, axis=0)
        _, sv, vt = np.linalg.svd(A / col, full_matrices=False)
        x = vt[-1] / col
        g = (col * Dx) ** 2             # how strongly each is seen: the scale's weights
        r = x / Dx
        c = (g @ r) / (g @ r ** 2)
        theta[L] = lay.nominal[L] * c * (g @ r) / g.sum()
        theta[Lx] = x * c
        if K:
            f, J = prob.evaluate(theta, "link")
            AK = (J[:, 0:2, :][:, :, K] * w[None, :, None]).reshape(-1, len(K))
            sc = np.linalg.norm(AK, axis=0)
            sc = np.where(sc > 0, sc, 1.0)
            theta[K] += _solve(AK / sc, (-f[:, 0:2] * w).ravel()) / sc
        new = float(sv[-1] ** 2)
        if progress is not None:
            progress(it, iterations)
        if abs(cost - new) <= 1e-10 * max(new, 1e-300):
            break
        cost = new
    return theta, it


def _link_weights(lay, J, theta):
    """Each link row's weight: 1 / the rms of its link torque W (the masses' part). Weights
    from the rows' residual instead (the former way) can differ by orders of magnitude where
    the start happens to fit one leg: the other leg's spring columns then fall below
    EXCITED_TOL and its link rows lose their spring (measured: a study plant, joint 2's
    stiffness left out and m_D2 identified at -0.94 kg for 1.47)."""
    im = [lay.index(x) for x in MASSES]
    return 1.0 / np.maximum(np.sqrt(np.mean((J[:, 0:2, im] @ theta[im]) ** 2, axis=0)), 1e-300)


def _excited(lay, J, w) -> list:
    """The link-side parameters the motion reaches: whose column in the (weighted) link rows,
    times the description's value, is at least EXCITED_TOL of the largest. A curve segment the
    deflection never enters has a zero column, an exact null direction of the homogeneous
    rows besides the truth's (measured: the top segment, above 12 N m, on plants whose motion
    stays below it): it cannot be identified and must not take part."""
    L, _, _ = _groups(lay)
    D = np.maximum(np.abs(lay.nominal[L]), 1e-12)
    c = np.linalg.norm((J[:, 0:2, L] * w[None, :, None]).reshape(-1, len(L)), axis=0) * D
    return [k for k, v in zip(L, c) if v > 0 and v >= EXCITED_TOL * c.max()]


def _kinematic_error_start(prob, theta):
    """A start for the kinematic error inside the truth's basin, which is narrow: about
    +-pi/8 in phase (the deflection it shifts is a quarter of the whole here, and it moves
    where the deflection meets the lost motion's soft zone). From a = b = 0 Gauss-Newton
    landed in another minimum; a linear fit with one stiffness per joint gets the phase within
    0.3 rad only. So each joint's phase is scanned (START_PHASES values at the description's
    amplitude, KE_PROBE where it has none) with the other joint at rest, each candidate scored
    by the link rows' residual with the link side solved for it; then each joint's phase is
    refined within a grid step (golden section) with the other's in place, twice (measured: a
    scan alone picked phases 0.15-0.22 rad off on 2 plants of 20, outside the basin). Each
    joint is scanned a second time with the other's phase in place: with the other's error
    left out, one joint's basin can vanish (measured: plants 453 and 977 of the study's 1000,
    joint 1 picked 1.3-1.5 rad off, and the link side refused)."""
    lay = prob.lay
    if not any(n.startswith("kinematic_error") for n in lay.names):
        return theta
    best = theta.copy()
    idx = [(lay.index(f"kinematic_error_cos_{i + 1}"), lay.index(f"kinematic_error_sin_{i + 1}"))
           for i in range(2)]
    amps = [lay.drive.kinematic_error[i] or KE_PROBE for i in range(2)]

    def put(th, i, ph):
        th[idx[i][0]], th[idx[i][1]] = amps[i] * math.cos(ph), amps[i] * math.sin(ph)

    def cost(th, i, ph):
        th = th.copy()
        put(th, i, ph)
        return _solved_link_cost(prob, th)

    phases = []
    grid = np.arange(START_PHASES) * (2.0 * math.pi / START_PHASES)
    for i in range(2):
        phases.append(min((cost(theta, i, ph), ph) for ph in grid)[1])
    for i in range(2):                  # the scan again with the other joint's phase in place
        put(best, 1 - i, phases[1 - i])
        phases[i] = min((cost(best, i, ph), ph) for ph in grid)[1]
    for _ in range(2):                  # each joint's phase refined with the other's in place
        for i in range(2):
            put(best, 1 - i, phases[1 - i])
            phases[i] = _golden(lambda ph: cost(best, i, ph), phases[i] - math.pi / START_PHASES,
                                phases[i] + math.pi / START_PHASES, START_REFINE)
    for i in range(2):
        put(best, i, phases[i])
    return best


def _golden(fn, a, b, n):
    """The minimiser of fn on [a, b] by n golden-section steps."""
    g = (math.sqrt(5.0) - 1.0) / 2.0
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = fn(c), fn(d)
    for _ in range(n):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = fn(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = fn(d)
    return c if fc < fd else d


def _solved_link_cost(prob, theta) -> float:
    """The link rows' residual relative to the link torque W, with the link side solved for
    theta's kinematic error: one evaluation, as the rows are linear in the link side there."""
    lay = prob.lay
    _, J = prob.evaluate(theta, "link")
    im = [lay.index(x) for x in MASSES]
    w = _link_weights(lay, J, theta)
    Lx = _excited(lay, J, w)
    A = (J[:, 0:2, Lx] * w[None, :, None]).reshape(-1, len(Lx))
    col = np.linalg.norm(A, axis=0)
    x = np.linalg.svd(A / col, full_matrices=False)[2][-1] / col
    masses = [j for j, k in enumerate(Lx) if k in im]
    W = np.linalg.norm(A[:, masses] @ x[masses])
    return float(np.linalg.norm(A @ x) ** 2 / W ** 2) if W > 0 else math.inf


def _stage_motor(prob, theta):
    """The motor rows, linear in the link-side scale alpha (theta_L -> alpha theta_L), I_a and
    the friction once the link rows have fixed theta_L's direction and the kinematic error:
    an ordinary weighted least-squares fit. Returns (theta, alpha)."""
    L, M, _ = _groups(prob.lay)
    theta = theta.copy()
    f, J = prob.evaluate(theta, "motor")
    target = prob.target
    cols = [J[:, :, L] @ theta[L]] + [J[:, :, k] for k in M]
    A = np.stack([c.ravel() for c in cols], axis=1)
    base = f - cols[0] - sum(J[:, :, k] * theta[k] for k in M)
    b = (target[:, 2:4] - base).ravel()
    sc = np.linalg.norm(A, axis=0)
    sc = np.where(sc > 0, sc, 1.0)
    x = _solve(A / sc, b) / sc
    theta[L] *= x[0]
    theta[M] = x[1:]
    return theta, float(x[0])


def _estimate(prob, theta, iterations, progress=None):
    theta, it = _stage_link(prob, theta, iterations, progress)
    ratios = theta.copy()
    theta, alpha = _stage_motor(prob, theta)
    return theta, ratios, alpha, it


def _jackknife(prob, theta, blocks):
    """Standard errors of (theta, the link rows' ratios, alpha) by the delete-one-block
    jackknife over `blocks` contiguous blocks of the fitted rows: it holds for the two-stage
    estimator and for residuals correlated over the filters' span, which the usual
    least-squares formula assumes away."""
    n = len(prob.t)
    edges = np.linspace(0, n, blocks + 1).astype(int)
    th_all, ra_all, al_all = [], [], []
    for b in range(blocks):
        keep = np.ones(n, dtype=bool)
        keep[edges[b]:edges[b + 1]] = False
        th, ra, al, _ = _estimate(prob.subset(keep), theta, JACKKNIFE_ITERATIONS)
        th_all.append(th)
        ra_all.append(ra)
        al_all.append(al)

    def se(x):
        x = np.asarray(x)
        return np.sqrt((blocks - 1) / blocks * np.sum((x - x.mean(0)) ** 2, axis=0))
    return se(th_all), se(ra_all), float(se(al_all))


def _correlation_time(r) -> float:
    """Integrated autocorrelation time (samples) of residual series r (N, G), the largest over
    the groups: 1 + 2 sum of the autocorrelations up to the first below 0.05."""
    out = 1.0
    for g in range(r.shape[1]):
        x = r[:, g] - r[:, g].mean()
        v = float(x @ x)
        if v <= 0:
            continue
        f = np.fft.rfft(x, 2 * len(x))
        ac = np.fft.irfft(f * np.conj(f))[:min(len(x), 2000)] / v
        below = np.flatnonzero(ac < 0.05)
        k = int(below[0]) if len(below) else len(ac)
        out = max(out, 1.0 + 2.0 * float(np.sum(ac[1:k])))
    return out


def _information_se(J, r, weights):
    """Standard errors from the information the motion carries: the weighted least-squares
    formula with the residuals' own scale, inflated by their correlation time. A motion that
    barely moves a parameter's column shows here even when the estimate is stably wrong."""
    A = (J * weights[None, :, None]).reshape(-1, J.shape[2])
    rw = (r * weights[None, :]).ravel()
    dof = max(1, len(rw) - J.shape[2])
    s2 = float(rw @ rw) / dof * _correlation_time(r)
    col = np.linalg.norm(A, axis=0)
    col = np.where(col > 0, col, 1.0)
    cov = np.linalg.pinv((A / col).T @ (A / col)) / np.outer(col, col)
    return np.sqrt(np.maximum(np.diag(cov), 0.0) * s2)


def _solve(A, b):
    """Least squares by the normal equations (A is column-scaled: they stay well conditioned
    for the condition numbers an identifiable design has), with a pseudo-inverse fallback."""
    M = A.T @ A
    try:
        L = np.linalg.cholesky(M)
        return np.linalg.solve(L.T, np.linalg.solve(L, A.T @ b))
    except np.linalg.LinAlgError:
        return np.linalg.pinv(M) @ (A.T @ b)


def _weights(r, target, f):
    """Inverse residual rms per row group, floored at 1e-9 of the group's signal (a noise-free
    fit would otherwise weigh one group without bound)."""
    rms = np.sqrt(np.mean(r ** 2, axis=0))
    sig = np.sqrt(np.mean(np.maximum(np.abs(target), np.abs(f)) ** 2, axis=0))
    return 1.0 / np.maximum(rms, np.maximum(1e-9 * sig, 1e-300))


def _why(fit: Fit, names) -> str:
    rel = fit.relative_se()
    parts = []
    for n in names:
        j = fit.names.index(n)
        r = fit.ratio_se[j] if np.isfinite(fit.ratio_se[j]) else rel[j]
        parts.append(f"{n}: relative standard error {r:.3g}" if np.isfinite(r) else
                     f"{n}: no information")
    return " (" + "; ".join(parts) + f"; smallest singular value ratio {fit.singular_ratio:.3g})"


def _unidentifiable(An, fit: Fit) -> list:
    """Names in the near-null directions of the column-scaled regressor, and the essential ones
    the data leave undetermined: a link-side one whose ratio (to the reference) has a relative
    standard error above SE_MAX, I_a likewise."""
    names = fit.names
    _, sv, vt = np.linalg.svd(An, full_matrices=False)
    out = set()
    for k in range(len(sv)):
        if sv[k] < RANK_TOL * sv[0]:
            out.update(names[j] for j in np.flatnonzero(np.abs(vt[k]) > 0.3))
    out.update(fit.unexcited)
    rel = fit.relative_se()
    for j, n in enumerate(names):
        r = fit.ratio_se[j] if np.isfinite(fit.ratio_se[j]) else rel[j]
        if n in ESSENTIAL and n != fit.reference and not r <= SE_MAX:
            out.add(n)
    return [n for n in names if n in out]


def _hyst_states(lay: Layout, s: Signals, theta, bounds):
    """zeta per joint along each recording's deflections (restarted at each recording)."""
    if not any(lay.hysteresis):
        return (None, None)
    es = _deflections(lay, s, theta)
    out = []
    for i in range(2):
        if not lay.hysteresis[i]:
            out.append(None)
            continue
        z = np.empty(len(s))
        for a, b in zip(bounds[:-1], bounds[1:]):
            z[a:b] = dahl_state(es[i][a:b], lay.drive.hysteresis[i],
                                lay.drive.hysteresis_stiffness)
        out.append(z)
    return tuple(out)


def regressor_condition(p: RobotParams, drive: DriveParams, s: Signals) -> float:
    """Condition number of the column-scaled regressor at the nominal model along signals s
    (row groups weighted by the inverse rms of their prediction): what an excitation design
    minimises."""
    lay = layout(p, drive, any(a > 0 for a in drive.kinematic_error))
    ch = chain(p, s)
    Y = link_regressor(ch)
    hyst = _hyst_states(lay, s, lay.nominal, np.array([0, len(s)]))
    f, J = _model(lay, s, Y, lay.nominal, hyst)
    g = np.sqrt(np.mean(f ** 2, axis=0))
    A = (J / np.where(g > 0, g, 1.0)[None, :, None]).reshape(-1, len(lay.names))
    col = np.linalg.norm(A, axis=0)
    sv = np.linalg.svd(A / np.where(col > 0, col, 1.0), compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf


def fixed_parameters(drive: DriveParams) -> list:
    """What the fit keeps from the description (enters nonlinearly or is not separable)."""
    out = ["drive.curve_torques and curve_smoothing (the curve's breakpoints and bands)",
           "drive.stribeck_velocity, drive.friction_smoothing (the friction law's shape)",
           "c_motor (the same regressor as drive.viscous), c_link"]
    if any(x > 0 for x in drive.lost_motion):
        out.append("drive.lost_motion (the soft zone's width; its stiffness is fitted)")
    if any(x > 0 for x in drive.hysteresis):
        out.append("drive.hysteresis_stiffness (the Dahl loop's shape; its level is fitted)")
    return out


def identified_model(fit: Fit) -> tuple:
    """(RobotParams, DriveParams) of the estimates: the link masses m_i, inertias I_i (r_i and
    the geometry kept) that reproduce the point masses, I_a, and the drives."""
    lay = fit.layout
    p, dr = lay.p, lay.drive
    m_new = dict(zip(MASSES, (fit.value(x) for x in MASSES)))
    rp = robot_with_point_masses(p, m_new).replace(I_a=fit.value("I_a"))
    kw = {}
    scale, shapes, soft = [], [], []
    for i in range(2):
        j = i + 1
        top = fit.value(f"stiffness_{j}")
        scale.append(top / p.k)
        seg = sorted(n for n in fit.names if n.startswith(f"stiffness_{j}_segment_"))
        vals = [fit.value(n) for n in seg] + [top]
        if dr.lost_motion[i] > 0 and len(vals) >= 2:
            soft.append(vals[0] / vals[1])
            vals = vals[1:]
        shapes.append(np.array(vals) / top)
    kw["stiffness_scale"] = tuple(scale)
    if dr.stiffness_curve == "catalog":
        shape = np.mean(shapes, axis=0)
        k3 = dr.curve_stiffness[2]
        if len(shape) == 3 and 0 < shape[0] <= shape[1] <= 1.0:
            kw["curve_stiffness"] = (shape[0] * k3, shape[1] * k3, k3)
    if soft and 0 < np.mean(soft) <= 1.0:
        kw["lost_motion_stiffness"] = float(np.mean(soft))
    hyst = list(dr.hysteresis)
    for i in range(2):
        n = f"hysteresis_torque_{i + 1}"
        if n in fit.names:
            k0, b, dk, w = dr.replace(stiffness_scale=tuple(scale)).curve(p.k, i)
            k_first = k0 + (dk[0] if dr.lost_motion[i] > 0 else 0.0)
            hyst[i] = max(0.0, 2.0 * fit.value(n) / k_first)
    kw["hysteresis"] = tuple(hyst)
    fc = tuple(max(0.0, fit.value(f"coulomb_{i + 1}")) for i in range(2))
    fs = tuple(fit.value(f"stribeck_{i + 1}") for i in range(2))
    kw["coulomb"] = fc
    kw["stribeck"] = tuple(x if x > c else 0.0 for x, c in zip(fs, fc))
    kw["viscous"] = tuple(max(0.0, fit.value(f"viscous_{i + 1}")) for i in range(2))
    if "kinematic_error_cos_1" in fit.names:
        amp, ph = [], []
        for i in range(2):
            a = fit.value(f"kinematic_error_cos_{i + 1}")
            b = fit.value(f"kinematic_error_sin_{i + 1}")
            amp.append(math.hypot(a, b))
            ph.append(math.atan2(b, a))
        kw["kinematic_error"] = tuple(amp)
        kw["kinematic_error_phase"] = tuple(ph)
        kw["kinematic_error_known"] = True
    return rp, dr.replace(**kw)


def robot_with_point_masses(p: RobotParams, m: dict) -> RobotParams:
    """Link masses and inertias (r_i and lengths kept) whose point masses are m. The five point
    masses fix five combinations of the eight m_i, I_i, so the written file takes the smallest
    change from the description that meets them: least squares on the point masses (relative)
    with a 1e-6 weight on the log-changes of m_i, I_i; an error when no valid split meets them
    to 1e-9."""
    from scipy.optimize import least_squares

    def masses_of(x):
        m1, m2, m3, m4, i1, i2, i3, i4 = x
        try:
            q = p.replace(m1=m1, m2=m2, m3=m3, m4=m4, I1=i1, I2=i2, I3=i3, I4=i4)
        except ValueError:
            return None
        pm = q.masses
        return np.array([pm.m_B1, pm.m_C1, pm.m_C2, pm.m_C3, pm.m_D2])

    want = np.array([m[x] for x in MASSES])
    x0 = np.array([p.m1, p.m2, p.m3, p.m4, p.I1, p.I2, p.I3, p.I4])

    def res(z):
        x = x0 * np.exp(z)
        got = masses_of(x)
        if got is None:
            return np.full(5 + 8, 1e3)
        return np.concatenate([(got - want) / want, 1e-6 * z])

    sol = least_squares(res, np.zeros(8), xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000)
    x = x0 * np.exp(sol.x)
    out = p.replace(m1=x[0], m2=x[1], m3=x[2], m4=x[3], I1=x[4], I2=x[5], I3=x[6], I4=x[7])
    got = np.array([getattr(out.masses, n) for n in MASSES])
    if np.max(np.abs(got - want) / np.abs(want)) > 1e-9:
        raise IdentificationError(
            "no link masses and inertias (with the description's r_i and lengths) give the "
            "identified point masses " + ", ".join(f"{n} = {v:.6g} kg" for n, v in m.items()))
    return out
