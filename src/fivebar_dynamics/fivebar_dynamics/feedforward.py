"""Flexible-joint (and rigid) feedforward: motor angles q_a and torques tau, eqs. (24)-(25).

Given jets of C, the inverse kinematics gives the jets of q_d, the point-mass model the link
torque W = W_b* + J^T W_p (dynamics), and then
  flexible:  q_a = -(n/k) W - n q_d                         (24a)
             tau = I_a qdd_a - W / n                         (25)
  rigid:     q_a = -n q_d,  tau = -n I_a qdd_d - W / n       (k -> inf)
All time derivatives are exact (truncated Taylor arithmetic, module jet). With position jets
of order K, q_d has K derivatives, q_a K - 2 (flexible) and tau K - 4 (flexible) or K - 2.

Crossing a type 2 singularity. W contains nu = N / (R x S) where R x S has a simple zero at
t_s. Where the crossing condition holds, N vanishes there too and nu is analytic. Within the
window |kappa_2| < kappa_window around such a crossing nu is not formed by division at t:
its Taylor series is computed once at t_s, to order SERIES_ORDER, as the limit of the
removable 0/0 (shifted series division of the exact jets at t_s), and re-expanded at each t
of the window (h = t - t_s). Outside the window plain division loses at most about
eps / kappa_window^3 relative in the second derivative. Where the condition does not hold the
values grow without bound as they must: nothing is clamped; those instants are flagged
`unbounded`. Whether it holds is decided for the model p at hand, not taken from the plan: a
plan solved for one model meets the condition for that model only (condition_holds).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from . import drive_history as dh
from . import harmonic_drive as hd
from . import jet
from .harmonic_drive import DriveParams
from .dynamics import bar_ratios, bar_ratios_limit, link_torque, wrench_jets
from .kinematics import leg_jets
from .params import RobotParams
from .trajectory import CONDITION_TOL, condition_residual

KAPPA_WINDOW = 0.02
SERIES_ORDER = 24


@dataclass
class Feedforward:
    """Per instant (last axis): derivatives are stacked on the first axis.

    q: (K+1, 2, N) link angles q_d and derivatives; qa: motor angles and derivatives;
    tau: motor torques (N m) and derivatives; W: link torque W_b* + J^T W_p (N m);
    kappa2: type 2 measure; unbounded: near a crossing whose condition does not hold.
    """

    t: np.ndarray
    q: np.ndarray
    qa: np.ndarray
    tau: np.ndarray
    W: np.ndarray
    kappa2: np.ndarray
    unbounded: np.ndarray
    rigid: bool


def _stack(jets):
    """Pair of jets -> array (orders, 2, N) of derivatives."""
    d0, d1 = jet.to_derivatives(jets[0]), jet.to_derivatives(jets[1])
    return np.array([np.broadcast_arrays(a, b) for a, b in zip(d0, d1)], dtype=float)


def condition_holds(p: RobotParams, traj, cr) -> bool:
    """Whether crossing cr of traj meets t_s . W_p = 0 for model p (relative CONDITION_TOL).
    The plan's own flag is for the model it was solved with; with any other masses the 0/0 at
    t_s is not removable (measured: a plant 10 % off the plan's masses, the series would have
    returned 1.5 N m where plain division gives 4.4 N m at kappa_2 = 0.029 and grows)."""
    if not cr.condition_met:
        return False
    return abs(condition_residual(p, traj, cr.t_s)[1]) < CONDITION_TOL


class CrossingSeries:
    """Taylor series of nu = N / (R x S) at a crossing instant where the condition holds."""

    def __init__(self, p: RobotParams, traj, t_s: float, order: int = SERIES_ORDER):
        c = traj.c_jet(float(t_s), order + 3)
        w = wrench_jets(p, leg_jets(p, c))
        self.t_s = float(t_s)
        self.kappa2 = w.Dn[0] / (p.L2 * p.L3)
        self.nu = bar_ratios_limit(w)

    def at(self, h, order):
        return tuple(jet.shift(nu, h, order + 1) for nu in self.nu)


def torques_from_link(p: RobotParams, q, W, rigid: bool, drive: DriveParams | None = None,
                      correction=None):
    """q_a and tau jets from the q_d jets and the link torque jets W (pairs of jets).

    With a drive model (harmonic_drive) the spring is its torque-deflection curve T and the motor
    has its friction tau_f: q_a = -n (q_d + T^-1(W)), tau = I_a qdd_a - W/n + tau_f(qd_a), exact
    through the jets; what `drive` does not know (model_part) is left to feedback, and so are the
    lost motion and the hysteresis unless `correction` gives, per joint, the derivatives of what
    they add to T^-1(W) along the plan (drive_history.HysteresisCorrection), or None."""
    if rigid:
        qa = (jet.scale(q[0], -p.n), jet.scale(q[1], -p.n))
        qdd = jet.vderiv(jet.vderiv(q))
        tau = tuple(jet.add(jet.scale(qdd[i], -p.n * p.I_a), jet.scale(W[i], -1.0 / p.n))
                    for i in range(2))
    elif drive is None or drive.linear:
        qa = tuple(jet.sub(jet.scale(W[i], -p.n / p.k), jet.scale(q[i], p.n)) for i in range(2))
        qadd = jet.vderiv(jet.vderiv(qa))
        tau = tuple(jet.sub(jet.scale(qadd[i], p.I_a), jet.scale(W[i],
                                                                 1.0 / p.n)) for i in range(2))
    else:
        drive = drive.invertible_part()
        hd.check_kinematic_error(drive, p.n)
        qa, tau = [], []
        for i in range(2):
            delta = jet.compose(hd.inverse_derivatives(drive.curve(p.k, i), W[i][0]), W[i])
            if correction is not None and correction[i] is not None:
                delta = jet.add(delta, jet.from_derivatives(correction[i][:len(delta)]))
            qa_i = jet.scale(jet.add(q[i], delta), -p.n)
            reaction = jet.scale(W[i], 1.0 / p.n)
            A = drive.kinematic_error[i]
            if A > 0:
                qa_i, de = _with_kinematic_error(qa_i, A, drive.kinematic_error_phase[i], p.n)
                reaction = jet.mul(W[i], de)
            qad = jet.deriv(qa_i)
            qadd = jet.deriv(qad)
            order = max(0, len(qadd) - 1)
            fric = jet.compose(hd.friction_derivatives(drive, i, qad[0], min(order, 3)), qad)
            tau_i = jet.add(jet.sub(jet.scale(qadd, p.I_a), reaction), fric)
            qa.append(qa_i)
            tau.append(tau_i)
        qa, tau = tuple(qa), tuple(tau)
    return qa, tau


KE_NEWTON_STEPS = 50         # at most (4 at 2 n A = 0.03, 1 arcmin and n = 50)


def _with_kinematic_error(base, A, phase, n):
    """(q_a, de/dq_a) jets with a kinematic error eps = A sin(2 q_a + phase): the deflection
    e = q_d + q_a/n - eps must stay the curve's, so q_a = base + n eps(q_a) with base the
    motor angle without it. Its value by Newton's method (2 n A < 1: check_kinematic_error),
    until no entry moves by more than 1e-15 of its size; then each derivative in turn, exactly:
    the k-th derivative of sin(2 q_a + phase) is 2 cos(...) q_a^(k) plus terms of the lower
    ones (Faa di Bruno), so q_a^(k) = (base^(k) + n A R_k) / (1 - 2 n A cos(...)), R_k that
    derivative with q_a^(k) set to 0. The motor then meets the spring through
    de = 1/n - 2 A cos(...)."""
    b0 = np.asarray(base[0], dtype=float)
    q = b0
    for _ in range(KE_NEWTON_STEPS):
        arg = 2.0 * q + phase
        step = (q - b0 - n * A * np.sin(arg)) / (1.0 - 2.0 * n * A * np.cos(arg))
        q = q - step
        if np.all(np.abs(step) <= 1e-15 * np.maximum(1.0, np.abs(q))):
            break
    arg = 2.0 * q + phase
    sd = _sin_derivatives(arg, len(base) + 1)      # of sin at arg; sd[1:] are cos's
    denom = 1.0 - 2.0 * n * A * sd[1]
    qa = [q] + [0.0 * q for _ in base[1:]]
    for k in range(1, len(base)):
        r = jet.compose(sd[:k + 1], jet.scale(qa[:k + 1], 2.0))[k]
        qa[k] = (base[k] + n * A * r) / denom
    cos = jet.compose(sd[1:], jet.scale(qa, 2.0))
    de = jet.sub(jet.const(1.0 / n + 0.0 * arg, len(qa) - 1), jet.scale(cos, 2.0 * A))
    return qa, de


def _sin_derivatives(x, count):
    """[sin x, sin' x, ...] (count of them)."""
    s, c = np.sin(x), np.cos(x)
    return [(s, c, -s, -c)[j % 4] for j in range(count)]


class FeedforwardJets(NamedTuple):
    """The feedforward at one jet of C (each a pair of jets, one per leg, unless said).

    Attributes
    ----------
    q : link angles q_1, q_2 (rad) and their derivatives
    qa : motor angles q_a (rad), eq. (24a)
    tau : motor torques (N m), eq. (25)
    W : link torques (N m)
    kappa2 : the normalised type 2 measure (R x S) / (L2 L3), value only
    wrench : the wrench jets (dynamics.wrench_jets) it was computed from
    """
    q: tuple
    qa: tuple
    tau: tuple
    W: tuple
    kappa2: object
    wrench: object


def feedforward_jets(p: RobotParams, c, rigid: bool | None = None, nu_fn=None,
                     drive: DriveParams | None = None) -> FeedforwardJets:
    """Core for one jet of C (floats or arrays): the feedforward's jets (FeedforwardJets).

    nu_fn(w) may supply the bar ratios (the crossing limit); by default plain division.
    """
    rigid = p.rigid if rigid is None else rigid
    lj = leg_jets(p, c)
    w = wrench_jets(p, lj)
    nu = nu_fn(w) if nu_fn is not None else None
    if nu is None:
        if isinstance(w.Dn[0], np.ndarray):
            with np.errstate(divide="ignore", invalid="ignore"):
                nu = bar_ratios(w)
        else:
            nu = bar_ratios(w)
    W = link_torque(w, nu)
    q = (lj.q1, lj.q2)
    qa, tau = torques_from_link(p, q, W, rigid, drive)
    return FeedforwardJets(q, qa, tau, W, w.Dn[0] / (p.L2 * p.L3), w)


def feedforward(p: RobotParams, traj, t, order: int = 4, rigid: bool | None = None,
                kappa_window: float = KAPPA_WINDOW,
                drive: DriveParams | None = None, history=None) -> Feedforward:
    """Feedforward along a trajectory (anything with c_jet(t, order) and crossings) at times t
    (plan time: held at rest outside [0, T] by the caller).

    rigid defaults to the trajectory's model when it has one, else to k = inf in p; drive: the
    harmonic drives the feedforward knows (None: the paper's linear springs); where it knows
    the lost motion and hysteresis (hysteresis_known) the deflection follows them along the
    plan (history: plan_history, computed here unless given).
    """
    if rigid is None:
        rigid = getattr(traj, "rigid", p.rigid)
    if not rigid and p.rigid:
        raise ValueError("a flexible feedforward needs a finite joint stiffness k")
    t = np.atleast_1d(np.asarray(t, dtype=float))
    c = traj.c_jet(t, order)
    lj = leg_jets(p, c)
    w = wrench_jets(p, lj)
    kappa2 = w.Dn[0] / (p.L2 * p.L3)
    with np.errstate(divide="ignore", invalid="ignore"):
        nu = [list(v) for v in bar_ratios(w)]
    unbounded = np.zeros(t.shape, dtype=bool)
    for cr in getattr(traj, "crossings", ()):
        near = (np.abs(kappa2) < kappa_window) & (np.abs(t - cr.t_s) < 0.25 * traj.T)
        if not np.any(near):
            continue
        if not condition_holds(p, traj, cr):
            unbounded |= near
            continue
        series = CrossingSeries(p, traj, cr.t_s).at(t[near] - cr.t_s, len(nu[0]) - 1)
        for i in range(2):
            for j in range(len(nu[i])):
                nu[i][j] = np.where(near, 0.0, nu[i][j])
                nu[i][j][near] = series[i][j]
    W = link_torque(w, (nu[0], nu[1]))
    q = (lj.q1, lj.q2)
    corr = None
    if not rigid and has_history(drive):
        history = history if history is not None else plan_history(p, traj, drive)
        corr = history.jets(t, len(W[0]) - 1)
    qa, tau = torques_from_link(p, q, W, rigid, drive, corr)
    return Feedforward(t=t, q=_stack(q), qa=_stack(qa), tau=_stack(tau), W=_stack(W),
                       kappa2=kappa2, unbounded=unbounded, rigid=rigid)


def has_history(drive: DriveParams | None) -> bool:
    """Whether the feedforward of `drive` follows a lost motion or hysteresis along the plan."""
    if drive is None:
        return False
    dm = drive.model_part()
    return any(x > 0 for x in dm.lost_motion + dm.hysteresis)


def plan_history(p: RobotParams, traj, drive: DriveParams, z0=(0.0, 0.0)):
    """The drive_history.HysteresisCorrection of the drive's known part along the plan, from the
    hysteresis torques z0 (N m) at rest at its start."""
    def W_of_t(t):
        W = feedforward(p, traj, t, order=3, rigid=False).W
        return W[0], W[1]
    return dh.HysteresisCorrection(p, traj, drive, W_of_t, z0)


GL3 = ((0.5 - 15 ** 0.5 / 10, 5 / 18), (0.5, 8 / 18), (0.5 + 15 ** 0.5 / 10, 5 / 18))


def torque_along(p: RobotParams, traj, t, rigid: bool | None = None,
                 drive: DriveParams | None = None, history=None):
    """Feedforward torques (N, 2) at times t, held at rest outside the trajectory's [0, T]."""
    return feedforward(p, traj, traj.plan_time(t), rigid=rigid, drive=drive,
                       history=history).tau[0].T


def period_commands(torque_of_t, t_k, period: float, hold: str):
    """The torque a drive should apply over each control period [t_k, t_k + period].

    zoh: the period's mean torque (3-point Gauss-Legendre), so holding it adds no delay;
    foh: the torque at the period's end (the drive ramps to it from the previous command).
    """
    t_k = np.asarray(t_k, dtype=float)
    if hold == "foh":
        return torque_of_t(t_k + period)
    acc = 0.0
    for node, w in GL3:
        acc = acc + w * torque_of_t(t_k + node * period)
    return acc


@dataclass(frozen=True)
class CommandTable:
    """What the dynamics node sends per period k = 0..n (rows; later periods use row n, at rest
    at the goal), each column per motor or joint (1, 2).

    Attributes
    ----------
    cmd : (n+1, 2) the period's torque command (N m, per the hold)
    qa, qad : (n+1, 2) motor reference q_a (rad) and its rate (rad/s) at t_k
    q, qd : (n+1, 2) link reference q_d (rad) and its rate (rad/s) at t_k
    tau, W : (n+1, 2) feedforward motor torque and link torque at t_k (N m)
    kappa2 : (n+1,) the normalised type 2 measure at t_k
    C : (n+1, 2) the end effector on the plan at t_k (m)
    n : the plan's periods, T / period
    unbounded : (n+1,) instants near a crossing whose condition is not met
    cmd_before : (2,) the command of every period before the plan (at rest at the start; row 0
        is the plan's first period, already moving)
    z_end : (2,) the hysteresis torques (N m) at rest at the goal, as the feedforward follows
        them (0 where it does not): the next plan's z0
    """
    cmd: np.ndarray
    qa: np.ndarray
    qad: np.ndarray
    tau: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    W: np.ndarray
    kappa2: np.ndarray
    C: np.ndarray
    n: int
    unbounded: np.ndarray
    cmd_before: np.ndarray
    z_end: tuple = (0.0, 0.0)


def command_table(p: RobotParams, traj, period: float, hold: str, rigid=None,
                  drive: DriveParams | None = None, z0=(0.0, 0.0)) -> CommandTable:
    """The CommandTable of a trajectory at the control period (s) and hold ('zoh', 'foh');
    z0: the drives' hysteresis torques (N m) at rest at its start, where the feedforward
    follows the hysteresis (the previous table's z_end; 0: homed, unloaded)."""
    n = int(round(traj.T / period))
    tk = np.arange(n + 1) * period
    flexible = not (getattr(traj, "rigid", p.rigid) if rigid is None else rigid)
    hist = plan_history(p, traj, drive, z0) if flexible and has_history(drive) else None

    def torque(t):
        return torque_along(p, traj, t, rigid, drive, hist)
    cmd = period_commands(torque, tk, period, hold)
    before = period_commands(torque, np.array([-period]), period, hold)[0]
    ff = feedforward(p, traj, np.minimum(tk, traj.T), rigid=rigid, drive=drive, history=hist)
    c = traj.c_jet(np.minimum(tk, traj.T), 0)
    return CommandTable(cmd=cmd, cmd_before=before, qa=ff.qa[0].T.copy(), qad=ff.qa[1].T.copy(),
                        tau=ff.tau[0].T.copy(), q=ff.q[0].T.copy(), qd=ff.q[1].T.copy(),
                        W=ff.W[0].T.copy(), kappa2=ff.kappa2,
                        C=np.column_stack([c[0][0], c[1][0]]), n=n, unbounded=ff.unbounded,
                        z_end=tuple(hist.z_end) if hist is not None else (0.0, 0.0))


class FeedforwardEvaluator:
    """Single-instant feedforward along one trajectory, with the crossing series cached.

    __call__(t) -> (q_a (2,), qdot_a (2,), tau (2,)) as tuples of floats.
    """

    def __init__(self, p: RobotParams, traj, rigid: bool | None = None,
                 kappa_window: float = KAPPA_WINDOW, drive: DriveParams | None = None):
        self.p = p
        self.drive = drive
        self.traj = traj
        self.rigid = getattr(traj, "rigid", p.rigid) if rigid is None else rigid
        self.kappa_window = kappa_window
        self.series = [CrossingSeries(p, traj, cr.t_s) for cr in getattr(traj, "crossings", ())
                       if condition_holds(p, traj, cr)]
        self.order = 4 if not self.rigid else 2

    def jets(self, t: float):
        t = float(t)
        c = self.traj.c_jet(t, self.order)
        dn_max = self.kappa_window * self.p.L2 * self.p.L3
        quarter = 0.25 * self.traj.T

        def nu_fn(w):
            if abs(w.Dn[0]) < dn_max:
                for s in self.series:
                    if abs(t - s.t_s) < quarter:
                        return s.at(t - s.t_s, self.order - 2)
            return None

        return feedforward_jets(self.p, c, self.rigid, nu_fn, self.drive)

    def __call__(self, t: float):
        q, qa, tau, W, kappa2, _ = self.jets(t)
        return ((qa[0][0], qa[1][0]), (qa[0][1], qa[1][1]), (tau[0][0], tau[1][0]))
