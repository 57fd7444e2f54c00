"""The simulated machine with its drives (Plant): one control period at a time, on the kernels of
plant_kernels (the equations, the coordinates and the state are documented there)."""
from __future__ import annotations

import math

import numpy as np

from fivebar_common.limits import HOLDS, SERVO_UPDATES
from fivebar_dynamics.harmonic_drive import (DriveParams, check_kinematic_error,
                                             kinematic_error_steps)
from fivebar_dynamics.kinematics import assembly_mode, dk, ik
from fivebar_dynamics.params import RobotParams

from .plant_kernels import (BRAKE_, D0_, DKDL_, DKPL_, DQO_, KD1_, KD2_, KP1_, KP2_, N_INPUT,
                            N_STATE, NJ, OUT_NAMES, STATUS, TLIM_, advance, fill_inputs, integrate,
                            link_pd, motor_pd, outputs, pack, period_step)


def _unloaded(n: float, q: float, A: float, phase: float) -> float:
    """The motor angle that leaves the spring of a joint at link angle q unloaded (60 steps of
    the fixed point, more where its contraction 2 n A is slow)."""
    qa = -n * q
    if A > 0 and not math.isinf(n):
        for _ in range(kinematic_error_steps(n, A, 60)):
            qa = -n * (q - A * math.sin(2.0 * qa + phase))
    return qa


class PlantError(RuntimeError):
    """The integration cannot go on (type 1 singularity, out of reach): time and state given."""


def _check_positive(name, v, unit):
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        raise ValueError(f"{name} = {v!r} is invalid: must be a finite number > 0 ({unit})")


def _check_gains(name, v, unit):
    a = np.asarray(v, dtype=float) if isinstance(v, (list, tuple, np.ndarray)) else None
    if a is None or a.shape != (2,) or not np.isfinite(a).all() or (a < 0).any():
        raise ValueError(f"{name} = {v!r} is invalid: must be two finite numbers >= 0 ({unit})")
    return (float(a[0]), float(a[1]))


