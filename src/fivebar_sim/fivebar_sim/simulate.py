"""Offline runs of the plant: a plan's feedforward (or any torque history), open loop or with
the drives' feedback, on a plant that may differ from the model.

Commands per control period: the dynamics node's command table (command_table: per period the
torque by fivebar_dynamics.feedforward.period_commands, zero-order hold: the period's mean;
first-order hold: the torque at the period's end; the motor and link references at the period's
start), applied as the drives apply them (Plant.step with the next period's reference). `exact`
evaluates the feedforward at every integrator stage instead (open loop).

Controllers (Gains; each drive, joint by joint, no Jacobian inverted, so each is defined through
a type 2 singularity):
  ff    the paper's pure feedforward: tau = tau_ff
  pd    feedforward + PD on the motor angle (motor encoder): + kp (q_a,ref - q_a)
        + kd (qd_a,ref - qd_a)
  link  pd + PD on the link angle (output encoder), in motor coordinates:
        - n [kp_link (q_d,ref - q_d) + kd_link (qd_d,ref - qd_d)]
The model (feedforward) and the plant are separate: `plant` robot parameters and `cfg.drive`
(the plant's drives) against `p` and `cfg.model_drive` (what the feedforward knows).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fivebar_common.limits import SUBSTEPS_MAX, check_period_grid
from fivebar_dynamics.feedforward import command_table, feedforward, period_commands, torque_along
from fivebar_dynamics.harmonic_drive import DriveParams
from fivebar_dynamics.params import RobotParams

from . import metrics
from .plant import Plant
from .plant_kernels import OUT_NAMES

CONTROLS = ("feedforward", "none")
CONTROLLERS = ("ff", "pd", "link")          # the keys of GAINS


@dataclass(frozen=True)
class Gains:
    """Drive gains per joint: motor PD (N m/rad, N m s/rad) and link PD (N m per rad of link
    error in motor coordinates, -n (q_d,ref - q_d); N m s/rad likewise)."""

    kp: tuple = (0.0, 0.0)
    kd: tuple = (0.0, 0.0)
    kp_link: tuple = (0.0, 0.0)
    kd_link: tuple = (0.0, 0.0)

    @property
    def servo(self) -> bool:
        return any(v != 0 for g in (self.kp, self.kd, self.kp_link, self.kd_link) for v in g)

    @property
    def link(self) -> bool:
        return any(v != 0 for g in (self.kp_link, self.kd_link) for v in g)

    def to_dict(self) -> dict:
        return {k: list(getattr(self, k)) for k in ("kp", "kd", "kp_link", "kd_link")}


# Recommended gains (README, config/suite.yaml): see docs/robustness.md for how they were chosen.
GAINS = {"ff": Gains(),
         "pd": Gains(kp=(20000.0, 20000.0), kd=(50.0, 50.0)),
         "link": Gains(kp=(20000.0, 20000.0), kd=(50.0, 50.0), kp_link=(320000.0, 320000.0),
                       kd_link=(1600.0, 1600.0))}


@dataclass
class SimConfig:
    period: float = 1e-3
    substeps: int = 10
    hold: str = "zoh"
    torque_limit: float | None = None
    c_motor: float = 0.0
    c_link: float = 0.0
    control: str = "feedforward"
    exact: bool = False
    duration: float | None = None
    gains: Gains = Gains()
    drive: DriveParams | None = None          # the plant's drives (None: the paper's springs)
    model_drive: DriveParams | None = None    # the drives the feedforward knows


def table_refs(table) -> np.ndarray:
    """Per table row the drive reference [q_a1, q_a2, qd_a1, qd_a2, q_d1, q_d2, qd_d1, qd_d2]."""
    return np.hstack([table.qa, table.qad, table.q, table.qd])


def stage_inputs(table, hold: str, substeps: int, period: float) -> np.ndarray:
    """The drive inputs at the stage instants of every period of a command table (n, 2 substeps
    + 1, N_INPUT): what Plant.step builds period by period, for one compiled call over a run."""
    from .plant_kernels import N_INPUT, fill_inputs
    refs = table_refs(table)
    n = table.n
    U_all = np.empty((n, 2 * substeps + 1, N_INPUT))
    prev = np.zeros(2)
    for k in range(n):
        fill_inputs(U_all[k], prev, table.cmd[k], hold == "foh", refs[k], refs[k + 1], True,
                    period)
        prev = table.cmd[k]
    return U_all


def make_plant(p_plant: RobotParams, cfg: SimConfig) -> Plant:
    g = cfg.gains
    return Plant(p_plant, cfg.period, cfg.substeps, cfg.hold, cfg.torque_limit, cfg.c_motor,
                 cfg.c_link, g.kp, g.kd, drive=cfg.drive, kp_link=g.kp_link, kd_link=g.kd_link)


def plan_torque(p, plan, t):
    """Feedforward torques (N, 2) at times t along a plan, held at rest outside [0, T]."""
    return torque_along(p, plan, t)


def csv_torque(path):
    """Torque history from a CSV with columns t, tau1, tau2: linear in between, held outside."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    names = data.dtype.names or ()
    for need in ("t", "tau1", "tau2"):
        if need not in names:
            raise ValueError(f"torque CSV {path} needs columns t, "
                             f"tau1, tau2 (has {', '.join(names)})")
    t = np.atleast_1d(data["t"])
    tau = np.column_stack([np.atleast_1d(data["tau1"]), np.atleast_1d(data["tau2"])])
    if len(t) < 2 or np.any(np.diff(t) <= 0) or not np.isfinite(tau).all():
        raise ValueError(f"torque CSV {path}: need >= 2 rows, increasing t and finite torques")

    def torque_of_t(ts):
        ts = np.asarray(ts, dtype=float)
        return np.column_stack([np.interp(ts, t, tau[:, 0]), np.interp(ts, t, tau[:, 1])])

    return torque_of_t, float(t[-1])


