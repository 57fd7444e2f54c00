"""The servo drive around the plant (no rclpy): commands buffered by stamp, one period at a time,
underrun handling and the safe stop, and the statistics of a deadline-driven loop.

A command is for one control period k (its stamp is k * period): the motor reference q_ref,
qd_ref (rad, rad/s) at the period's start and the feedforward torque tau_ff (N m, per the plant's
hold). The drive keeps the commands it is sent ahead of time in a buffer ordered by period and
applies, each period, exactly the one for that period. No command for a period is an underrun:
the drive holds the last command (its reference extrapolated at its rate) for at most
`underrun_hold` periods, then stops safely: torque off, brakes on, a latched fault.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .plant import Plant


@dataclass(frozen=True)
class Command:
    q_ref: tuple
    qd_ref: tuple
    tau_ff: tuple
    q_link: tuple | None = None       # link reference q_d, qd_d (rad, rad/s), for the link law
    qd_link: tuple | None = None

    def __post_init__(self):
        # the arrays the plant takes (built once, not in the period that applies the command)
        object.__setattr__(self, "tau", np.array(self.tau_ff, dtype=float))
        r = self.ref()
        r8 = np.zeros(8)
        r8[:len(r)] = r
        object.__setattr__(self, "r8", r8)

    @classmethod
    def window(cls, q, qd, tau) -> list:
        """The commands of a window: arrays with a row per period, 2 motor columns, optionally 2
        link columns more (the link reference). The same as one Command per row, with the
        plant's arrays built for all rows at once (rows of one array each)."""
        n, cols = q.shape
        link = cols == 4
        r8 = np.zeros((n, 8))
        r8[:, :2], r8[:, 2:4] = q[:, :2], qd[:, :2]
        if link:
            r8[:, 4:6], r8[:, 6:] = q[:, 2:4], qd[:, 2:4]
        taus = np.array(tau[:, :2], dtype=float)
        out = []
        for i, (qi, qdi, ti) in enumerate(zip(q.tolist(), qd.tolist(), tau.tolist())):
            c = object.__new__(cls)         # its fields set at once (frozen: no __setattr__)
            c.__dict__.update(q_ref=(qi[0], qi[1]), qd_ref=(qdi[0], qdi[1]),
                              tau_ff=(ti[0], ti[1]),
                              q_link=(qi[2], qi[3]) if link else None,
                              qd_link=(qdi[2], qdi[3]) if link else None, tau=taus[i], r8=r8[i])
            out.append(c)
        return out

    @property
    def link(self) -> bool:
        return self.q_link is not None

    def ref(self):
        """[q_a1, q_a2, qd_a1, qd_a2] (+ [q_d1, q_d2, qd_d1, qd_d2] with a link reference)."""
        r = (self.q_ref[0], self.q_ref[1], self.qd_ref[0], self.qd_ref[1])
        if self.q_link is not None:
            r += (self.q_link[0], self.q_link[1], self.qd_link[0], self.qd_link[1])
        return np.array(r)


class CommandBuffer:
    """Commands by period index. Accepts a period from `next` (the one about to be applied) up to
    `max_ahead` periods later; a period already buffered is replaced (the last one sent wins,
    a different command is counted as a conflict).
    The commands of the last `max_ahead` applied periods are kept to recognise retransmissions."""

    def __init__(self, max_ahead: int):
        self.max_ahead = int(max_ahead)
        self.cmds: dict[int, Command] = {}
        self.applied: dict[int, Command] = {}

    def insert(self, k: int, cmd: Command, next_k: int):
        """None if taken, 'conflict' if taken in place of another command for the same period (the
        last one sent wins; two sources?), else why not: 'duplicate' (a period already applied,
        sent again with the same command: harmless), 'late' (a period already started, another
        command), 'too far ahead'."""
        if k < next_k:
            return "duplicate" if self.applied.get(k) == cmd else "late"
        if k > next_k + self.max_ahead:
            return "too far ahead"
        old = self.cmds.get(k)
        self.cmds[k] = cmd
        return "conflict" if old is not None and old != cmd else None

    def latest(self, cmd: Command, next_k: int):
        """An unstamped command (the forward form, as ros2_control forwards it): the command of
        the next period applied, in place of whatever is buffered there (the latest wins)."""
        self.cmds[next_k] = cmd

    def take(self, k: int):
        """The command of period k (None if absent); older ones are dropped."""
        cmd = self.cmds.pop(k, None)
        if cmd is None or len(self.cmds) > self.max_ahead + 1:
            for old in [j for j in self.cmds if j < k]:
                del self.cmds[old]
        if cmd is not None:
            self.applied[k] = cmd
            old = k - self.max_ahead
            if old in self.applied:
                del self.applied[old]
            if len(self.applied) > 2 * self.max_ahead:
                self.applied = {j: c for j, c in self.applied.items() if j > old}
        return cmd

    def peek(self, k: int):
        return self.cmds.get(k)

    def ahead(self, k: int) -> int:
        """How many consecutive periods from k are buffered."""
        n = 0
        while k + n in self.cmds:
            n += 1
        return n

    def clear(self):
        self.cmds.clear()
        self.applied.clear()


