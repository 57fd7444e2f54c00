"""Robustness study: Monte Carlo over the plant's parameters, each controller on the same samples.

The model (robot parameters p, the drives' invertible part) and the plan are fixed: the
dynamics node's command table is computed once. Each sample draws a plant: every link mass and
inertia, the motor inertia I_a, each joint's stiffness level and (optionally) friction level
scaled by independent uniform factors in [1 - s, 1 + s], and the kinematic error's phase of each
drive uniform in [0, 2 pi). Each run integrates the whole plan in one compiled call
(plant_kernels.run_periods), exactly what Plant.step does period by period in the suite.

The sweep is a map over chunks of samples: local worker processes (concurrent.futures) or an
existing Dask distributed cluster (a Client); seeded, so both give the same numbers.
"""
from __future__ import annotations

import dataclasses
import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from fivebar_dynamics.harmonic_drive import DriveParams
from fivebar_dynamics.params import RobotParams

from . import metrics
from .plant_kernels import STATUS, run_periods
from .simulate import GAINS, Gains, SimConfig, command_table, make_plant, stage_inputs

GOAL_TOLERANCE = 1e-4      # m: the study's goal counts as reached within 0.1 mm
FEEDFORWARD_TOLERANCE = 0.02   # an identified feedforward within 2 % (rms) of the true one
SPREAD_KEYS = ("mass", "inertia", "motor", "stiffness", "friction")
DEFAULT_SPREAD = {"mass": 0.1, "inertia": 0.1, "motor": 0.1, "stiffness": 0.2}


def parameter_names(spread: dict, drive: DriveParams) -> list:
    """The drawn quantities, in the order of a sample's row."""
    names = ["m1", "m2", "m3", "m4", "I1", "I2", "I3", "I4", "I_a", "stiffness_1", "stiffness_2"]
    if spread.get("friction", 0.0) > 0:
        names += ["friction_1", "friction_2"]
    if any(a > 0 for a in drive.kinematic_error):
        names += ["kinematic_phase_1", "kinematic_phase_2"]
    return names


def check_spread(spread: dict) -> dict:
    out = {}
    for k, v in spread.items():
        if k not in SPREAD_KEYS:
            raise ValueError(f"spread '{k}' is unknown: valid keys {', '.join(SPREAD_KEYS)}")
        if not (isinstance(v, (int, float)) and 0.0 <= v < 1.0):
            raise ValueError(f"spread {k} = {v!r} is invalid: must lie in [0, 1)")
        out[k] = float(v)
    return out


def draw(spread: dict, drive: DriveParams, samples: int, seed: int) -> tuple:
    """(names, rows): the factors (and phases) of each sample, seeded."""
    names = parameter_names(spread, drive)
    rng = np.random.default_rng(seed)
    rows = np.empty((samples, len(names)))
    group = {"m": "mass", "I": "inertia", "s": "stiffness", "f": "friction"}
    for j, name in enumerate(names):
        if name.startswith("kinematic_phase"):
            rows[:, j] = rng.uniform(0.0, 2.0 * math.pi, samples)
            continue
        s = spread.get("motor" if name == "I_a" else group[name[0]], 0.0)
        rows[:, j] = rng.uniform(1.0 - s, 1.0 + s, samples)
    return names, rows


def plant_of(p: RobotParams, drive: DriveParams, names, row) -> tuple:
    """The sample's robot parameters and drives."""
    v = dict(zip(names, row))
    scaled = ("m1", "m2", "m3", "m4", "I1", "I2", "I3", "I4", "I_a")
    rp = p.replace(**{k: getattr(p, k) * v[k] for k in scaled})
    kw = {"stiffness_scale": tuple(drive.stiffness_scale[i] * v[f"stiffness_{i + 1}"]
                                   for i in range(2))}
    if "friction_1" in v:
        f = (v["friction_1"], v["friction_2"])
        for name in ("coulomb", "stribeck", "viscous"):
            kw[name] = tuple(getattr(drive, name)[i] * f[i] for i in range(2))
    if "kinematic_phase_1" in v:
        kw["kinematic_error_phase"] = (v["kinematic_phase_1"], v["kinematic_phase_2"])
    return rp, drive.replace(**kw)


