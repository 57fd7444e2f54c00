"""Harmonic-drive effects between motor and link, beyond the paper's linear spring.

Per joint (q_a motor angle, q_d link angle, n gear ratio; sign convention of params.py):
  spring deflection  e = q_d + q_a/n - eps(q_a),  eps = A sin(2 q_a + phi)  (kinematic error:
                     the flexspline output lags the ideal -q_a/n at twice the wave-generator
                     frequency, A in rad at the output)
  torque on the link  -(T(e) + z),  on the motor  -(T(e) + z) de/dq_a
  T: the torque-deflection curve, odd, increasing, C^4 (below); z: the hysteresis torque
  (Dahl element in parallel: dz/dt = sigma de/dt (1 - sgn(de/dt) z / T_h), |z| <= T_h; it
  stores z^2 / (2 sigma) and dissipates |de/dt| z^2 / T_h)
  motor friction  tau_f(w) = (F_c + (F_s - F_c) exp(-(w/w_s)^2)) tanh(w/w_eps) + c w

Torque-deflection curve. Segments of constant stiffness joined over smoothing bands: stiffness
k(|e|) = K_0 + sum_i dK_i S((|e| - b_i)/w_i + 1/2), S the septic smoothstep (C^3), so that
T = int k is C^4 and V = int T is elementary. The catalog curve (three segments: K1 up to T1, K2
up to T2, K3 above; a size-17 drive of ratio 50: T1 = 3.9, T2 = 12 N m, K = 8.1, 11, 13 x 10^3
N m/rad) keeps its shape in deflection and takes its level from the robot: torques and
stiffnesses are multiplied by k / K3 (k = the robot's joint stiffness, times a per-joint scale),
so the breakpoints stay at the catalog's deflections (T1/K1 = 1.65 arcmin). Lost motion of width
L adds a soft first segment |e| < L/2 of stiffness lost_motion_stiffness x the next one. With
the linear curve and no lost motion T = k e exactly.

Plain Python (scalar kernels that plant_kernels.py compiles with numba) and numpy (the
feedforward's jets); no rclpy.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from fivebar_common.errors import ParameterError

ARCMIN = math.pi / (180.0 * 60.0)
CURVES = ("linear", "catalog")
NB = 3                       # smoothing bands per curve (lost motion, T1, T2)

SMOOTHING_MAX = 0.1          # s, the longest hysteresis smoothing (its reach: 8 of them)
PER_JOINT = ("stiffness_scale", "lost_motion", "hysteresis", "coulomb", "stribeck", "viscous",
             "kinematic_error", "kinematic_error_phase")


@dataclass(frozen=True)
class DriveParams:
    """Harmonic-drive effects of both joints (per-joint values are pairs; 0 turns an effect off).

    Defaults: the paper's linear spring, no friction, no hysteresis, no kinematic error.
    """

    stiffness_curve: str = "linear"
    curve_torques: tuple = (3.9, 12.0)                 # N m, catalog T1, T2
    curve_stiffness: tuple = (8.1e3, 11.0e3, 13.0e3)   # N m/rad, catalog K1, K2, K3
    curve_smoothing: float = 0.5      # band width / shorter neighbouring segment, (0, 1]
    stiffness_scale: tuple = (1.0, 1.0)        # level of joint i's curve, times the robot's k
    lost_motion: tuple = (0.0, 0.0)            # rad at the output, total width
    lost_motion_stiffness: float = 0.25        # soft zone stiffness / next segment's
    hysteresis: tuple = (0.0, 0.0)             # rad, width of the loop at zero torque
    hysteresis_stiffness: float = 4.0          # Dahl slope / first rigid segment's stiffness
    coulomb: tuple = (0.0, 0.0)                # N m, motor side
    stribeck: tuple = (0.0, 0.0)               # N m breakaway (0: no Stribeck peak)
    stribeck_velocity: float = 0.5             # rad/s, motor side
    viscous: tuple = (0.0, 0.0)                # N m s/rad, motor side
    friction_smoothing: float = 0.01           # rad/s: tanh(w / w_eps) for sgn(w)
    kinematic_error: tuple = (0.0, 0.0)        # rad at the output, amplitude
    kinematic_error_phase: tuple = (0.0, 0.0)  # rad
    kinematic_error_known: bool = False        # its phase is measured: the feedforward has it
    hysteresis_known: bool = False             # measured, from a homed unloaded start: ditto
    hysteresis_smoothing: float = 5e-3         # s, of the hysteresis followed (drive_history)

    def __post_init__(self):
        for name in PER_JOINT:
            object.__setattr__(self, name, _pair(name, getattr(self, name)))
        object.__setattr__(self, "curve_torques", _tuple("curve_torques",
                                                         self.curve_torques, 2))
        object.__setattr__(self, "curve_stiffness", _tuple("curve_stiffness",
                                                           self.curve_stiffness, 3))
        self._validate()

    def _validate(self):
        if self.stiffness_curve not in CURVES:
            _fail("stiffness_curve", self.stiffness_curve, f"must be one of {CURVES}")
        t1, t2 = self.curve_torques
        if not 0 < t1 < t2:
            _fail("curve_torques", self.curve_torques, "need 0 < T1 < T2 (N m)")
        k1, k2, k3 = self.curve_stiffness
        if not 0 < k1 <= k2 <= k3:
            _fail("curve_stiffness", self.curve_stiffness, "need 0 < K1 <= K2 <= K3 (N m/rad)")
        _in("curve_smoothing", self.curve_smoothing, 0.0, 1.0, "in (0, 1]", lo_open=True)
        _in("lost_motion_stiffness", self.lost_motion_stiffness, 0.0, 1.0, "in (0, 1]",
            lo_open=True)
        _in("hysteresis_stiffness", self.hysteresis_stiffness, 0.0, math.inf, "> 0",
            lo_open=True)
        _in("stribeck_velocity", self.stribeck_velocity, 0.0, math.inf, "> 0 rad/s",
            lo_open=True)
        _in("friction_smoothing", self.friction_smoothing, 0.0, math.inf, "> 0 rad/s",
            lo_open=True)
        _in("hysteresis_smoothing", self.hysteresis_smoothing, 0.0, SMOOTHING_MAX,
            f"in (0, {SMOOTHING_MAX:g}] s", lo_open=True)
        for name in PER_JOINT:
            for v in getattr(self, name):
                if name == "kinematic_error_phase":
                    _in(name, v, -math.inf, math.inf, "finite (rad)")
                elif name == "stiffness_scale":
                    _in(name, v, 0.0, math.inf, "> 0", lo_open=True)
                else:
                    _in(name, v, 0.0, math.inf, ">= 0")
        for name in ("kinematic_error_known", "hysteresis_known"):
            if not isinstance(getattr(self, name), bool):
                _fail(name, getattr(self, name), "must be true or false")
        for i in range(2):
            if 0 < self.stribeck[i] < self.coulomb[i]:
                _fail("stribeck", self.stribeck, "each must be 0 (none) or >= coulomb")

    @property
    def linear(self) -> bool:
        """The paper's drive: linear spring, nothing else (how it would smooth a hysteresis it
        has none of is no effect)."""
        return self.replace(hysteresis_smoothing=PAPER.hysteresis_smoothing) == PAPER

    def replace(self, **changes) -> "DriveParams":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, values: dict) -> "DriveParams":
        names = {f.name for f in dataclasses.fields(cls)}
        for key in values:
            if key not in names:
                raise ParameterError(f"unknown drive parameter '{key}'; valid names: "
                                     f"{', '.join(sorted(names))}")
        return cls(**values)

    @classmethod
    def catalog(cls, **changes) -> "DriveParams":
        """A real harmonic drive: the catalog curve, 1 arcmin of lost motion and of hysteresis,
        1 arcmin of kinematic error, Coulomb, Stribeck and viscous friction on the motor."""
        kw = dict(stiffness_curve="catalog", lost_motion=(ARCMIN, ARCMIN),
                  hysteresis=(ARCMIN, ARCMIN), coulomb=(0.05, 0.05), stribeck=(0.08, 0.08),
                  viscous=(0.002, 0.002), kinematic_error=(ARCMIN, ARCMIN),
                  kinematic_error_phase=(0.0, 1.0))
        kw.update(changes)
        return cls(**kw)

    def model_part(self) -> "DriveParams":
        """What a feedforward can invert from the plan: the curve, the friction and, when its
        phase is known (kinematic_error_known: measured, as `fivebar identify` does), the
        kinematic error; the lost motion and the hysteresis when they are measured and the drive
        starts homed with its spring unloaded (hysteresis_known: the feedforward follows the
        hysteresis along each plan, drive_history). What is not known is set to 0: what
        feedback is for."""
        kept = self.hysteresis_known
        return self.replace(lost_motion=self.lost_motion if kept else (0.0, 0.0),
                            hysteresis=self.hysteresis if kept else (0.0, 0.0),
                            kinematic_error=self.kinematic_error if self.kinematic_error_known
                            else (0.0, 0.0))

    def invertible_part(self) -> "DriveParams":
        """model_part without the lost motion and the hysteresis: what the feedforward inverts
        at each instant (drive_history adds what their history changes)."""
        return self.model_part().replace(lost_motion=(0.0, 0.0), hysteresis=(0.0, 0.0))

    def curve(self, k: float, i: int):
        """(K_0, b[NB], dK[NB], w[NB]) of joint i for robot stiffness k (N m/rad); unused bands
        have dK = 0, w = 1."""
        s = k * self.stiffness_scale[i]
        if self.stiffness_curve == "linear":
            stiff = [s]
            breaks = []
        else:
            k1, k2, k3 = self.curve_stiffness
            t1, t2 = self.curve_torques
            d1 = t1 / k1
            stiff = [s * k1 / k3, s * k2 / k3, s]
            breaks = [d1, d1 + (t2 - t1) / k2]
        lm = self.lost_motion[i]
        if lm > 0:
            stiff = [self.lost_motion_stiffness * stiff[0]] + stiff
            breaks = [0.5 * lm] + [0.5 * lm + b for b in breaks]
        edges = [0.0] + breaks + [math.inf]
        b = np.zeros(NB)
        dk = np.zeros(NB)
        w = np.ones(NB)
        for j, bj in enumerate(breaks):
            span = min(edges[j + 1] - edges[j], edges[j + 2] - edges[j + 1])
            b[j] = bj
            dk[j] = stiff[j + 1] - stiff[j]
            w[j] = self.curve_smoothing * span
        return stiff[0], b, dk, w

    def hysteresis_terms(self, k: float, i: int):
        """(T_h, sigma) of joint i's Dahl element: T_h = K h / 2 for a loop h wide at zero torque,
        K the stiffness above the lost motion; (0, 1) when off."""
        h = self.hysteresis[i]
        if h <= 0:
            return 0.0, 1.0
        k0, b, dk, w = self.curve(k, i)
        k_first = k0 + (dk[0] if self.lost_motion[i] > 0 else 0.0)
        return 0.5 * k_first * h, self.hysteresis_stiffness * k_first


def check_kinematic_error(drive: DriveParams, n: float):
    """The transmission q_a/n - A sin(2 q_a + phi) is monotonic, so that each output angle has
    one motor angle, only for 2 n A < 1: the robot's ratio n bounds the kinematic error."""
    if math.isinf(n):
        return
    for A in drive.kinematic_error:
        if 2.0 * n * A >= 1.0:
            _fail("kinematic_error", drive.kinematic_error,
                  f"each must be < 1 / (2 robot.n) = {0.5 / n:.6g} rad (the transmission "
                  f"q_a/n - A sin(2 q_a + phi) must be monotonic)")


