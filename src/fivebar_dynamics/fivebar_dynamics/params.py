"""Robot parameters of the 5R manipulator, their validation and the point-mass split.

Frame (REP 103, SI units): origin at the middle of AE, x along AE with A = (-a, 0) and
E = (+a, 0), y normal to AE. Links: 1 = A->B, 2 = B->C, 3 = D->C, 4 = E->D; r_i is the
position of the centre of mass S_i measured from the first-named joint (A, B, D, E) as a
fraction of L_i. I_i is the inertia of link i about its centre of mass.

Drives: gear ratio n, joint stiffness k (k = inf means rigid joints), motor plus gear
inertia I_a. Sign convention: spring potential V = k/2 |q_d + q_a/n|^2, so that at rest
with unloaded springs q_a = -n q_d.

Working modes: leg 1 is 'left' when B lies to the left of the directed line A->C; leg 2
is 'right' when D lies to the right of the directed line E->C (the paper's figures).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from fivebar_common.errors import ParameterError  # noqa: F401 - re-exported

MODES = ("left", "right")


def _fail(name, value, valid):
    raise ParameterError(f"parameter '{name}' = {value!r} is invalid: {valid}")


@dataclass(frozen=True)
class PointMasses:
    """Lumped masses of eqs. (9)-(20): m_B1, m_C1, m_C2, m_C3, m_D2 and the joint masses."""

    m_B1: float
    m_C1: float
    m_C2: float
    m_C3: float
    m_D2: float
    split: tuple  # per link (m_i1 at first joint, m_i2 at S_i, m_i3 at second joint)


@dataclass(frozen=True)
class RobotParams:
    """Geometry, inertia and drive parameters; defaults are the paper's values."""

    L1: float = 0.25
    L2: float = 0.25
    L3: float = 0.25
    L4: float = 0.25
    a: float = 0.2
    r1: float = 0.5
    r2: float = 0.5
    r3: float = 0.5
    r4: float = 0.5
    m1: float = 2.81
    m2: float = 1.41
    m3: float = 1.41
    m4: float = 2.81
    I1: float = 0.02
    I2: float = 0.01
    I3: float = 0.01
    I4: float = 0.02
    I_a: float = 0.067
    k: float = 250.0
    n: float = 50.0
    mode_1: str = "left"
    mode_2: str = "right"
    masses: PointMasses = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        self._validate()
        object.__setattr__(self, "masses", _point_masses(self))

    @property
    def rigid(self) -> bool:
        return math.isinf(self.k)

    @property
    def sigma(self):
        """Signs of the working modes as used by inverse kinematics: +1 = left of base->C."""
        return (1.0 if self.mode_1 == "left" else -1.0, 1.0 if self.mode_2 == "left" else -1.0)

    def spring_deflection(self, q_d, q_a):
        """q_d + q_a/n (rad): the spring's twist, zero when unloaded (sign convention above)."""
        return q_d + q_a / self.n

    def spring_torque(self, q_d, q_a):
        """Torque of the spring on the actuated link, -k (q_d + q_a/n) (N m)."""
        return -self.k * self.spring_deflection(q_d, q_a)

    def spring_energy(self, q_d, q_a):
        """k/2 (q_d + q_a/n)^2 (J) of one joint."""
        return 0.5 * self.k * self.spring_deflection(q_d, q_a) ** 2

    def replace(self, **changes) -> "RobotParams":
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, values: dict) -> "RobotParams":
        """Build from a flat mapping; unknown keys are an error naming the key."""
        names = {f.name for f in dataclasses.fields(cls) if f.init}
        for key in values:
            if key not in names:
                raise ParameterError(
                    f"unknown robot parameter '{key}'; valid names: {', '.join(sorted(names))}")
        kw = {}
        for key, val in values.items():
            if key.startswith("mode_"):
                kw[key] = val
            else:
                kw[key] = _as_float(key, val)
        return cls(**kw)

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.init}

    def _validate(self):
        for name in ("L1", "L2", "L3", "L4", "a", "m1", "m2", "m3", "m4",
                     "I1", "I2", "I3", "I4", "I_a"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                _fail(name, v, "must be a finite number > 0")
        for name in ("r1", "r2", "r3", "r4"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not (0.0 <= v <= 1.0):
                _fail(name, v, "must lie in [0, 1]")
        if not isinstance(self.k, (int, float)) or math.isnan(self.k) or self.k <= 0:
            _fail("k", self.k, "must be > 0 (N m/rad), or inf for rigid joints")
        if not isinstance(self.n, (int, float)) or not math.isfinite(self.n) or self.n <= 0:
            _fail("n", self.n, "must be a finite number > 0")
        for name in ("mode_1", "mode_2"):
            v = getattr(self, name)
            if v not in MODES:
                _fail(name, v, f"must be one of {MODES}")
        L1, L2, L3, L4, a = self.L1, self.L2, self.L3, self.L4, self.a
        if 2 * a >= L1 + L2 + L3 + L4:
            _fail("a", a,
                  f"the legs cannot close: need 2a < L1+L2+L3+L4 = {L1 + L2 + L3 + L4:g} m")
        if abs(L1 - L2) - (L3 + L4) >= 2 * a or abs(L4 - L3) - (L1 + L2) >= 2 * a:
            _fail("a", a, "the legs cannot close: the reachable annuli of A and E do not meet")


def _as_float(name, val):
    if isinstance(val, bool):
        _fail(name, val, "must be a number")
    if isinstance(val, str) and val.strip().lower() in ("inf", "+inf", "infinity", ".inf"):
        return math.inf
    try:
        return float(val)
    except (TypeError, ValueError):
        _fail(name, val, "must be a number")


def split_link(m: float, r: float, L: float, I: float, i: int):  # noqa: E741 (I: inertia)
    """Solve eq. (9) (with the centre-of-mass row corrected) for link i.

    Rows: mass, first moment about the first joint, inertia about the centre of mass.
    Returns (m_i1, m_i2, m_i3) at the first joint, the centre of mass and the second joint.
    """
    if r == 0.0 or r == 1.0:
        _fail(f"r{i}", r, f"must lie strictly inside (0, 1) for link {i} with I{i} = {I} > 0: "
              "three point masses cannot carry an inertia about a centre of mass on a joint")
    m1 = I / (r * L * L)
    m3 = I / ((1.0 - r) * L * L)
    m2 = m - m1 - m3
    if m2 < 0:
        _fail(f"I{i}", I, f"the point-mass split of link {i} gives a negative mass at S{i} "
              f"({m2:.6g} kg); need I{i} <= m{i} r{i} (1 - r{i}) L{i}^2 = "
              f"{m * r * (1 - r) * L * L:.6g} kg m^2")
    return (m1, m2, m3)


def _point_masses(p: RobotParams) -> PointMasses:
    s1 = split_link(p.m1, p.r1, p.L1, p.I1, 1)
    s2 = split_link(p.m2, p.r2, p.L2, p.I2, 2)
    s3 = split_link(p.m3, p.r3, p.L3, p.I3, 3)
    s4 = split_link(p.m4, p.r4, p.L4, p.I4, 4)
    m_S1, m_S2, m_S3, m_S4 = s1[1], s2[1], s3[1], s4[1]
    m_B = s1[2] + s2[0]
    m_C = s2[2] + s3[2]
    m_D = s3[0] + s4[2]
    r1, r2, r3, r4 = p.r1, p.r2, p.r3, p.r4
    return PointMasses(
        m_B1=m_S1 * r1 ** 2 + m_B + m_S2 * (1 - r2) ** 2,
        m_C1=m_S2 * r2 * (1 - r2),
        m_C2=m_S2 * r2 ** 2 + m_C + m_S3 * r3 ** 2,
        m_C3=m_S3 * r3 * (1 - r3),
        m_D2=m_S4 * r4 ** 2 + m_D + m_S3 * (1 - r3) ** 2,
        split=(s1, s2, s3, s4),
    )
