"""Excitation motions for identification (Swevers et al. 1997: periodic, finite Fourier series,
optimised for the regressor's condition number).

C(t) = C0 + sum_k a_k (1 - cos k w t) + b_k sin k w t per axis, w = 2 pi / period, over whole
periods: rest to rest at C0. The coefficients are kept in the subspace where the derivatives 1
to 7 of C vanish at t = 0 (a orthogonal to (k^2, k^4, k^6), b to (k, k^3, k^5, k^7)), so the
motion leaves and rejoins rest smoothly enough for a flexible-joint feedforward (it needs 4).

The design maximises identifiability: it minimises the condition number of the column-scaled
regressor of fivebar_dynamics.identify at the nominal model, subject to margins from type 1 and
type 2 singularities (|kappa| >= margin along the whole motion, one assembly mode), a peak motor
torque and a peak motor speed. Seeded: the same inputs give the same motion.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from fivebar_dynamics import identify as ident
from fivebar_dynamics.feedforward import feedforward
from fivebar_dynamics.harmonic_drive import DriveParams
from fivebar_dynamics.kinematics import KinematicsError
from fivebar_dynamics.params import RobotParams

from .excitation_limits import (EVALUATIONS, HARMONICS, MARGIN, PERIOD, PERIODS, SPEED_MAX,
                                STARTS, TORQUE_MAX)


class ExcitationError(ValueError):
    """No excitation meets the stated limits (the message names the limit)."""


def _null_basis(k, powers):
    """Orthonormal basis of the coefficient vectors orthogonal to k**p for p in powers."""
    M = np.array([k.astype(float) ** p for p in powers])
    _, _, vt = np.linalg.svd(M)
    return vt[len(powers):].T


@dataclass
class Excitation:
    """A periodic excitation of C: rest to rest at start, `periods` periods of `period` s."""

    start: tuple
    period: float
    periods: int
    a: np.ndarray          # (2, K): cosine terms per axis (m)
    b: np.ndarray          # (2, K): sine terms per axis (m)
    rigid: bool = False
    crossings: tuple = ()

    @property
    def goal(self):
        return self.start

    @property
    def T(self) -> float:
        return self.period * self.periods

    def plan_time(self, t):
        return np.clip(np.asarray(t, dtype=float), 0.0, self.T)

    def c_jet(self, t, order: int):
        """Jet of C at t: normalised Taylor coefficients per axis (as the plans' c_jet)."""
        t = np.asarray(t, dtype=float)
        w = 2.0 * math.pi / self.period
        K = self.a.shape[1]
        out = []
        for ax in range(2):
            coeffs = []
            for j in range(order + 1):
                acc = np.zeros_like(t) + (self.start[ax] if j == 0 else 0.0)
                for k in range(1, K + 1):
                    kw = k * w
                    ph = kw * t + j * math.pi / 2
                    scale = kw ** j / math.factorial(j)
                    c = self.a[ax, k - 1] * (-(np.cos(ph)) * scale + (1.0 if j == 0 else 0.0))
                    s = self.b[ax, k - 1] * np.sin(ph) * scale
                    acc = acc + c + s
                coeffs.append(acc if acc.ndim else float(acc))
            out.append(coeffs)
        return out[0], out[1]

    def to_dict(self) -> dict:
        return {"kind": "excitation", "start": list(self.start), "period": self.period,
                "periods": self.periods, "a": self.a.tolist(), "b": self.b.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "Excitation":
        try:
            a = np.array(d["a"], dtype=float)
            b = np.array(d["b"], dtype=float)
            ex = cls(start=tuple(float(v) for v in d["start"]), period=float(d["period"]),
                     periods=int(d["periods"]), a=a, b=b)
        except (KeyError, TypeError, ValueError) as e:
            raise ExcitationError(f"an excitation needs start, period, periods, a, b: {e}") \
                from None
        if a.ndim != 2 or a.shape[0] != 2 or a.shape != b.shape:
            raise ExcitationError("excitation a and b must both be 2 x K arrays")
        if not (ex.period > 0 and ex.periods >= 1):
            raise ExcitationError("excitation period must be > 0 s and periods >= 1")
        return ex

    def write(self, path):
        """The excitation file (JSON of to_dict): what `fivebar plan --excitation --write-plan`
        writes and read takes back."""
        with open(path, "w") as f:
            json.dump(self.to_dict(), f, indent=1)

    @classmethod
    def read(cls, path) -> "Excitation":
        """An excitation file; OSError if it cannot be read, ExcitationError (a ValueError) if
        it is not an excitation."""
        with open(path) as f:
            try:
                d = json.load(f)
            except ValueError as e:
                raise ExcitationError(f"not JSON: {e}") from None
        return cls.from_dict(d)


def _coefficients(z, Na, Nb, K):
    na, nb = Na.shape[1], Nb.shape[1]
    a = np.stack([Na @ z[0:na], Na @ z[na:2 * na]])
    b = np.stack([Nb @ z[2 * na:2 * na + nb], Nb @ z[2 * na + nb:2 * na + 2 * nb]])
    return a, b


def assess(p: RobotParams, drive: DriveParams, ex: Excitation, samples: int = 400) -> dict:
    """The excitation's margins, peaks and regressor condition number at the nominal model
    (one period sampled; the motion repeats)."""
    t = np.linspace(0.0, ex.period, samples, endpoint=False)
    try:          # one period of a repeated motion: the hysteresis's path is not this one's
        ff = feedforward(p, ex, t, drive=drive.replace(hysteresis_known=False).model_part())
    except (KinematicsError, ValueError) as e:
        return {"ok": False, "why": str(e)}
    c = ex.c_jet(t, 0)
    sig = ident.Signals(t=t, q_d=ff.q[0].T, qd_d=ff.q[1].T, qdd_d=ff.q[2].T, q_a=ff.qa[0].T,
                        qd_a=ff.qa[1].T, qdd_a=ff.qa[2].T, tau=ff.tau[0].T,
                        c=np.column_stack([c[0][0], c[1][0]]))
    ch = ident.chain(p, sig)
    k2 = np.abs(ch.kappa2)
    if not np.all(np.isfinite(ff.tau[0])):
        return {"ok": False, "why": "the feedforward is not finite"}
    cond = ident.regressor_condition(p, drive, sig)
    return {"ok": True, "kappa2_min": float(k2.min()), "kappa1_min": float(ch.kappa1.min()),
            "one_mode": bool(np.all(ch.kappa2 > 0) or np.all(ch.kappa2 < 0)),
            "torque_peak": float(np.max(np.abs(ff.tau[0]))),
            "speed_peak": float(np.max(np.abs(ff.qa[1]))), "condition_number": cond}


def _basis(harmonics):
    if not (isinstance(harmonics, int) and 5 <= harmonics <= 20):
        raise ExcitationError(f"harmonics = {harmonics!r} is invalid: must be an integer in "
                              "[5, 20] (the rest-to-rest conditions take 4)")
    k = np.arange(1, harmonics + 1)
    return _null_basis(k, (2, 4, 6)), _null_basis(k, (1, 3, 5, 7))


def _feasible(r, margin, torque_max, speed_max) -> bool:
    return (r["ok"] and r["one_mode"] and r["kappa2_min"] >= margin and
            r["kappa1_min"] >= margin and r["torque_peak"] <= torque_max and
            r["speed_peak"] <= speed_max)


def seeded(p: RobotParams, drive: DriveParams, start, period: float = PERIOD,
           periods: int = PERIODS, harmonics: int = HARMONICS, margin: float = MARGIN,
           torque_max: float = TORQUE_MAX, speed_max: float = SPEED_MAX, seed: int = 0,
           amplitude: float = 0.01) -> tuple:
    """(Excitation, coefficients z): the first seeded random motion within the limits, its
    coefficients drawn N(0, amplitude^2) (m) and shrunk by 10 % per try until it fits."""
    Na, Nb = _basis(harmonics)
    nz = 2 * Na.shape[1] + 2 * Nb.shape[1]
    rng = np.random.default_rng(seed)
    scale = amplitude
    for _ in range(200):
        z = rng.normal(0.0, scale, nz)
        a, b = _coefficients(z, Na, Nb, harmonics)
        ex = Excitation(start=tuple(start), period=period, periods=periods, a=a, b=b)
        if _feasible(assess(p, drive, ex, samples=240), margin, torque_max, speed_max):
            return ex, z
        scale *= 0.9
    raise ExcitationError(f"no excitation about C0 = {tuple(start)} keeps |kappa| >= "
                          f"{margin:g} with peak torque <= {torque_max:g} N m and motor "
                          f"speed <= {speed_max:g} rad/s: choose another start or limits")


def design(p: RobotParams, drive: DriveParams, start, period: float = PERIOD,
           periods: int = PERIODS, harmonics: int = HARMONICS, margin: float = MARGIN,
           torque_max: float = TORQUE_MAX, speed_max: float = SPEED_MAX, seed: int = 0,
           evaluations: int = EVALUATIONS, progress=None, starts: int = STARTS) -> tuple:
    """(Excitation, assessment): the motion of least regressor condition number found within
    the limits (Nelder-Mead from each of `starts` seeded feasible starts, seeds seed, seed + 1,
    ..., `evaluations` each, the limits as penalties; the best of all). One start's optimum
    depends on the start and even on the objective's last digits (measured at case D's start,
    300 evaluations, 2026-12-25: 62.2, 37.7, 37.8, 48.2, 32.0 and 36.0 from seeds 0-5; seed 1
    gave 36.8 before a change of the feedforward's arithmetic in the last digits), so the
    design is not left to one. Raises ExcitationError when no feasible motion is found."""
    from scipy.optimize import minimize
    Na, Nb = _basis(harmonics)
    best = {"f": math.inf, "z": None}
    count = [0]
    total = evaluations * starts

    def build(z):
        a, b = _coefficients(z, Na, Nb, harmonics)
        return Excitation(start=tuple(start), period=period, periods=periods, a=a, b=b)

    def objective(z):
        count[0] += 1
        r = assess(p, drive, build(z), samples=240)
        if not r["ok"] or not r["one_mode"]:
            return 1e6
        pen = (max(0.0, margin - r["kappa2_min"]) + max(0.0, margin - r["kappa1_min"])) * 1e3
        pen += max(0.0, r["torque_peak"] / torque_max - 1.0) * 1e2
        pen += max(0.0, r["speed_peak"] / speed_max - 1.0) * 1e2
        f = math.log10(r["condition_number"]) + pen
        if pen == 0.0 and f < best["f"]:
            best.update(f=f, z=z.copy())
        if progress is not None and count[0] % 20 == 0:
            progress(min(count[0], total), total)
        return f

    for k in range(starts):
        _, z0 = seeded(p, drive, start, period, periods, harmonics, margin, torque_max,
                       speed_max, seed + k)
        if best["z"] is None:
            best["z"] = z0.copy()
        nz = len(z0)
        count[0] = k * evaluations
        minimize(objective, z0, method="Nelder-Mead",
                 options={"maxfev": evaluations, "xatol": 1e-6, "fatol": 1e-4,
                          "initial_simplex": z0 + np.vstack([np.zeros(nz), 0.004 * np.eye(nz)])})
    ex = build(best["z"])
    return ex, assess(p, drive, ex)