def kinematic_error_steps(n: float, A: float, floor: int) -> int:
    """Fixed-point steps for q_a = base + n A sin(2 q_a + phi): at least `floor`, and enough
    for the contraction 2 n A (< 1, check_kinematic_error) to bring the first error, n A, below
    1e-17 rad."""
    c = 2.0 * n * A
    if not 0.0 < c < 1.0:
        return floor
    return max(floor, int(math.ceil(math.log(1e-17) / math.log(c))) + 1)


def _fail(name, value, valid):
    raise ParameterError(f"parameter 'drive.{name}' = {value!r} is invalid: {valid}")


def _in(name, v, lo, hi, valid, lo_open=False):
    if (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
            or v < lo or v > hi or (lo_open and v == lo)):
        _fail(name, v, f"must be a finite number {valid}")


def _tuple(name, v, m):
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        v = (v,)
    try:
        t = tuple(float(x) for x in v)
    except (TypeError, ValueError):
        _fail(name, v, f"must be {m} numbers")
    if len(t) != m:
        _fail(name, v, f"must be {m} numbers")
    return t


def _pair(name, v):
    """A pair per joint; one number stands for both joints."""
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return (float(v), float(v))
    return _tuple(name, v, 2)


PAPER = DriveParams()          # the paper's linear springs (the defaults)