class Plant:
    """The simulated machine with its drives: state, one control period at a time.

    Each drive applies tau = tau_ff + kp (q_ref - q_a) + kd (qd_ref - qd_a)
    - n [kp_link (q_d,ref - q_d) + kd_link (qd_d,ref - qd_d)], saturated at torque_limit (N m, per
    motor; saturated periods are counted). The link terms (the link law: output encoders give
    q_d) act on the link error in motor coordinates (q_a = -n q_d at rest), joint by joint: no
    Jacobian is inverted, so the law is defined through a type 2 singularity; they need link
    references (8-entry refs) and are off in a period without them. tau_ff per period: 'zoh' holds
    the command over its period, 'foh' ramps from the previous command to this one (the command is
    the torque at the period's end). The motor reference inside a period is the cubic Hermite
    curve between the references at its start and end (linear extrapolation when the end one is
    not known). servo_update 'stage': the PD acts at every integrator stage (a servo much faster
    than the command period); 'period': it is computed from the state at the period's start and
    held (a digital servo at the command rate). Gains 0: pure feedforward, the paper's case.
    The brake locks the motor shafts (see brake()).
    """

    def __init__(self, p: RobotParams, period: float = 1e-3, substeps: int = 10,
                 hold: str = "zoh", torque_limit: float | None = None, c_motor: float = 0.0,
                 c_link: float = 0.0, kp=(0.0, 0.0), kd=(0.0, 0.0), servo_update: str = "stage",
                 drive: DriveParams | None = None, kp_link=(0.0, 0.0), kd_link=(0.0, 0.0)):
        _check_positive("period", period, "s")
        if not isinstance(substeps, (int, np.integer)) or substeps < 1:
            raise ValueError(f"substeps = {substeps!r} is invalid: must be an integer >= 1")
        if hold not in HOLDS:
            raise ValueError(f"hold = {hold!r} is invalid: must be one of {HOLDS}")
        if servo_update not in SERVO_UPDATES:
            raise ValueError(f"servo_update = {servo_update!r} is "
                             f"invalid: must be one of {SERVO_UPDATES}")
        for name, v in (("c_motor", c_motor), ("c_link", c_link)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} = {v!r} is invalid: must be "
                                 f"a finite number >= 0 (N m s/rad)")
        drive = drive or DriveParams()
        if p.rigid and not drive.linear:
            raise ValueError("harmonic-drive effects need flexible joints (finite robot.k)")
        check_kinematic_error(drive, p.n)
        self.p = p
        self.drive = drive
        self.prm = pack(p, c_motor, c_link, drive)
        self.torque_limit = self.kp = self.kd = self.kp_link = self.kd_link = None  # set below
        self.set_torque_limit(torque_limit)
        self.servo_update = servo_update
        self.set_gains(kp, kd, kp_link, kd_link)
        self.period = float(period)
        self.substeps = int(substeps)
        self.h = self.period / self.substeps
        self.hold = hold
        self.y = np.zeros(N_STATE)
        self.t = 0.0
        self.last_tau = np.zeros(2)
        self.applied = np.zeros(2)
        self.saturated_periods = 0
        self.max_demand = 0.0
        self._out = np.empty(len(OUT_NAMES))
        self._acc = np.empty(4)
        self._U = np.zeros((2 * self.substeps + 1, N_INPUT))
        self._zero8 = np.zeros(8)
        self._u0 = np.zeros(N_INPUT)          # inputs at the period start (period update)
        self.rebase_pending = True
        self._warm_up()

    def _warm_up(self):
        """Load the compiled kernels now, not in the first control period (a real-time loop must
        not pay milliseconds of dispatch there)."""
        y = np.zeros(N_STATE)
        fill_inputs(self._U, self.last_tau, self.last_tau, False, self._zero8, self._zero8, False,
                    self.period)
        integrate(self.prm, y, self.h, 1, self._U, self._acc)

    def set_gains(self, kp, kd, kp_link=None, kd_link=None):
        """Drive gains per motor (N m/rad, N m s/rad; link gains per rad of motor-side link
        error); None keeps a link gain; may change between periods."""
        kp = np.array(_check_gains("kp", kp, "N m/rad"))
        kd = np.array(_check_gains("kd", kd, "N m s/rad"))
        kpl = self.kp_link if kp_link is None else np.array(_check_gains("kp_link", kp_link,
                                                                         "N m/rad"))
        kdl = self.kd_link if kd_link is None else np.array(_check_gains("kd_link", kd_link,
                                                                         "N m s/rad"))
        self.kp, self.kd, self.kp_link, self.kd_link = kp, kd, kpl, kdl
        self._servo_on = bool(kp.any() or kd.any() or kpl.any() or kdl.any())
        stage = self.servo_update == "stage"
        self.prm[KP1_:KP2_ + 1] = self.kp if stage else 0.0
        self.prm[KD1_:KD2_ + 1] = self.kd if stage else 0.0
        for j in range(2):
            o = D0_ + NJ * j
            self.prm[o + DKPL_] = self.kp_link[j] if stage else 0.0
            self.prm[o + DKDL_] = self.kd_link[j] if stage else 0.0

    def set_torque_limit(self, torque_limit: float | None):
        if torque_limit is not None and not (torque_limit > 0):
            raise ValueError(f"torque_limit = {torque_limit!r} is "
                             f"invalid: must be > 0 N m or None")
        self.torque_limit = torque_limit
        self.prm[TLIM_] = torque_limit or 0.0

    @property
    def servo_on(self) -> bool:
        """Any drive gain is non-zero (the references are used); kept by set_gains, since the
        lockstep loop asks every period."""
        return self._servo_on

    @property
    def braked(self) -> bool:
        return self.prm[BRAKE_] > 0.5

    def brake(self):
        """Engage the motor brakes: the motor shafts stop at once and stay locked, the drive
        torque is off. Flexible joints: the links swing on the springs about the locked motors;
        rigid joints: the links stop too. The kinetic energy that stops is counted as dissipated
        (y[9]), so the energy balance keeps holding."""
        if self.braked:
            return
        o = self.joint_outputs()
        if self.p.rigid:
            self.y[9] += o["T_links"] + o["T_motors"]
            self.y[2:4] = 0.0
        else:
            self.y[9] += o["T_motors"]
        self.y[6:8] = 0.0
        self.prm[BRAKE_] = 1.0
        self.last_tau = np.zeros(2)

    def release(self):
        """Release the motor brakes: the motors move again from rest (locked until now)."""
        self.prm[BRAKE_] = 0.0

    def reset_at_rest(self, x: float, y: float, t: float = 0.0):
        """C at (x, y) in the working mode (its assembly mode follows from C), at rest, springs
        unloaded: the deflection q_d + q_a/n - eps(q_a) is 0, so q_a = -n q_d without a
        kinematic error and q_a = -n (q_d - A sin(2 q_a + phi)) with one (fixed point: it
        contracts by 2 n A)."""
        q1, q2 = ik(self.p, x, y)
        qa = [_unloaded(self.p.n, q, self.drive.kinematic_error[i],
                        self.drive.kinematic_error_phase[i]) for i, q in enumerate((q1, q2))]
        self.set_state([x, y, 0.0, 0.0, qa[0], qa[1], 0.0, 0.0], t)

    def reset_from_joints(self, q1: float, q2: float, assembly: str, t: float = 0.0):
        """Link angles (q_1, q_2) in assembly mode 'left'/'right', at rest, springs unloaded."""
        x, y = dk(self.p, q1, q2, assembly)
        self.reset_at_rest(x, y, t)

    def set_state(self, state, t: float = 0.0):
        """Full state [x, y, xd, yd, q_a1, q_a2, qd_a1, qd_a2] (m, m/s, rad, rad/s)."""
        s = np.asarray(state, dtype=float)
        if s.shape != (8,) or not np.isfinite(s).all():
            raise ValueError(f"state {state!r} is invalid: need 8 finite numbers "
                             "[x, y, xd, yd, q_a1, q_a2, qd_a1, qd_a2]")
        ik(self.p, s[0], s[1])
        y = np.zeros(N_STATE)
        y[:8] = s
        self.y = y
        self._sync_rigid()
        self.t = float(t)
        self.last_tau = np.zeros(2)
        for j in range(2):
            self.prm[D0_ + NJ * j + DQO_] = 0.0
        self.rebase_pending = True

    def rebase(self, ref) -> np.ndarray:
        """Re-base the motor references at the drive's start (the first period with a reference
        after a reset): each is offset by the motor's distance from it, up to the span of its
        joint's transmission error, 2 n A (rad). This is the motor encoder homed against the
        link encoder at rest: a model that does not know the kinematic error (or knows it only
        approximately) believes the motor at rest at -n q_d, where the unloaded spring holds it
        at -n (q_d - eps); the drive starts from where it stands, with no kick. Without a
        kinematic error the offset is 0. Returns the offsets (rad)."""
        self.rebase_pending = False
        off = np.zeros(2)
        if not self.p.rigid:
            for j in range(2):
                span = 2.0 * self.p.n * self.drive.kinematic_error[j]
                off[j] = min(span, max(-span, self.y[4 + j] - ref[j]))
                self.prm[D0_ + NJ * j + DQO_] = off[j]
        return off

    def _sync_rigid(self):
        if self.p.rigid:
            o = self.joint_outputs()
            self.y[4:8] = [-self.p.n * o["q1"], -self.p.n * o["q2"], -self.p.n * o["qd1"],
                           -self.p.n * o["qd2"]]

    def joint_outputs(self, y=None) -> dict:
        st = outputs(self.prm, self.y if y is None else y, self._out)
        if st != 0:
            raise PlantError(f"t = {self.t:.6f} s: {STATUS[st]}; state {self.y[:8].tolist()}")
        return dict(zip(OUT_NAMES, self._out.tolist()))

    def spring_torques(self, o=None):
        """Transmission torque on each actuated link, -(T(e) + z) (N m; -k (q_d + q_a/n) for the
        paper's springs); NaN with rigid joints."""
        o = self.joint_outputs() if o is None else o
        return (o["spring1"], o["spring2"])

    def energy(self) -> float:
        o = self.joint_outputs()
        return o["T_links"] + o["V_springs"] + o["T_motors"]

    @staticmethod
    def _check_tau(tau, what="torque"):
        a = np.asarray(tau, dtype=float)
        if not np.isfinite(a).all():
            raise ValueError(f"{what} {np.asarray(tau).tolist()} "
                             f"rejected: torques must be finite (N m)")
        return a

    def step(self, command, ref=None, ref_next=None):
        """Advance one control period: feedforward command (tau_1, tau_2) in N m held per
        self.hold; ref = [q_a1, q_a2, qd_a1, qd_a2] (motor reference), optionally followed by
        [q_d1, q_d2, qd_d1, qd_d2] (link reference, for the link law), at the period's start
        (rad, rad/s), ref_next the same at its end (None: extrapolated)."""
        cmd = self._check_tau(command, "command")
        if cmd.shape != (2,):
            raise ValueError(f"command {command!r} rejected: need two torques (motor_1, motor_2)")
        r = None if ref is None else self._check_ref(ref)
        link = ref is not None and len(ref) == 8
        rn = None if ref_next is None else self._check_ref(ref_next)
        if rn is not None and link and len(ref_next) != 8:
            rn = None
        self.step_checked(cmd, r, rn, link)

    def step_checked(self, cmd, r=None, rn=None, link=False):
        """step() on checked float arrays: cmd (2,), r and rn (8,) or None, link: r has a link
        reference."""
        servo = r is not None
        if r is None:
            r = self._zero8
        elif self.rebase_pending:
            self.rebase(r)
        has_next = rn is not None
        if not has_next:
            rn = self._zero8
        y = self.y.copy()
        if self.servo_update == "period" and servo and not self.braked:
            U = self._U
            fill_inputs(U, self.last_tau, cmd, self.hold == "foh", r, rn, has_next, self.period)
            qa, wa, q, w = self._drive_state()
            u = self._u0
            u[2:] = r
            for i in range(2):          # the servo's PD from the period's start, held over it
                U[:, i] += motor_pd(self.kp[i], self.kd[i], u, i, qa[i], wa[i],
                                    self.prm[D0_ + NJ * i + DQO_])
                if link:
                    U[:, i] -= self.p.n * link_pd(self.kp_link[i], self.kd_link[i], u, i, q[i],
                                                  w[i])
            st, i = advance(self.prm, y, self.h, self.substeps, U, self._acc, servo, link)
        else:
            st, i = period_step(self.prm, y, self.h, self.substeps, self._U, self._acc,
                                self.last_tau, cmd, self.hold == "foh", r, rn, has_next,
                                self.period, servo, link)
        self._finish(y, st, i)
        self.last_tau = cmd

    def _check_ref(self, ref):
        r = self._check_tau(ref, "reference")
        if r.shape not in ((4,), (8,)):
            raise ValueError(f"reference {ref!r} rejected: need [q_a1, q_a2, qd_a1, qd_a2] "
                             f"(motor), optionally then [q_d1, q_d2, qd_d1, qd_d2] (link)")
        if r.shape == (4,):
            r = np.concatenate([r, np.zeros(4)])
        return r

    def _drive_state(self):
        """Motor angles and rates, link angles and rates (the encoders on both sides)."""
        o = self.joint_outputs()
        q = np.array([o["q1"], o["q2"]])
        w = np.array([o["qd1"], o["qd2"]])
        if self.p.rigid:
            return -self.p.n * q, -self.p.n * w, q, w
        return self.y[4:6].copy(), self.y[6:8].copy(), q, w

    def step_function(self, torque_of_t):
        """Advance one period with the torque evaluated at every RK4 stage instant:
        torque_of_t(t_array) -> array (len(t), 2); no servo reference."""
        ts = self.t + np.arange(2 * self.substeps + 1) * (self.h / 2.0)
        taus = self._check_tau(torque_of_t(ts)).reshape(len(ts), 2)
        U = self._U
        U[:, 0:2] = taus
        U[:, 2:] = 0.0
        self._advance(U, False)
        self.last_tau = taus[-1].copy()

    def _advance(self, U, servo, link=False):
        y = self.y.copy()
        st, i = advance(self.prm, y, self.h, self.substeps, U, self._acc, servo, link)
        self._finish(y, st, i)

    def _finish(self, y, st, i):
        """Take the state integrated over a period (or raise where it stopped)."""
        if st != 0:
            bad_t = self.t + i * self.h
            self.y = y
            raise PlantError(f"simulation stopped at t = {bad_t:.6f} s: {STATUS[st]}; state "
                             f"[x, y, xd, yd, q_a1, q_a2, qd_a1, qd_a2] = "
                             f"{[round(v, 9) for v in y[:8].tolist()]}")
        self.y = y
        if self.p.rigid:
            self._sync_rigid()
        acc = self._acc
        self.applied = acc[:2].copy()
        if acc[3] > self.max_demand:
            self.max_demand = float(acc[3])
        if acc[2]:
            self.saturated_periods += int(acc[2])
        self.t += self.period

    def assembly_mode(self) -> str:
        return assembly_mode(self.p, self.y[0], self.y[1])
