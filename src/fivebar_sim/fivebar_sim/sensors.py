"""Encoders like the bench's: resolution in counts per revolution and noise in counts.

A reading is round((q + noise) / step) * step with step = 2 pi / counts and noise drawn
N(0, (noise_counts step)^2) per reading: quantised, noisy angles, as identification meets them on
hardware. counts = 0 means an exact sensor (the default, so every earlier figure is unchanged).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

COUNTS_MAX = 1 << 32         # counts per revolution
NOISE_MAX = 1000.0           # counts


def check_counts(name: str, v) -> int:
    """Counts per revolution: 0 (exact) or an integer in [1, 2^32]."""
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer)) or v != int(v) or \
            not (0 <= v <= COUNTS_MAX):
        raise ValueError(f"{name} = {v!r} is invalid: must be 0 (exact) or an integer in "
                         f"[1, {COUNTS_MAX}] counts per revolution")
    return int(v)


def check_noise(name: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or \
            not (0.0 <= v <= NOISE_MAX):
        raise ValueError(f"{name} = {v!r} is invalid: must be a number in [0, {NOISE_MAX:g}] "
                         "counts")
    return float(v)


@dataclass(frozen=True)
class Encoder:
    """One kind of encoder (motor side or link side)."""

    counts: int = 0
    noise: float = 0.0       # counts, standard deviation

    def __post_init__(self):
        object.__setattr__(self, "counts", check_counts("counts", self.counts))
        object.__setattr__(self, "noise", check_noise("noise", self.noise))

    @property
    def exact(self) -> bool:
        return self.counts == 0

    @property
    def step(self) -> float:
        return 0.0 if self.exact else 2.0 * math.pi / self.counts

    def read(self, q, rng: np.random.Generator):
        """Readings of angles q (rad, array)."""
        q = np.asarray(q, dtype=float)
        if self.exact:
            return q.copy()
        x = q / self.step
        if self.noise > 0:
            x = x + rng.normal(0.0, self.noise, q.shape)
        return np.round(x) * self.step


@dataclass(frozen=True)
class Sensors:
    """The drives' encoders: motor side and link side; seeded noise."""

    motor: Encoder = Encoder()
    link: Encoder = Encoder()
    seed: int = 0

    @classmethod
    def bench(cls, seed: int = 0) -> "Sensors":
        """The identification study's encoders: 2^17 counts/rev on the motor, 2^20 on the link,
        noise of one count."""
        return cls(Encoder(1 << 17, 1.0), Encoder(1 << 20, 1.0), seed)

    def rng(self) -> np.random.Generator:
        return np.random.default_rng(self.seed)


class Readout:
    """What a drive reports of its encoders each state sample: the motor and link readings and
    rates as the differences of successive readings over the sample interval (the exact rates at
    the first sample). With exact sensors, the exact values. A sample read again (a state
    published again at the same stamp) gives the same readings."""

    def __init__(self, sensors: Sensors):
        self.sensors = sensors
        self.rng = sensors.rng()
        self.prev = None
        self.last = None
        self.exact = sensors.motor.exact and sensors.link.exact

    def read(self, stamp, q_motor, q_link, w_motor, w_link, dt: float):
        """(positions, rates) of motor_1, motor_2, joint_a, joint_e at sample `stamp`."""
        if self.exact:          # every published state goes through here: nothing to build
            return (*q_motor, *q_link), (*w_motor, *w_link)
        q = np.array([*q_motor, *q_link], dtype=float)
        w = np.array([*w_motor, *w_link], dtype=float)
        if self.last is not None and self.last[0] == stamp:
            return self.last[1]
        r = np.concatenate([self.sensors.motor.read(q[:2], self.rng),
                            self.sensors.link.read(q[2:], self.rng)])
        rates = w if self.prev is None else (r - self.prev) / dt
        self.prev = r
        self.last = (stamp, (r, rates))
        return r, rates