# --- scalar kernels (plant_kernels.py compiles them with numba) ----------------------------

def curve_torque(k0, b, dk, w, e):
    """(T(e), V(e), T'(e)): torque, stored energy and stiffness of a curve at deflection e.

    Per band: S, I1 = int_0^s S and I2 = int_0^s I1 of the septic smoothstep at s, extended by
    0 below s = 0 and by S = 1 above s = 1 (one function, so that numba compiles it alone)."""
    a = abs(e)
    T = k0 * a
    V = 0.5 * k0 * a * a
    K = k0
    for j in range(b.shape[0]):
        if dk[j] == 0.0:
            continue
        s = (a - b[j]) / w[j] + 0.5
        if s <= 0.0:
            continue
        if s >= 1.0:
            S, I1, I2 = 1.0, s - 0.5, 5.0 / 36.0 + 0.5 * (s * s - 1.0) - 0.5 * (s - 1.0)
        else:
            s2 = s * s
            s4 = s2 * s2
            S = s4 * (35.0 - 84.0 * s + 70.0 * s2 - 20.0 * s2 * s)
            I1 = s4 * s * (7.0 - 14.0 * s + 10.0 * s2 - 2.5 * s2 * s)
            I2 = s4 * s2 * (7.0 / 6.0 - 2.0 * s + 1.25 * s2 - 2.5 / 9.0 * s2 * s)
        T += dk[j] * w[j] * I1
        V += dk[j] * w[j] * w[j] * I2
        K += dk[j] * S
    return (T if e >= 0.0 else -T), V, K


