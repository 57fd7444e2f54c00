"""Measured motion for identification: per sample the link and motor angles with their first
two derivatives, the motor torques and C, from sampled encoders and efforts (one zero-phase
filter on both sides of the equations) or from the model itself. No rclpy."""
from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

from .harmonic_drive import DriveParams
from .kinematics import base_points
from .params import RobotParams
from .regressor import cross

BAND = 8.0                  # Hz: the equations' own low-pass (see Signals.band)
RATE_OVER_CUTOFF = 8.0      # the signals are kept at no less than this times the cutoff
NOISE_DRAWS = 8             # synthetic draws of the link encoders' noise (Signals.link_noise)
NOISE_FLOOR = 1e-8          # rad: a link reading's noise below this is taken as exact
NOISE_SEED = 20100301       # the draws are seeded: a fit is reproducible


class IdentificationError(ValueError):
    """The data cannot determine the parameters named in the message (fit: what was found)."""

    def __init__(self, message, fit=None):
        super().__init__(message)
        self.fit = fit


@dataclass
class Signals:
    """Measured motion, one row per sample (SI units; last axis: joints 1, 2).

    q_d, qd_d, qdd_d: link angles and derivatives (rad, rad/s, rad/s^2); q_a, qd_a, qdd_a: motor
    angles and derivatives; tau: motor torques (N m); c: C (m), for the chain's vectors."""

    t: np.ndarray
    q_d: np.ndarray
    qd_d: np.ndarray
    qdd_d: np.ndarray
    q_a: np.ndarray
    qd_a: np.ndarray
    qdd_a: np.ndarray
    tau: np.ndarray
    c: np.ndarray
    friction: np.ndarray | None = None   # (N, 2, 2): the filtered friction shapes (see below)
    band: float | None = None            # Hz: low-pass applied to every term of the equations
    link_noise: np.ndarray | None = None  # (N, 2, K): draws of q_d's noise (link_noise_draws)

    @property
    def period(self) -> float:
        return float(np.median(np.diff(self.t))) if len(self.t) > 1 else math.nan

    def __len__(self):
        return len(self.t)

    @functools.cached_property
    def harmonics(self):
        """(sin 2 q_a, cos 2 q_a): the kinematic error's terms of the motor angles (a fit
        evaluates them hundreds of times)."""
        return np.sin(2 * self.q_a), np.cos(2 * self.q_a)

    def take(self, mask) -> "Signals":
        return Signals(**{k: (getattr(self, k) if k == "band" or getattr(self, k) is None
                              else getattr(self, k)[mask]) for k in self.__dataclass_fields__})

    @classmethod
    def concat(cls, parts) -> "Signals":
        if any(x.friction is None for x in parts) and not all(x.friction is None for x in parts):
            raise ValueError("cannot join filtered and exact signals")
        if len({x.band for x in parts}) > 1:
            raise ValueError("cannot join signals of different bands")
        noisy = [x.link_noise for x in parts if x.link_noise is not None]
        if noisy:           # a part read exactly has no noise to draw: zeros
            k = noisy[0].shape[2]
            parts = [x if x.link_noise is not None else dataclasses.replace(
                x, link_noise=np.zeros(x.q_d.shape + (k,))) for x in parts]
        return cls(**{k: (parts[0].band if k == "band" else None if getattr(parts[0], k) is None
                          else np.concatenate([getattr(x, k) for x in parts]))
                      for k in cls.__dataclass_fields__})


def friction_shapes(w, drive: DriveParams):
    """(h, g) of the friction law at motor rates w: tau_f = F_c (h - g) + F_s g + c w with
    h = tanh(w / w_eps), g = h exp(-(w / w_s)^2)."""
    h = np.tanh(w / drive.friction_smoothing)
    return h, h * np.exp(-(w / drive.stribeck_velocity) ** 2)


def predicted_signals(p: RobotParams, traj, t, drive: DriveParams | None = None) -> Signals:
    """The signals the model predicts along a trajectory (feedforward: exact derivatives)."""
    from .feedforward import feedforward
    t = np.asarray(t, dtype=float)
    ff = feedforward(p, traj, traj.plan_time(t), drive=drive)
    c = traj.c_jet(traj.plan_time(t), 0)
    return Signals(t=t, q_d=ff.q[0].T, qd_d=ff.q[1].T, qdd_d=ff.q[2].T, q_a=ff.qa[0].T,
                   qd_a=ff.qa[1].T, qdd_a=ff.qa[2].T, tau=ff.tau[0].T,
                   c=np.column_stack([c[0][0], c[1][0]]))


