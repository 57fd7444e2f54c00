"""Identification of the flexible-joint 5R from measured motion: which parameters, how, how well.

The model and its unknowns are identify_model's: everything is linear in the unknowns but the
kinematic error (a, b), which enters through the deflection and its slope: its phase is searched
first (_kinematic_error_start). The fitted rows are identify_rows': every term low-passed at the
signals' band after it is formed. The link rows are weighted by their link torque, the row
groups of the final residuals and standard errors by the inverse of their residual rms.

The Dahl states come from the measured deflections, extrapolated to no noise where the link
readings are noisy (identify_model.hysteresis_state: the encoder's noise adds reversals).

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
The estimates become a robot and drive description through identified_model.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .harmonic_drive import DriveParams
from .identified_model import (fixed_parameters, identified_model,  # noqa: F401
                               robot_with_point_masses)
from .identify_model import MASSES, Layout, layout, regressor_condition  # noqa: F401
from .identify_rows import problem
from .motion_signals import (BAND, IdentificationError, Signals, friction_shapes,  # noqa: F401
                             predicted_signals, signals_from_samples)
from .params import RobotParams
from .regressor import Chain, chain, dahl_state, link_regressor, take_chain  # noqa: F401

ESSENTIAL = MASSES + ("I_a", "stiffness_1", "stiffness_2")
RANK_TOL = 1e-9
SE_MAX = 0.5                 # relative standard error above which an essential one is not found
KE_PROBE = math.radians(1.0 / 60.0)   # rad: the kinematic error's trial amplitude
START_PHASES = 16
START_REFINE = 8             # golden-section steps per joint and pass
JACKKNIFE_ITERATIONS = 2     # each replicate starts from the whole fit's estimate (a third moved
#                              the standard errors by < 0.8 %, measured on 6 study plants)
EXCITED_TOL = 1e-2           # a link-side column below this of the largest: not reached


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
    prob = problem(lay, parts)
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


def _stage_link(prob, theta, iterations, progress=None, start=None):
    """The link rows, W + s = 0, are homogeneous in the link-side parameters theta_L: they fix
    its direction (the ratios of masses, stiffnesses and hysteresis levels), never its scale.
    For a given kinematic error they are linear in theta_L, so theta_L is their direction of
    least residual: the last right singular vector of the column-scaled link rows, over the
    parameters the motion reaches (_excited; the others follow the description at the same
    scale), fitted in scale to the description's values D, each weighted by how strongly its
    column is seen. Gauss-Newton steps on the kinematic error go between. No entry is held:
    holding one (the former way) lets the others shrink towards 0 when its column is weak
    (measured: m_D2 held, every other link-side value at 1.4 % of the truth). start: the
    link rows at theta (evaluate_all_rows), when already evaluated."""
    lay = prob.lay
    L, _, K = _groups(lay)
    D = np.maximum(np.abs(lay.nominal[L]), 1e-12)
    theta = theta.copy()
    cost = math.inf
    it = 0
    w = None
    for it in range(1, iterations + 1):
        f, J = (prob.evaluate(theta, "link") if it > 1 or start is None else
                prob.masked(start))
        if w is None or it == 4:      # weights from the start, then from a settled fit
            w = _link_weights(lay, J, theta)
            cost = math.inf
        Lx, A = _excited_rows(lay, J, w)
        Dx = D[np.isin(L, Lx)]
        col = np.linalg.norm(A, axis=0)
        v, least = _least_direction(A / col)
        x = v / col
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
        new = least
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
    W = np.tensordot(J[:, 0:2, im], theta[im], axes=(2, 0))
    return 1.0 / np.maximum(np.sqrt(np.mean(W ** 2, axis=0)), 1e-300)


def _excited(lay, J, w) -> list:
    """The link-side parameters the motion reaches: whose column in the (weighted) link rows,
    times the description's value, is at least EXCITED_TOL of the largest. A curve segment the
    deflection never enters has a zero column, an exact null direction of the homogeneous
    rows besides the truth's (measured: the top segment, above 12 N m, on plants whose motion
    stays below it): it cannot be identified and must not take part."""
    return _excited_rows(lay, J, w)[0]


def _excited_rows(lay, J, w):
    """(_excited's indices, the weighted link rows of their columns (2 n, len))."""
    L, _, _ = _groups(lay)
    D = np.maximum(np.abs(lay.nominal[L]), 1e-12)
    A = (J[:, 0:2, L] * w[None, :, None]).reshape(-1, len(L))
    on = _reached(np.linalg.norm(A, axis=0) * D)
    return [k for k, x in zip(L, on) if x], A[:, on]


def _reached(c):
    """Which columns of strengths c (column norm times the description's value) are at least
    EXCITED_TOL of the strongest (and not 0)."""
    return (c > 0) & (c >= EXCITED_TOL * c.max())


def _kinematic_error_start(prob, theta):
    """A start for the kinematic error inside the truth's basin, which is narrow: about
    +-pi/8 in phase (the deflection it shifts is a quarter of the whole here, and it moves
    where the deflection meets the lost motion's soft zone). From a = b = 0 Gauss-Newton
    landed in another minimum; a linear fit with one stiffness per joint gets the phase within
    0.3 rad only. So both joints' phases are scanned together, every pair of START_PHASES
    values each at the description's amplitude (KE_PROBE where it has none), each pair scored
    by the link rows' residual with the link side solved for it (_pair_costs); then each
    joint's phase is refined within a grid step (golden section) with the other's in place,
    twice (measured: a scan alone picked phases 0.15-0.22 rad off on 2 plants of 20, outside
    the basin). Scanned one joint at a time, with the other's error left out and then in
    place (the former way), one joint's basin could vanish: on the study's plants 453 and 977
    joint 1 picked 1.3-1.5 rad off, and on another excitation (condition 36.8) 77 of 1000
    plants were refused, the two looked at with a phase 2.2 and 2.7 rad off; the pairs scan
    identifies them."""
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

    grid = np.arange(START_PHASES) * (2.0 * math.pi / START_PHASES)
    blocks = []
    for i in range(2):
        th = theta.copy()
        blocks.append([])
        for ph in grid:
            put(th, i, ph)
            blocks[i].append(th.copy())
    costs = _pair_costs(prob, theta, blocks)
    k1, k2 = np.unravel_index(int(np.argmin(costs)), costs.shape)
    phases = [float(grid[k1]), float(grid[k2])]
    for _ in range(2):                  # each joint's phase refined with the other's in place
        for i in range(2):
            put(best, 1 - i, phases[1 - i])
            phases[i] = _golden(lambda ph: cost(best, i, ph), phases[i] - math.pi / START_PHASES,
                                phases[i] + math.pi / START_PHASES, START_REFINE)
    for i in range(2):
        put(best, i, phases[i])
    return best


def _least_direction(A):
    """(v, s^2): the right singular vector of A's least singular value s, from the Gram
    matrix's eigenvectors (A is column-scaled, so its condition stays far from where squaring
    it costs digits that matter; 3x cheaper than the SVD of the tall A)."""
    lam, vec = np.linalg.eigh(A.T @ A)
    return vec[:, 0], max(float(lam[0]), 0.0)


def _pair_costs(prob, theta, blocks):
    """_solved_link_cost of every pair (j, k) of joint 1's kinematic error of blocks[0][j] and
    joint 2's of blocks[1][k] (theta vectors that differ from theta there), from the Gram
    matrix of the weighted link rows: the masses' block is shared, and each joint's spring
    block enters only its own row, so each joint's error is evaluated once per candidate and a
    pair costs one small eigenproblem."""
    lay = prob.lay
    L, _, _ = _groups(lay)
    im = [lay.index(x) for x in MASSES]
    J = prob.link_side_rows(theta)
    w = _link_weights(lay, J, theta)
    M = [J[:, r, im] * w[r] for r in range(2)]
    MM = M[0].T @ M[0] + M[1].T @ M[1]
    side = []
    for i in range(2):
        side.append([])
        for th in blocks[i]:
            Ji = prob.link_side_rows(th)
            idx = [k for k in L if k not in im and np.any(Ji[:, i, k])]
            S = Ji[:, i, idx] * w[i]
            side[i].append((idx, M[i].T @ S, S.T @ S))
    D = np.maximum(np.abs(lay.nominal), 1e-12)
    nm = len(im)
    out = np.full((len(blocks[0]), len(blocks[1])), math.inf)
    for j, (i1, C1, S1) in enumerate(side[0]):
        for k, (i2, C2, S2) in enumerate(side[1]):
            a, b = nm + len(i1), nm + len(i1) + len(i2)
            G = np.zeros((b, b))
            G[:nm, :nm] = MM
            G[:nm, nm:a], G[nm:a, :nm] = C1, C1.T
            G[:nm, a:], G[a:, :nm] = C2, C2.T
            G[nm:a, nm:a] = S1
            G[a:, a:] = S2
            norm = np.sqrt(np.diag(G))
            on = _reached(norm * D[im + i1 + i2])
            G, norm = G[np.ix_(on, on)], norm[on]
            lam, vec = np.linalg.eigh(G / np.outer(norm, norm))
            x = vec[:, 0] / norm
            m = int(np.count_nonzero(on[:nm]))
            W = float(x[:m] @ G[:m, :m] @ x[:m])
            out[j, k] = max(float(lam[0]), 0.0) / W if W > 0 else math.inf
    return out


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
    J = prob.link_side_rows(theta)
    im = [lay.index(x) for x in MASSES]
    w = _link_weights(lay, J, theta)
    Lx, A = _excited_rows(lay, J, w)
    col = np.linalg.norm(A, axis=0)
    x = _least_direction(A / col)[0] / col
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


def _estimate(prob, theta, iterations, progress=None, start=None):
    theta, it = _stage_link(prob, theta, iterations, progress, start)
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
    start = prob.evaluate_all_rows(theta, "link")      # every replicate starts there
    th_all, ra_all, al_all = [], [], []
    for b in range(blocks):
        keep = np.ones(n, dtype=bool)
        keep[edges[b]:edges[b + 1]] = False
        th, ra, al, _ = _estimate(prob.subset(keep), theta, JACKKNIFE_ITERATIONS, start=start)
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