def friction_torque(fc, fs, ws, weps, c, w):
    """Motor friction torque opposing a motor rate w (N m; positive for w > 0)."""
    f = fc
    if fs > 0.0:
        f += (fs - fc) * math.exp(-(w / ws) ** 2)
    return f * math.tanh(w / weps) + c * w


# --- numpy, for the feedforward ----------------------------------------------------------------

def smoothstep_derivatives(s, order=3):
    """The septic smoothstep S at s (arrays) and its derivatives up to `order` (at most 3),
    0 outside (0, 1) but S (each derivative vanishes at both ends: s is clipped to [0, 1])."""
    si = np.clip(s, 0.0, 1.0)
    s2 = si * si
    out = [s2 * s2 * (35 + si * (-84 + si * (70 - 20 * si)))]
    if order >= 1:
        out.append(140 * s2 * si * (1 + si * (-3 + si * (3 - si))))
    if order >= 2:
        out.append(420 * s2 * (1 + si * (-4 + si * (5 - 2 * si))))
    if order >= 3:
        out.append(840 * si * (1 + si * (-6 + si * (10 - 5 * si))))
    return out


def smoothstep_integral(s, si):
    """I1 = int_0^s S of the septic smoothstep (si: s clipped to [0, 1])."""
    s2 = si * si
    return np.where(s >= 1, s - 0.5, s2 * s2 * si * (7 + si * (-14 + si * (10 - 2.5 * si))))