def reading_noise(q) -> np.ndarray:
    """Per column of raw readings q (N, m), the std of their noise (rad): the 4th difference of
    white noise has 70 times its variance, that of a motion sampled fast enough next to none
    (quantised readings with a count of noise: within 1 % of the truth, measured)."""
    q = np.asarray(q, dtype=float)
    if len(q) < 6:
        return np.zeros(q.shape[1:])
    return np.std(np.diff(q, 4, axis=0), axis=0) / math.sqrt(70.0)


def link_noise_draws(sigma, n: int, low, pick, draws: int = NOISE_DRAWS, seed: int = NOISE_SEED):
    """(len(pick(...)), 2, draws): white noise of the link readings' std sigma (per joint, rad)
    through the signals' own filter `low` and sampling `pick`, seeded. A Dahl element is driven
    by every reversal of its deflection, measured or not: the encoder's noise moves the state
    that identify computes from the readings (measured on 30 study plants, bench encoders: the
    soft zone's stiffness 3-8 % low on average, the truth outside 3 standard errors in up to 7 %
    of them), and these draws let it undo that on average (identify_model.hysteresis_state)."""
    rng = np.random.default_rng(seed)
    sigma = np.asarray(sigma, dtype=float)
    return np.stack([pick(low(rng.normal(0.0, 1.0, (n, 2)) * sigma)) for _ in range(draws)],
                    axis=-1)


def _derivative(x, h):
    """d/dt of uniformly sampled x (axis 0) by the 5-point central difference (4th order), the
    two samples at each end by 2nd-order one-sided differences (they are dropped later)."""
    d = np.empty_like(x)
    d[2:-2] = (x[:-4] - 8.0 * x[1:-3] + 8.0 * x[3:-1] - x[4:]) / (12.0 * h)
    d[:2] = (x[1:3] - x[0:2]) / h
    d[-2:] = (x[-2:] - x[-3:-1]) / h
    return d