@dataclass
class Job:
    """What every run of a study shares: the command table as stage inputs, the plan's C."""

    p: RobotParams
    drive: DriveParams
    cfg: SimConfig
    names: list
    gains: dict
    U_all: np.ndarray
    C_plan: np.ndarray
    goal: tuple
    start: tuple
    planned: dict              # metrics.assembly of the plan: modes and type 2 crossings
    tau_ff: np.ndarray | None = None   # (n + 1, 2) the model's feedforward torques at t_k


def prepare(p: RobotParams, plan, drive: DriveParams, controllers, spread: dict,
            gains: dict | None = None, period: float = 1e-3, substeps: int = 10,
            hold: str = "zoh", torque_limit: float | None = None) -> Job:
    """The study's shared inputs; the feedforward knows drive.model_part() (not the hysteresis
    and lost motion, the kinematic error only where it is known), the plants have `drive` with
    the sample's factors and motors saturated at torque_limit (N m, None: none)."""
    given = gains or {}
    gains = {c: given[c] if c in given else GAINS[c] for c in controllers}
    model_drive = drive.model_part()
    cfg = SimConfig(period=period, substeps=substeps, hold=hold, model_drive=model_drive,
                    torque_limit=torque_limit)
    table = command_table(p, plan, period, hold, drive=model_drive)
    U_all = stage_inputs(table, hold, substeps, period)
    return Job(p=p, drive=drive, cfg=cfg, names=parameter_names(spread, drive), gains=gains,
               U_all=U_all, C_plan=table.C, goal=tuple(plan.spec.goal),
               start=tuple(plan.spec.start), planned=metrics.assembly(table.kappa2),
               tau_ff=table.tau)


def run_one(job: Job, p_plant: RobotParams, d_plant: DriveParams, gains: Gains) -> dict:
    """One plant, one controller: the study's metrics (C only at the period ends, as recorded)."""
    cfg = job.cfg
    plant = make_plant(p_plant, dataclasses.replace(cfg, gains=gains, drive=d_plant))
    plant.reset_at_rest(*job.start)
    plant.rebase(job.U_all[0, 0, 2:4])
    n = job.U_all.shape[0]
    C = np.full((n + 1, 2), np.nan)
    kappa2 = np.full(n + 1, np.nan)
    y = plant.y.copy()
    st, done, demand = run_periods(plant.prm, y, plant.h, plant.substeps, job.U_all, C, kappa2)
    lim = cfg.torque_limit
    peak = float(demand) if lim is None else min(float(demand), lim)
    saturated = lim is not None and demand > lim
    if st != 0:
        return {"ok": False, "stopped": f"t = {done * cfg.period:.4f} s: {STATUS[st]}",
                "crossed": False, "reached": False, "error_max": math.inf,
                "goal_distance": math.inf, "peak_torque": peak, "saturated": saturated}
    e = np.hypot(C[:, 0] - job.C_plan[:, 0], C[:, 1] - job.C_plan[:, 1])
    crossed = metrics.assembly(kappa2) == job.planned
    d = float(math.hypot(C[-1, 0] - job.goal[0], C[-1, 1] - job.goal[1]))
    return {"ok": True, "crossed": bool(crossed), "reached": bool(d < GOAL_TOLERANCE),
            "error_max": float(e.max()), "goal_distance": d, "peak_torque": peak,
            "saturated": saturated, "final_C": C[-1].tolist()}


