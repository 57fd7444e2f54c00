"""Identification on the robustness study's plants: the same spreads, every drive effect on,
encoders of 2^17 / 2^20 counts/rev with one count of noise. Per plant: the designed excitation
under the motor PD, read through the encoders, identified. Prints, per parameter, how often the
truth lies within 3 standard errors and the p50 / p95 relative error, how often the identified
model's feedforward on case D is within 2 % (rms over the plan) of the true plant's, and the
cost per plant against one plan run.

The true plant's exact feedforward on a plan solved for another model is unbounded at the
crossing (t_s . W_p != 0 for its masses: 1/h^3), so the identified model's feedforward on its
case D plan is held against the true plant's on its own case D plan (robustness.
feedforward_errors: both finite over the whole plan), and the crossing is judged by the true
plant's relative t_s . W_p on the plan solved with the nominal and with the identified model.

    python bench/bench_identify.py [PLANTS] [WORKERS] [--json]
"""
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from types import SimpleNamespace

os.environ.setdefault("OMP_NUM_THREADS", "1")     # the workers are the parallelism
import numpy as np  # noqa: E402

from fivebar_dynamics import identify as ident  # noqa: E402
from fivebar_dynamics.feedforward import feedforward  # noqa: E402
from fivebar_dynamics.trajectory import condition_residual  # noqa: E402
from fivebar_dynamics.harmonic_drive import DriveParams  # noqa: E402
from fivebar_dynamics.params import RobotParams  # noqa: E402
from fivebar_planner import excitation as exm  # noqa: E402
from fivebar_planner.plan import build_plan, case_spec  # noqa: E402
from fivebar_sim import robustness as rb  # noqa: E402
from fivebar_sim.identification import run_excitation  # noqa: E402
from fivebar_sim.sensors import Sensors  # noqa: E402
from fivebar_sim.simulate import GAINS  # noqa: E402

P = RobotParams()
DRIVE = DriveParams.catalog()
PLAN = build_plan(case_spec("D"), P)
T_PLAN = np.linspace(0.0, PLAN.T, 2001)
CASE_D = SimpleNamespace(spec=case_spec("D"), plan_for=build_plan)


def truth_of(p, d):
    """The parameter vector identify estimates, of the true plant."""
    return ident.layout(p, d, True).nominal


def one(args):
    k, row, ex_doc = args
    ex = exm.Excitation.from_dict(ex_doc)
    names = rb.parameter_names(rb.DEFAULT_SPREAD, DRIVE)
    p_true, d_true = rb.plant_of(P, DRIVE, names, row)
    t0 = time.perf_counter()
    rec = run_excitation(P, DRIVE, ex, p_true, d_true, GAINS["pd"], Sensors.bench(k))
    t1 = time.perf_counter()
    try:
        fit = ident.identify(P, DRIVE, rec.signals(P, DRIVE))
        refused = None
    except ident.IdentificationError as e:
        fit, refused = e.fit, str(e)
    t2 = time.perf_counter()
    want = truth_of(p_true, d_true)
    z = (fit.theta - want) / np.where(fit.se > 0, fit.se, np.inf)
    rel = np.abs(fit.theta - want) / np.where(want != 0, np.abs(want), 1.0)
    cond_nominal = abs(condition_residual(p_true, PLAN, PLAN.crossings[0].t_s)[1])
    cond_id = math.inf
    ff_err = {"feedforward_error": math.inf, "feedforward_error_invertible": math.inf}
    try:
        rp, dp = ident.identified_model(fit)
        own = build_plan(case_spec("D"), rp)
        cond_id = abs(condition_residual(p_true, own, own.crossings[0].t_s)[1])
        run = rb.prepare(rp, own, dp, ["pd"], rb.DEFAULT_SPREAD)
        ff_err = rb.feedforward_errors(CASE_D, run, rp, dp, own, p_true, d_true)
    except (ValueError, ArithmeticError) as e:
        refused = refused or f"no model: {e}"
    true_own = build_plan(case_spec("D"), p_true)
    true = feedforward(p_true, true_own, T_PLAN, drive=d_true.replace(
        kinematic_error_known=True).model_part()).tau[0]
    ff_nom = feedforward(P, PLAN, T_PLAN, drive=DRIVE.model_part()).tau[0]
    nom_err = float(np.sqrt(np.mean((ff_nom - true) ** 2)) / np.sqrt(np.mean(true ** 2)))
    return {"names": fit.names, "z": z.tolist(), "rel": rel.tolist(),
            "ff_rel_rms": ff_err["feedforward_error"],
            "ff_invertible_rel_rms": ff_err["feedforward_error_invertible"],
            "ff_nominal_rel_rms": nom_err, "condition_nominal": cond_nominal,
            "condition_identified": cond_id, "refused": refused, "t_run": t1 - t0,
            "t_identify": t2 - t1}