def signals_from_samples(p: RobotParams, t, q_a, q_d, tau, c, cutoff: float = 25.0,
                         period_mean: bool = True, drive: DriveParams | None = None,
                         band: float | None = BAND, noise_seed: int = NOISE_SEED) -> Signals:
    """Signals from sampled positions and torques (uniform rate). One zero-phase low-pass filter
    (Butterworth, 4th order, forward and backward, `cutoff` Hz) is applied to the angles and to
    the torques alike, and the derivatives are taken of the filtered angles: differentiation
    commutes with the filter, so the model's linear terms (I_a qdd_a against tau) see the same
    filter on both sides, and the drive servo's fast content cancels instead of biasing the fit.
    period_mean: each torque is the mean over the period that ends at its sample (what the
    suite's drives report); the signals are then the same period means: the angles and the
    nonlinear terms at the period's middle (trapezoid), the rates as the angle differences over
    the period and the accelerations as the rate differences, exact means, so that the motor's
    I_a qdd_a meets its torque in step without interpolating either. The first and last 3 /
    cutoff s are dropped (the filter's transients). C is recomputed from the filtered link angles
    in the assembly mode of the measured C (c) at each sample. The friction law switches sign
    within w_eps (drive.friction_smoothing) of rest, far faster than the filter: its shapes are
    formed from the filtered motor rates and then filtered like the torque, so that they meet
    the filtered torque in step (drive: the friction law's shape; its levels are what is
    identified). Rates filtered less would carry the encoder's noise into the shapes, which are
    not linear in the rate: measured on 12 study plants (bench encoders), the Stribeck levels
    came out 2.9 % high with the rates filtered at 4 x cutoff, 9 % at 8 x, 0.02 % at 1 x;
    exact encoders give the truth at any of them.
    band: a second, lower low-pass (Hz, None: none) that identify applies to every term of the
    equations after forming them from these signals, and to the torques (parallel filtering):
    the equations are linear in the parameters, so each filtered term is exact where filtering
    the angles first is not (measured, exact encoders: m_C3 11 % off at 25 Hz alone, 0.7 % with
    band 8 Hz), and the narrow band cuts the encoder noise that the link accelerations carry
    into the regressor, whose errors-in-variables pull the weakest mass towards 0 (bench
    encoders: m_C3 at 0.22-0.66 of the truth at 25 Hz alone, 0.88-0.98 with band 8 Hz).
    The motion must lie within the band (an excitation of 4 s periods, 6 harmonics: 1.5 Hz).
    The signals are kept every m-th sample, at no less than RATE_OVER_CUTOFF x cutoff (1 kHz
    samples, 25 Hz: every 5th), which holds all the filtered content and costs the fit a fifth.
    Where the link readings are noisy (reading_noise above NOISE_FLOOR) the signals carry
    draws of that noise through the same filter (link_noise_draws, seeded by noise_seed)."""
    from scipy.signal import butter, sosfiltfilt

    from .kinematics import dk
    t = np.asarray(t, dtype=float)
    if len(t) < 3:
        raise IdentificationError("fewer than 3 samples")
    h = float(np.median(np.diff(t)))
    if not (h > 0) or np.max(np.abs(np.diff(t) - h)) > 0.01 * h:
        raise IdentificationError("the samples are not evenly spaced in time (a gap or a "
                                  f"jitter above 1 % of the {h:g} s period)")
    if not (0 < cutoff < 0.4 / h):
        raise IdentificationError(f"cutoff = {cutoff!r} Hz is invalid: must lie in (0, "
                                  f"{0.4 / h:g}) Hz for samples every {h:g} s")
    if band is not None and not (0 < band <= cutoff):
        raise IdentificationError(f"band = {band!r} Hz is invalid: must lie in (0, cutoff = "
                                  f"{cutoff:g}] Hz")
    edge = int(math.ceil(3.0 / cutoff / h))
    if len(t) < 4 * edge:
        raise IdentificationError(f"{len(t)} samples ({t[-1] - t[0]:.3g} s): need at least "
                                  f"{4 * edge} for a {cutoff:g} Hz filter")
    sos = butter(4, cutoff, fs=1.0 / h, output="sos")

    def low(x):
        return sosfiltfilt(sos, np.asarray(x, dtype=float), axis=0)

    tau = np.asarray(tau, dtype=float)
    qd_f, qa_f = low(q_d), low(q_a)
    qd_1, qa_1 = _derivative(qd_f, h), _derivative(qa_f, h)
    m = max(1, int(1.0 / (RATE_OVER_CUTOFF * cutoff * h)))
    cut = slice(edge, len(t) - edge, m)
    c = np.asarray(c, dtype=float)
    (ax, ay), (ex, ey) = base_points(p)
    q_raw = np.asarray(q_d, dtype=float)
    B = np.column_stack([ax + p.L1 * np.cos(q_raw[:, 0]), ay + p.L1 * np.sin(q_raw[:, 0])])
    D = np.column_stack([ex + p.L4 * np.cos(q_raw[:, 1]), ey + p.L4 * np.sin(q_raw[:, 1])])
    left = cross(c - B, c - D) > 0
    branches = [np.column_stack(dk(p, qd_f[:, 0], qd_f[:, 1], m_)) for m_ in ("left", "right")]
    cf = np.where(left[:, None], branches[0], branches[1])
    shapes = np.stack([np.stack(friction_shapes(qa_1[:, i], drive or DriveParams()), -1)
                       for i in range(2)], axis=1)
    fr = low(shapes)
    sigma = reading_noise(q_raw)
    noisy = bool(np.any(sigma > NOISE_FLOOR))
    if not period_mean:
        return Signals(t=t[cut], q_d=qd_f[cut], qd_d=qd_1[cut], qdd_d=_derivative(qd_1, h)[cut],
                       q_a=qa_f[cut], qd_a=qa_1[cut], qdd_a=_derivative(qa_1, h)[cut],
                       tau=low(tau)[cut], c=cf[cut], friction=fr[cut], band=band,
                       link_noise=link_noise_draws(sigma, len(t), low, lambda x: x[cut],
                                                   seed=noise_seed) if noisy else None)
    k = np.arange(edge, len(t) - edge, m)        # the period (t[k-1], t[k]]

    def mid(x):
        return 0.5 * (x[k] + x[k - 1])

    q_mid = mid(qd_f)
    branches = [np.column_stack(dk(p, q_mid[:, 0], q_mid[:, 1], m_)) for m_ in ("left", "right")]
    c_mid = np.where(left[k][:, None], branches[0], branches[1])
    return Signals(t=mid(t), q_d=q_mid, qd_d=(qd_f[k] - qd_f[k - 1]) / h,
                   qdd_d=(qd_1[k] - qd_1[k - 1]) / h, q_a=mid(qa_f),
                   qd_a=(qa_f[k] - qa_f[k - 1]) / h, qdd_a=(qa_1[k] - qa_1[k - 1]) / h,
                   tau=low(tau)[k], c=c_mid, friction=mid(fr), band=band,
                   link_noise=link_noise_draws(sigma, len(t), low, mid, seed=noise_seed)
                   if noisy else None)