@dataclass
class IdentifyJob:
    """A study in which each plant is first identified (fivebar_dynamics.identify) from the
    excitation read through the bench's encoders (Sensors.bench, seeded per sample), then the
    plan is solved and fed forward with the identified model: what a user with that machine
    would run. plan_for(spec, p) solves the plan (the planner's build_plan); law_for(spec, p,
    drive), where given, plans the law for the identified model and drive instead (the
    planner's planned_law), as that user would plan the crossing for the machine."""

    p: RobotParams
    drive: DriveParams
    controllers: list
    spread: dict
    excitation: object
    spec: object
    plan_for: object
    gains: dict
    torque_limit: float | None = None
    seed: int = 1
    law_for: object = None
    _inputs: np.ndarray | None = dataclasses.field(default=None, repr=False, compare=False)

    @property
    def names(self):
        return parameter_names(self.spread, self.drive)

    def excitation_inputs(self) -> np.ndarray:
        """The excitation's drive inputs under the nominal model: one for every plant."""
        if self._inputs is None:
            from .identification import excitation_inputs
            self._inputs = excitation_inputs(self.p, self.drive, self.excitation)
        return self._inputs


def _failed(why: str) -> dict:
    return {"ok": False, "stopped": why, "crossed": False, "reached": False,
            "error_max": math.inf, "goal_distance": math.inf, "peak_torque": math.nan,
            "saturated": False}


def run_identified(job: IdentifyJob, i: int, row) -> dict:
    """One plant: identified, then every controller with the identified model's plan and
    feedforward; "identification": the estimates against the plant's truth (relative error,
    z = error / standard error), the true plant's relative t_s . W_p on that plan, and the
    identified feedforward against the true plant's exact one (feedforward_errors)."""
    from fivebar_dynamics import identify as ident
    from fivebar_dynamics.trajectory import condition_residual

    from .identification import run_excitation
    from .sensors import Sensors
    p_true, d_true = plant_of(job.p, job.drive, job.names, row)
    try:
        rec = run_excitation(job.p, job.drive, job.excitation, p_true, d_true, GAINS["pd"],
                             Sensors.bench(job.seed * 100003 + i),
                             inputs=job.excitation_inputs())
        fit = ident.identify(job.p, job.drive, rec.signals(job.p, job.drive))
        rp, dp = ident.identified_model(fit)
        plan = (job.plan_for(job.spec, rp) if job.law_for is None
                else job.law_for(job.spec, rp, dp))
    except (ValueError, ArithmeticError, RuntimeError) as e:
        out = {c: _failed(f"not identified: {e}") for c in job.controllers}
        out["identification"] = {"identified": False, "error": str(e)}
        return out
    run = prepare(rp, plan, dp, job.controllers, job.spread, job.gains,
                  torque_limit=job.torque_limit)
    out = {c: run_one(run, p_true, d_true, g) for c, g in run.gains.items()}
    want = ident.layout(p_true, d_true, "kinematic_error_cos_1" in fit.names).nominal
    cond = [abs(condition_residual(p_true, plan, c.t_s)[1]) for c in plan.crossings]
    with np.errstate(divide="ignore", invalid="ignore"):
        out["identification"] = {
            "identified": True, "names": fit.names,
            "relative_error": (np.abs(fit.theta - want) / np.abs(want)).tolist(),
            "z": ((fit.theta - want) / fit.se).tolist(),
            "condition": max(cond) if cond else 0.0,
            **feedforward_errors(job, run, rp, dp, plan, p_true, d_true)}
    return out


def feedforward_errors(job, run, rp, dp, plan, p_true, d_true) -> dict:
    """The identified model's feedforward on its case D plan (run: its study inputs) against
    the true plant's exact one on its own (the same spec solved with its masses: each meets its
    own crossing condition, so both are finite over the whole plan), at the control periods,
    rms relative to the true one's rms: "feedforward_error" with everything the model feeds
    forward, "feedforward_error_invertible" without the lost motion and hysteresis that it
    follows along the plan."""
    from fivebar_dynamics.feedforward import feedforward
    own = job.plan_for(plan.spec, p_true)
    t = np.arange(len(run.tau_ff)) * run.cfg.period
    known = d_true.replace(kinematic_error_known=True, hysteresis_known=True)
    out = {}
    for key, hk in (("feedforward_error", True), ("feedforward_error_invertible", False)):
        mine = (run.tau_ff.T if hk else feedforward(
            rp, plan, plan.plan_time(t), drive=dp.replace(hysteresis_known=False)
            .model_part()).tau[0])
        true = feedforward(p_true, own, own.plan_time(t),
                           drive=known.replace(hysteresis_known=hk).model_part()).tau[0]
        out[key] = float(np.sqrt(np.mean((mine - true) ** 2)) / np.sqrt(np.mean(true ** 2)))
    return out


