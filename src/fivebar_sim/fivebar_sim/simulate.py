"""Offline runs of the plant: a plan's feedforward (or any torque history) open loop.

Commands per control period: fivebar_dynamics.feedforward.period_commands (zero-order hold: the
period's mean torque; first-order hold: the torque at the period's end), as the dynamics node
sends them. `exact` evaluates the feedforward at every integrator stage instead.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fivebar_dynamics.feedforward import feedforward, period_commands, torque_along
from fivebar_dynamics.params import RobotParams

from . import metrics
from .plant import OUT_NAMES, Plant

CONTROLS = ("feedforward", "none")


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

    def column(self, name):
        return self.out[:, OUT_NAMES.index(name)]


def simulate(p: RobotParams, plan, cfg: SimConfig, torque_of_t=None, progress=None) -> SimResult:
    """Run the plant from rest at the plan's start; torque_of_t overrides the feedforward."""
    if cfg.control not in CONTROLS:
        raise ValueError(f"control = {cfg.control!r} is invalid: must be one of {CONTROLS}")
    plant = Plant(p, cfg.period, cfg.substeps, cfg.hold, cfg.torque_limit, cfg.c_motor, cfg.c_link)
    duration = cfg.duration if cfg.duration is not None else plan.T
    if not (duration > 0 and math.isfinite(duration)):
        raise ValueError(f"duration = {duration!r} is invalid: must be > 0 s")
    n = int(round(duration / cfg.period))
    if torque_of_t is None:
        if cfg.control == "feedforward":
            def torque_of_t(ts):
                return plan_torque(p, plan, ts)
        else:
            def torque_of_t(ts):
                return np.zeros((np.size(ts), 2))
    plant.reset_at_rest(*plan.spec.start)
    t = np.arange(n + 1) * cfg.period
    y = np.empty((n + 1, len(plant.y)))
    out = np.empty((n + 1, len(OUT_NAMES)))
    y[0] = plant.y
    out[0] = list(plant.joint_outputs().values())
    if cfg.exact:
        stage = np.arange(2 * cfg.substeps + 1) * (cfg.period / cfg.substeps / 2)
        table = torque_of_t((t[:-1, None] + stage[None, :]).ravel()).reshape(n, len(stage), 2)
        applied = table[:, 0, :]
    else:
        applied = period_commands(torque_of_t, t[:-1], cfg.period, cfg.hold)
    tick = max(1, n // 100)
    for k in range(n):
        if cfg.exact:
            plant.step_function(lambda ts, k=k: table[k])
        else:
            plant.step(applied[k])
        y[k + 1] = plant.y
        out[k + 1] = list(plant.joint_outputs().values())
        if progress is not None and (k + 1) % tick == 0:
            progress(k + 1, n)
    C_plan = q_plan = qa_plan = None
    if plan is not None:
        tc = plan.plan_time(t)
        ff = feedforward(p, plan, tc)
        c = plan.c_jet(tc, 0)
        C_plan = np.column_stack([c[0][0], c[1][0]])
        q_plan = ff.q[0].T
        qa_plan = ff.qa[0].T
    cr = plan.crossings[0].t_s if plan is not None and plan.crossings else None
    res = SimResult(cfg, t, y, out, applied, C_plan, q_plan, qa_plan, plant.saturated_periods,
                    plant.max_demand, cr)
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