@dataclass
class SimResult:
    config: SimConfig
    t: np.ndarray
    y: np.ndarray
    out: np.ndarray
    tau: np.ndarray
    C_plan: np.ndarray | None
    q_plan: np.ndarray | None
    qa_plan: np.ndarray | None
    saturated_periods: int
    max_demand: float
    crossing_time: float | None
    summary: dict = field(default_factory=dict)
    motor_torque: np.ndarray | None = None     # per period: the mean torque the drives applied

    def column(self, name):
        return self.out[:, OUT_NAMES.index(name)]


def simulate(p: RobotParams, plan, cfg: SimConfig, torque_of_t=None, progress=None,
             plant: RobotParams | None = None) -> SimResult:
    """Run the plant from rest at the plan's start; torque_of_t overrides the feedforward (open
    loop). p: the model (feedforward); plant: the plant's robot parameters (default p)."""
    if cfg.control not in CONTROLS:
        raise ValueError(f"control = {cfg.control!r} is invalid: must be one of {CONTROLS}")
    if torque_of_t is not None and cfg.gains.servo:
        raise ValueError("a torque history is applied open loop: no drive gains with it")
    duration = cfg.duration if cfg.duration is not None else plan.T
    if not (duration > 0 and math.isfinite(duration)):
        raise ValueError(f"duration = {duration!r} is invalid: must be > 0 s")
    n = check_period_grid(cfg.period, duration)
    if not (isinstance(cfg.substeps, int) and 1 <= cfg.substeps <= SUBSTEPS_MAX):
        raise ValueError(f"substeps = {cfg.substeps!r} is invalid: must be an integer in "
                         f"[1, {SUBSTEPS_MAX}]")
    plant = make_plant(p if plant is None else plant, cfg)
    table = refs = None
    if torque_of_t is None:
        if cfg.control == "feedforward":
            if not cfg.exact:
                table = command_table(p, plan, cfg.period, cfg.hold, drive=cfg.model_drive)
                refs = table_refs(table)

            def torque_of_t(ts):
                return torque_along(p, plan, ts, drive=cfg.model_drive)
        else:
            def torque_of_t(ts):
                return np.zeros((np.size(ts), 2))
    if cfg.gains.servo and refs is None:
        raise ValueError("drive gains need the plan's references: control 'feedforward', "
                         "not exact")
    plant.reset_at_rest(*plan.spec.start)
    t = np.arange(n + 1) * cfg.period
    y = np.empty((n + 1, len(plant.y)))
    out = np.empty((n + 1, len(OUT_NAMES)))
    y[0] = plant.y
    out[0] = list(plant.joint_outputs().values())
    if cfg.exact:
        stage = np.arange(2 * cfg.substeps + 1) * (cfg.period / cfg.substeps / 2)
        stages = torque_of_t((t[:-1, None] + stage[None, :]).ravel()).reshape(n, len(stage), 2)
        applied = stages[:, 0, :]
    elif table is not None:
        applied = table.cmd[np.minimum(np.arange(n), table.n)]
    else:
        applied = period_commands(torque_of_t, t[:-1], cfg.period, cfg.hold)
    motor = np.empty((n, 2))
    tick = max(1, n // 100)
    for k in range(n):
        if cfg.exact:
            plant.step_function(lambda ts, k=k: stages[k])
        elif cfg.gains.servo:
            plant.step(applied[k], refs[min(k, table.n)], refs[min(k + 1, table.n)])
        else:
            plant.step(applied[k])
        y[k + 1] = plant.y
        motor[k] = plant.applied
        out[k + 1] = list(plant.joint_outputs().values())
        if progress is not None and (k + 1) % tick == 0:
            progress(k + 1, n)
    C_plan = q_plan = qa_plan = None
    if plan is not None:
        tc = plan.plan_time(t)
        ff = feedforward(p, plan, tc, drive=cfg.model_drive)
        c = plan.c_jet(tc, 0)
        C_plan = np.column_stack([c[0][0], c[1][0]])
        q_plan = ff.q[0].T
        qa_plan = ff.qa[0].T
    cr = plan.crossings[0].t_s if plan is not None and plan.crossings else None
    res = SimResult(cfg, t, y, out, applied, C_plan, q_plan, qa_plan, plant.saturated_periods,
                    plant.max_demand, cr, motor_torque=motor)
    res.summary = summarize(p, res, plan)
    return res


def _applied(res: SimResult):
    lim = res.config.torque_limit
    return res.tau if lim is None else np.clip(res.tau, -lim, lim)


def summarize(p, res: SimResult, plan) -> dict:
    """Energy balance and peaks over the whole run; tracking, goal and assembly modes over the plan
    (metrics.py, as for a recorded run)."""
    t, y = res.t, res.y
    E = res.column("T_links") + res.column("V_springs") + res.column("T_motors")
    s = {
        "duration": float(t[-1]), "periods": len(t) - 1, "period": res.config.period,
        "substeps": res.config.substeps, "hold": res.config.hold, "exact": res.config.exact,
        "peak_tau": np.max(np.abs(_applied(res)), axis=0).tolist(),
        "energy_balance_rel": metrics.energy_balance(E, y[:, 8] - y[:, 9]),
        "work_J": float(y[-1, 8]),
        "saturated_periods": res.saturated_periods,
        "max_torque_demand": res.max_demand,
        "torque_limit": res.config.torque_limit,
    }
    kappa2 = res.column("kappa2")
    if res.C_plan is None:
        s.update(metrics.assembly(kappa2), final_C=y[-1, :2].tolist())
    else:
        during = metrics.plan_mask(t, 0.0, plan.T)
        s.update(metrics.tracking(t[during], y[during, :2], res.C_plan[during], plan.spec.goal,
                                  res.crossing_time))
        s.update(metrics.assembly(kappa2[during]))
        later = metrics.after_mask(t, 0.0, plan.T)
        s.update(metrics.after_plan(t[later], y[later, :2], y[during, :2][-1]))
        q = np.column_stack([res.column("q1"), res.column("q2")])
        s["link_error_max"] = float(np.max(np.abs(q - res.q_plan)[during]))
        s["motor_error_max"] = float(np.max(np.abs(y[:, 4:6] - res.qa_plan)[during]))
    return s