def run_chunk(job, rows) -> list:
    """Every controller on each sample of `rows` (index, factors)."""
    out = []
    if isinstance(job, IdentifyJob):
        from threadpoolctl import threadpool_limits
        with threadpool_limits(1):        # the workers are the parallelism (measured: 2
            for i, row in rows:           # workers of 2 BLAS threads each, 12x slower)
                out.append((i, run_identified(job, i, row)))
        return out
    for i, row in rows:
        rp, dp = plant_of(job.p, job.drive, job.names, row)
        out.append((i, {c: run_one(job, rp, dp, g) for c, g in job.gains.items()}))
    return out


def identification_summary(results) -> dict:
    """Over the samples of an IdentifyJob study: how many were identified, per parameter the
    fraction whose truth lies within 3 standard errors and the p50 / p95 relative error, and
    p50 / p95 of the crossing's condition and of the feedforward's errors (with the fraction
    within FEEDFORWARD_TOLERANCE); the samples refused with the reason."""
    ok = [r["identification"] for r in results if r["identification"]["identified"]]
    out = {"samples": len(results), "identified": len(ok),
           "refused": [{"sample": k, "error": r["identification"]["error"]}
                       for k, r in enumerate(results) if not r["identification"]["identified"]]}
    if not ok:
        return out
    rel = np.array([x["relative_error"] for x in ok])
    z = np.array([x["z"] for x in ok])
    out["parameters"] = [{"name": n, "within_3_se": float(np.mean(np.abs(z[:, j]) <= 3.0)),
                          "relative_error_p50": float(np.percentile(rel[:, j], 50)),
                          "relative_error_p95": float(np.percentile(rel[:, j], 95))}
                         for j, n in enumerate(ok[0]["names"])]
    for key in ("condition", "feedforward_error", "feedforward_error_invertible"):
        v = np.array([x[key] for x in ok])
        out[f"{key}_p50"] = float(np.percentile(v, 50))
        out[f"{key}_p95"] = float(np.percentile(v, 95))
        if key != "condition":
            out[f"{key}_within_2_percent"] = float(np.mean(v <= FEEDFORWARD_TOLERANCE))
    return out


_JOB = None


def _init_worker(job):
    global _JOB
    _JOB = job


def _run_local_chunk(rows):
    return run_chunk(_JOB, rows)


def chunks_of(rows, size: int):
    idx = list(enumerate(rows))
    return [idx[i:i + size] for i in range(0, len(idx), size)]


def run_study(job: Job, rows, workers: int | None = None, client=None, chunk: int = 25,
              progress=None) -> list:
    """Results per sample (a dict per controller), in sample order. client: a
    dask.distributed Client (the job is scattered to its workers once); else `workers` local
    processes (None: one per core; 1: in this process)."""
    parts = chunks_of(rows, chunk)
    results = []

    def done(res):
        results.extend(res)
        if progress is not None:
            progress(len(results), len(rows))

    if client is not None:
        from dask.distributed import as_completed
        remote = client.scatter(job, broadcast=True)
        futures = client.map(run_chunk, [remote] * len(parts), parts, pure=False)
        for fut in as_completed(futures):
            done(fut.result())
    else:
        workers = workers or os.cpu_count() or 1
        if workers == 1:
            for part in parts:
                done(run_chunk(job, part))
        else:
            with ProcessPoolExecutor(workers, initializer=_init_worker,
                                     initargs=(job,)) as ex:
                for res in ex.map(_run_local_chunk, parts):
                    done(res)
    results.sort(key=lambda r: r[0])
    return [r for _, r in results]