def main(plants=20, workers=1):
    t0 = time.perf_counter()
    ex, rep = exm.design(P, DRIVE, PLAN.spec.start)
    t_design = time.perf_counter() - t0
    names, rows = rb.draw(rb.DEFAULT_SPREAD, DRIVE, plants, 1)
    jobs = [(k, rows[k], ex.to_dict()) for k in range(plants)]
    t1 = time.perf_counter()
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            res = list(pool.map(one, jobs))
    else:
        res = [one(j) for j in jobs]
    wall = time.perf_counter() - t1
    pnames = res[0]["names"]
    z = np.array([r["z"] for r in res])
    rel = np.array([r["rel"] for r in res])
    print(f"identification on {plants} plants (spreads {rb.DEFAULT_SPREAD}, every drive effect "
          f"on, encoders 2^17 / 2^20 counts/rev, 1 count noise), {workers} worker(s): "
          f"{wall:.1f} s; excitation design {t_design:.1f} s (condition number "
          f"{rep['condition_number']:.3g})")
    print(f"  per plant: excitation run {np.mean([r['t_run'] for r in res]):.2f} s, "
          f"identification {np.mean([r['t_identify'] for r in res]):.2f} s")
    print(f"  refused: {sum(r['refused'] is not None for r in res)} of {plants}")
    print(f"  {'parameter':28s} {'within 3 se':>11s} {'p50 rel err':>12s} {'p95 rel err':>12s}")
    for j, n in enumerate(pnames):
        inside = np.mean(np.abs(z[:, j]) <= 3.0)
        print(f"  {n:28s} {100 * inside:10.0f}% {np.percentile(rel[:, j], 50):12.3g} "
              f"{np.percentile(rel[:, j], 95):12.3g}")
    nom = np.array([r["ff_nominal_rel_rms"] for r in res])
    for key, what in (("ff_rel_rms", "all it feeds forward"),
                      ("ff_invertible_rel_rms", "without the hysteresis it follows")):
        ff = np.nan_to_num(np.array([r[key] for r in res], dtype=float), nan=np.inf)
        print(f"  feedforward on case D against the true plant's exact one on its own case D "
              f"({what}): within 2 % rms in {100 * np.mean(ff <= 0.02):.0f} % (p50 "
              f"{np.percentile(ff, 50):.3g}, p95 {np.percentile(ff, 95):.3g})")
    print(f"  the nominal model's on the nominal plan against the true plant's (the kinematic "
          f"error not known): p50 {np.percentile(nom, 50):.3g}, p95 {np.percentile(nom, 95):.3g}")
    cn = np.array([r["condition_nominal"] for r in res])
    ci = np.nan_to_num(np.array([r["condition_identified"] for r in res], dtype=float),
                       nan=np.inf)
    print(f"  the true plant's relative t_s . W_p on case D solved with the nominal model: p50 "
          f"{np.percentile(cn, 50):.3g}, p95 {np.percentile(cn, 95):.3g}; with the identified "
          f"model: p50 {np.percentile(ci, 50):.3g}, p95 {np.percentile(ci, 95):.3g}")
    if "--json" in sys.argv:
        print(json.dumps({"results": res}))


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    main(int(args[0]) if args else 20, int(args[1]) if len(args) > 1 else os.cpu_count() or 1)