def curve_derivatives(curve, e, order: int = 4):
    """T and its derivatives in e up to `order` (at most 4) of a curve at deflections e
    (arrays)."""
    k0, b, dk, w = curve
    e = np.asarray(e, dtype=float)
    a = np.abs(e)
    sg = np.where(e >= 0, 1.0, -1.0)
    T = k0 * a
    d = [k0 + 0.0 * a, 0.0 * a, 0.0 * a, 0.0 * a][:order]
    for j in range(len(b)):
        if dk[j] == 0.0:
            continue
        s = (a - b[j]) / w[j] + 0.5
        T = T + dk[j] * w[j] * smoothstep_integral(s, np.clip(s, 0.0, 1.0))
        for m, S in enumerate(smoothstep_derivatives(s, order - 1)):
            d[m] = d[m] + dk[j] * S / w[j] ** m
    return [sg * T] + [sg * x if m % 2 else x for m, x in enumerate(d)]


def curve_torque_stiffness(curve, e):
    """T and T' of a curve at deflections e (arrays), at the cost of those two only (the
    inner loop of every curve inversion)."""
    return curve_derivatives(curve, e, 1)


def inverse_curve(curve, torque, tol=1e-15, max_iter=100):
    """Deflection e with T(e) = torque (arrays): Newton from e = torque / K_0, which converges
    monotonically since the stiffness only grows with |e| (T is convex for e > 0)."""
    k0 = curve[0]
    tq = np.asarray(torque, dtype=float)
    target = np.abs(tq)
    e = target / k0
    for _ in range(max_iter):
        T, K = curve_torque_stiffness(curve, e)
        step = (T - target) / K
        e = e - step
        if np.all(np.abs(step) <= tol * np.maximum(np.abs(e), 1e-300)):
            break
    return np.where(tq >= 0, e, -e)


def inverse_derivatives(curve, torque):
    """[g, g', g'', g''', g''''] of the inverse curve g = T^-1 at the given torques."""
    e = inverse_curve(curve, torque)
    _, t1, t2, t3, t4 = curve_derivatives(curve, e)
    g1 = 1.0 / t1
    g2 = -t2 * g1 ** 3
    g3 = (3 * t2 ** 2 - t1 * t3) * g1 ** 5
    g4 = (-15 * t2 ** 3 + 10 * t1 * t2 * t3 - t1 ** 2 * t4) * g1 ** 7
    return [e, g1, g2, g3, g4]


def friction_derivatives(dp: DriveParams, i: int, w, order: int):
    """[tau_f, tau_f', ...] (d/dw, up to `order`) of joint i's motor friction at rates w."""
    w = np.asarray(w, dtype=float)
    fc, fs, c = dp.coulomb[i], dp.stribeck[i], dp.viscous[i]
    ws, we = dp.stribeck_velocity, dp.friction_smoothing
    # f(w) = g(w) h(w) + c w with g = fc + (fs - fc) exp(-(w/ws)^2), h = tanh(w/we)
    u = w / ws
    ex = np.exp(-u * u) if fs > 0 else 0.0 * w
    amp = (fs - fc) if fs > 0 else 0.0
    g = [fc + amp * ex, amp * ex * (-2 * u / ws), amp * ex * (4 * u * u - 2) / ws ** 2,
         amp * ex * (-8 * u ** 3 + 12 * u) / ws ** 3]
    th = np.tanh(w / we)
    s2 = 1 - th * th
    h = [th, s2 / we, -2 * th * s2 / we ** 2, (-2 * s2 * s2 + 4 * th * th * s2) / we ** 3]
    out = []
    for m in range(order + 1):
        acc = 0.0 * w
        for j in range(m + 1):
            acc = acc + math.comb(m, j) * g[j] * h[m - j]
        out.append(acc)
    out[0] = out[0] + c * w
    if order >= 1:
        out[1] = out[1] + c
    return out