def summary(results, controllers) -> dict:
    """Per controller: fractions crossed as planned and reached (0.1 mm), tracking error
    p50/p95/max (a plant that stopped, or was not identified, counts as inf; the _ran maxima
    are over the others), peak motor torque (at any integrator stage, after the limit)
    p50/max, the fraction of runs whose torque demand met the limit, plants that stopped."""
    out = {}
    for c in controllers:
        r = [res[c] for res in results]
        e = np.array([x["error_max"] for x in r])
        pk = np.array([x["peak_torque"] for x in r])
        pk = pk[np.isfinite(pk)] if np.isfinite(pk).any() else np.zeros(1)
        out[c] = {"samples": len(r),
                  "crossed_as_planned": float(np.mean([x["crossed"] for x in r])),
                  "reached_goal": float(np.mean([x["reached"] for x in r])),
                  "crossed_and_reached": float(np.mean([x["crossed"] and x["reached"]
                                                        for x in r])),
                  "stopped": int(sum(not x["ok"] for x in r)),
                  "error_max_p50": float(np.percentile(e, 50)),
                  "error_max_p95": float(np.percentile(e, 95)),
                  "error_max_max": float(e.max()),
                  "error_max_max_ran": float(max((x["error_max"] for x in r if x["ok"]),
                                                 default=math.nan)),
                  "goal_distance_max": float(max(x["goal_distance"] for x in r)),
                  "goal_distance_max_ran": float(max((x["goal_distance"] for x in r
                                                      if x["ok"]), default=math.nan)),
                  "saturated": float(np.mean([x["saturated"] for x in r])),
                  "peak_torque_p50": float(np.percentile(pk, 50)),
                  "peak_torque_max": float(pk.max())}
    return out


def sensitivity(names, rows, results, controller) -> list:
    """(name, Spearman rank correlation of the drawn factor with the run's max tracking error),
    strongest first: which parameters matter."""
    from scipy.stats import spearmanr
    e = np.array([res[controller]["error_max"] for res in results])     # inf: ranked last
    out = []
    for j, name in enumerate(names):
        col = rows[:, j]
        if name.startswith("kinematic_phase"):
            col = np.cos(col)
        rho = spearmanr(col, e).statistic if np.ptp(col) > 0 else 0.0
        out.append((name, float(0.0 if not np.isfinite(rho) else rho)))
    return sorted(out, key=lambda t: -abs(t[1]))


def sample_parameter_file(p: RobotParams, drive: DriveParams, names, row, gains: Gains) -> str:
    """A ROS 2 parameter file (YAML text) that runs one sample through the suite: the model's
    drive.* for every node, and for joint_sim_node the sample's plant (robot.*, drive.*) and
    the controller's gains (load it after config/fivebar.yaml and config/suite.yaml)."""
    import yaml
    rp, dp = plant_of(p, drive, names, row)

    def flat(prefix, d):
        return {f"{prefix}.{k}": (list(map(float, v)) if isinstance(v, (list, tuple)) else
                                  (float(v) if isinstance(v, (int, float))
                                   and not isinstance(v, bool) else v))
                for k, v in d.items()}
    robot = {k: v for k, v in rp.to_dict().items() if not k.startswith("mode_")}
    sim = {**flat("robot", robot), **flat("drive", dp.to_dict()),
           **{k: list(map(float, v)) for k, v in gains.to_dict().items()}}
    doc = {"/**": {"ros__parameters": flat("drive", drive.to_dict())},
           "/**/joint_sim_node": {"ros__parameters": sim}}
    head = ("# One plant of a robustness study: the model's drives for every node; the plant "
            "and the drive gains for joint_sim_node.\n")
    return head + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)