class Drive:
    """Applies the buffered commands to the plant period by period.

    state: 'running', 'fault' (latched: torque off, brakes on) or 'inactive' (disabled: torque
    off, brakes on, until enabled). step(k) advances the plant over period k and returns the
    command applied (None in fault, inactive, or while holding through an underrun); in fault and
    inactive the commands of the periods stepped are taken and dropped, so that the ones buffered
    ahead are there when the drive runs again.
    """

    def __init__(self, plant: Plant, max_ahead: int, underrun_hold: int):
        if underrun_hold < 0:
            raise ValueError(f"underrun_hold = {underrun_hold!r} is invalid: must be >= 0 periods")
        self.plant = plant
        self.buffer = CommandBuffer(max_ahead)
        self.underrun_hold = int(underrun_hold)
        self.state = "running"
        self.fault = None
        self.fault_time = None      # sim time (s) of the period the latched fault came in
        self.last = None
        self.missing = 0            # consecutive periods without a command
        self.underruns = 0          # periods without a command, in all
        self.faults = 0

    def trip(self, reason: str, t: float):
        """Safe stop: torque off, brakes on, fault latched with its reason and sim time t (s)."""
        if self.state == "fault":
            return
        self.state = "fault"
        self.fault, self.fault_time = reason, t
        self.faults += 1
        self.plant.brake()
        self.buffer.clear()

    def disable(self):
        """Torque off and brakes on, safely at any point of a motion, until enable(); a latched
        fault stays latched (its reason kept) and is cleared by enable()."""
        if self.state == "inactive":
            return
        self.state = "inactive"
        self.plant.brake()

    def enable(self) -> bool:
        """From inactive or fault: brakes off, the fault cleared, commands applied again from the
        next period (it needs a command: the underrun hold starts afresh). False if running."""
        if self.state == "running":
            return False
        self.state = "running"
        self.fault = self.fault_time = None
        self.last = None
        self.missing = 0
        self.plant.release()
        return True

    def step(self, k: int):
        """Integrate period k. Raises PlantError when the plant cannot go on."""
        plant = self.plant
        if self.state != "running":
            self.buffer.take(k)
            plant.step((0.0, 0.0))
            return None
        cmd = self.buffer.take(k)
        if cmd is None:
            self.underruns += 1
            self.missing += 1
            if self.last is None or self.missing > self.underrun_hold:
                t = k * plant.period
                self.trip(f"command underrun: no command for {self.missing} period(s) at "
                          f"t = {t:.6f} s (hold limit {self.underrun_hold})", t)
                plant.step((0.0, 0.0))
                return None
            held = self.last
            dt = self.missing * plant.period
            ref = held.r8.copy()
            blocks = ref.reshape(-1, 2, 2)        # (motor, link) x (angles, rates)
            blocks[:, 0] += blocks[:, 1] * dt
            plant.step_checked(held.tau, ref, None, held.link)
            return None
        self.missing = 0
        nxt = self.buffer.peek(k + 1)
        # a motor-only next command cannot end a link reference: extrapolated then
        rn = None if nxt is None or (cmd.link and not nxt.link) else nxt.r8
        plant.step_checked(cmd.tau, cmd.r8, rn, cmd.link)
        self.last = cmd
        return cmd


class LatenessStats:
    """Lateness of a periodic loop (wake time minus its absolute deadline) in a fixed histogram
    (flat memory for any run length): 1 us bins up to 10 ms, 100 us bins up to 2 s; exact max."""

    FINE = 10_000            # 1 us bins
    COARSE = 19_900          # 100 us bins, from 10 ms

    def __init__(self, hist=None):
        """hist: an int64 array of FINE + COARSE + 1 bins to count into (shared memory)."""
        self.hist = np.zeros(self.FINE + self.COARSE + 1, dtype=np.int64) if hist is None else hist
        self.count = 0
        self.max_ns = 0
        self.overruns = 0

    @classmethod
    def _bin(cls, late_ns):
        us = late_ns // 1000
        if us < cls.FINE:
            return us
        return min(cls.FINE + (us - cls.FINE) // 100, cls.FINE + cls.COARSE)

    @classmethod
    def _lower_us(cls, i):
        return float(i) if i < cls.FINE else float(cls.FINE + (i - cls.FINE) * 100)

    def add(self, late_ns: int, period_ns: int):
        late_ns = max(0, int(late_ns))
        self.hist[self._bin(late_ns)] += 1
        self.count += 1
        if late_ns > self.max_ns:
            self.max_ns = late_ns
        if late_ns >= period_ns:
            self.overruns += 1

    def percentile_us(self, q: float, cum=None) -> float:
        if not self.count:
            return math.nan
        c = np.cumsum(self.hist) if cum is None else cum
        i = int(np.searchsorted(c, math.ceil(q / 100.0 * self.count)))
        return self._lower_us(i)

    def summary(self) -> dict:
        c = np.cumsum(self.hist) if self.count else None
        return {"periods": self.count, "p50_us": self.percentile_us(50, c),
                "p99_us": self.percentile_us(99, c),
                "max_us": self.max_ns / 1000.0, "overruns": self.overruns}
