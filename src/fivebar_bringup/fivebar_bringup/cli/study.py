"""`fivebar robustness`: the Monte Carlo study of the controllers over plant parameters."""
from __future__ import annotations

import functools
import math
import sys
import time

import numpy as np

from .common import (UsageError, add_drive_args, add_plan_args, add_robot_args, dump_json,
                     model_and_plant, plan_from_args, writable)


def _pairs(values, what):
    out = {}
    for item in values or ():
        key, sep, val = item.partition("=")
        try:
            if not sep:
                raise ValueError
            out[key] = float(val)
        except ValueError:
            raise UsageError(f"{what} {item!r} is invalid: write KEY=VALUE") from None
    return out


MAX_SAMPLES = 1_000_000      # plants of one study (each keeps its results in memory)
MAX_WORKERS = 256
MAX_LAW_EVALUATIONS = 100_000


def register(sub):
    ap = sub.add_parser("robustness", help="Monte Carlo over the plant's parameters: each "
                        "controller on the same samples")
    add_plan_args(ap)
    add_robot_args(ap)
    add_drive_args(ap, controllers=False)
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--spread", nargs="+", metavar="KEY=S",
                    help="uniform factors in [1 - S, 1 + S] (keys mass, inertia, motor, "
                    "stiffness, friction; default mass=0.1 inertia=0.1 motor=0.1 stiffness=0.2)")
    ap.add_argument("--friction", nargs="+", metavar="KEY=V",
                    help="the drives' motor friction (coulomb, stribeck N m; viscous N m s/rad; "
                    "default the catalog's with --drive-effects on)")
    ap.add_argument("--controller", nargs="+", choices=("ff", "pd", "link"),
                    default=["ff", "pd", "link"])
    ap.add_argument("--torque-limit", type=float, metavar="TAU",
                    help="motor torque limit of the plants' drives, N m (default: none)")
    ap.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    ap.add_argument("--dask", metavar="ADDRESS", help="run on this Dask distributed scheduler "
                    "('local': a local cluster of --workers processes)")
    ap.add_argument("--chunk", type=int, default=25, help="samples per task (default 25)")
    ap.add_argument("--json", action="store_true", help="the study's results as JSON on stdout")
    ap.add_argument("--plot", metavar="DIR", help="error distributions and sensitivity (PNG)")
    ap.add_argument("--export-worst", metavar="YAML",
                    help="write the parameter file of the last controller's worst sample (to "
                    "run it through the suite: fivebar run --params-file YAML)")
    ap.add_argument("--identify", action="store_true",
                    help="identify each plant first (the designed excitation read through "
                    "bench encoders, 2^17 / 2^20 counts/rev with one count of noise), then plan "
                    "and feed forward with the identified model; adds the identification's "
                    "errors to the report")
    ap.add_argument("--excitation", metavar="FILE",
                    help="with --identify: run this excitation on each plant (a file of fivebar "
                    "plan --excitation --write-plan: the motion run on the bench) instead of "
                    "designing one for the plan's start (fivebar plan --excitation's defaults)")
    ap.add_argument("--optimize-law", type=int, default=0, metavar="N",
                    help="with --identify: optimise each plant's law for its identified model "
                    "(fivebar plan --minimize peak-torque with the identified drive, from the "
                    "plan's own law, at most N evaluations of about 0.2 s each), as a user plans "
                    "the crossing for the machine (default 0: the plan's law, solved again)")
    ap.set_defaults(func=cmd_robustness, drive_effects="on")


def _excitation(path):
    """The excitation of a file that `fivebar plan --excitation --write-plan` wrote."""
    from fivebar_planner import excitation as exm
    try:
        return exm.Excitation.read(path)
    except OSError as e:
        raise UsageError(f"--excitation {path}: {e.strerror}") from None
    except ValueError as e:
        raise UsageError(f"--excitation {path}: not an excitation file of fivebar plan "
                         f"--excitation --write-plan ({e})") from None


def _progress(started):
    shown = [started]

    def progress(k, n):
        now = time.monotonic()
        if now - shown[0] >= 2.0 or k == n:
            shown[0] = now
            bar = "#" * (30 * k // n)
            print(f"\rrobustness: [{bar:<30}] {k}/{n} samples, {now - started:.1f} s",
                  end="\n" if k == n else "", file=sys.stderr, flush=True)
    return progress


def _client(args):
    if not args.dask:
        return None, None
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise UsageError("--dask needs dask.distributed (pip install distributed)") from None
    if args.dask == "local":
        cluster = LocalCluster(n_workers=args.workers or 2, threads_per_worker=1,
                               processes=True, dashboard_address=None)
        return Client(cluster), cluster
    return Client(args.dask, timeout=30), None


def cmd_robustness(args):
    from fivebar_sim import robustness as rb
    if not 1 <= args.samples <= MAX_SAMPLES:
        raise UsageError(f"--samples {args.samples} is invalid: must be in [1, {MAX_SAMPLES}]")
    if not 1 <= args.chunk <= MAX_SAMPLES:
        raise UsageError(f"--chunk {args.chunk} is invalid: must be in [1, {MAX_SAMPLES}]")
    if args.torque_limit is not None and not args.torque_limit > 0:
        raise UsageError(f"--torque-limit {args.torque_limit} is invalid: must be > 0 N m")
    if not 0 <= args.optimize_law <= MAX_LAW_EVALUATIONS:
        raise UsageError(f"--optimize-law {args.optimize_law} is invalid: must be in [0, "
                         f"{MAX_LAW_EVALUATIONS}] evaluations")
    if args.optimize_law and not args.identify:
        raise UsageError("--optimize-law needs --identify: it plans for each identified model")
    if args.excitation and not args.identify:
        raise UsageError("--excitation needs --identify: it is the motion identified from")
    if args.workers is not None and not 1 <= args.workers <= MAX_WORKERS:
        raise UsageError(f"--workers {args.workers} is invalid: must be in [1, {MAX_WORKERS}]")
    writable(args.plot, "--plot", directory=True)
    writable(args.export_worst, "--export-worst")
    p, plan = plan_from_args(args)
    model_drive, plant_p, drive = model_and_plant(args, p)
    from fivebar_dynamics.harmonic_drive import DriveParams
    drive = drive or DriveParams()
    try:
        spread = rb.check_spread(_pairs(args.spread, "--spread") if args.spread
                                 else dict(rb.DEFAULT_SPREAD))
        fr = _pairs(args.friction, "--friction")
        bad = set(fr) - {"coulomb", "stribeck", "viscous"}
        if bad:
            raise UsageError(f"--friction {sorted(bad)[0]} is unknown: coulomb, stribeck, viscous")
        drive = drive.replace(**{k: (v, v) for k, v in fr.items()})
    except ValueError as e:
        raise UsageError(str(e)) from None
    if plant_p != p:
        raise UsageError("--plant-robot: the study draws the plants around the model "
                         "(--robot); give the plant's drive.* there or in --drive-effects")
    started = time.monotonic()
    if args.identify:
        from fivebar_planner import excitation as exm
        from fivebar_planner.optimize import planned_law
        from fivebar_planner.plan import build_plan
        if args.excitation:
            ex = _excitation(args.excitation)
            assessed = exm.assess(p, drive, ex)
            if not assessed["ok"]:
                raise UsageError(f"--excitation {args.excitation}: the model cannot follow it: "
                                 f"{assessed['why']}")
        else:
            try:
                ex, assessed = exm.design(p, drive, plan.spec.start)
            except exm.ExcitationError as e:
                raise UsageError(f"--identify: {e}") from None
        job = rb.IdentifyJob(p=p, drive=drive, controllers=list(args.controller), spread=spread,
                             excitation=ex, spec=plan.spec, plan_for=build_plan,
                             gains={c: rb.GAINS[c] for c in args.controller},
                             torque_limit=args.torque_limit, seed=args.seed,
                             law_for=functools.partial(planned_law, evaluations=args.optimize_law,
                                                       start=p) if args.optimize_law else None)
    else:
        job = rb.prepare(p, plan, drive, args.controller, spread,
                         torque_limit=args.torque_limit)
    names, rows = rb.draw(spread, drive, args.samples, args.seed)
    client, cluster = _client(args)
    try:
        results = rb.run_study(job, rows, workers=args.workers, client=client,
                               chunk=args.chunk, progress=_progress(started))
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    elapsed = time.monotonic() - started
    summ = rb.summary(results, args.controller)
    sens = {c: rb.sensitivity(names, rows, results, c) for c in args.controller}
    report = {"case": plan.spec.case, "samples": args.samples, "seed": args.seed,
              "spread": spread, "drive": drive.to_dict(),
              "gains": {c: g.to_dict() for c, g in job.gains.items()},
              "goal_tolerance_m": rb.GOAL_TOLERANCE, "torque_limit": args.torque_limit,
              "controllers": summ,
              "sensitivity": {c: [{"parameter": n, "spearman": r} for n, r in v]
                              for c, v in sens.items()},
              "elapsed_s": elapsed, "engine": "dask" if args.dask else "processes"}
    if args.identify:
        report["identification"] = rb.identification_summary(results)
        report["excitation"] = {"source": args.excitation or "designed", **assessed}
    if args.export_worst:
        c = args.controller[-1]
        worst = int(np.argmax([r[c]["error_max"] for r in results]))
        with open(args.export_worst, "w") as f:
            f.write(rb.sample_parameter_file(p, drive, names, rows[worst], job.gains[c]))
        report["worst"] = {"controller": c, "sample": worst, "file": args.export_worst,
                           "plant": dict(zip(names, rows[worst].tolist())), **results[worst][c]}
    if args.plot:
        from ..plots import plot_robustness
        report["plots"] = plot_robustness(results, names, rows, summ, sens, args.plot)
    if args.json:
        dump_json(report)
        return 0
    _print(report)
    return 0


def _print(r):
    print(f"robustness: case {r['case']}, {r['samples']} samples (seed {r['seed']}), spread "
          + ", ".join(f"{k} {v:g}" for k, v in r["spread"].items())
          + f", {r['elapsed_s']:.1f} s ({r['engine']})")
    head = (f"{'controller':<10} {'crossed':>8} {'reached':>8} {'stopped':>7} "
            f"{'err p50':>9} {'err p95':>9} {'err max':>9} {'tau p50':>8} {'tau max':>8}")
    print(head)
    print("-" * len(head))
    for c, s in r["controllers"].items():
        print(f"{c:<10} {100 * s['crossed_as_planned']:7.1f}% {100 * s['reached_goal']:7.1f}% "
              f"{s['stopped']:7d} {s['error_max_p50'] * 1e3:7.3f}mm "
              f"{s['error_max_p95'] * 1e3:7.3f}mm {s['error_max_max'] * 1e3:7.3f}mm "
              f"{s['peak_torque_p50']:7.2f}N"
              f" {s['peak_torque_max']:7.2f}N")
    print("tracking error: max over the plan of |C - C_plan|; reached: within "
          f"{r['goal_tolerance_m'] * 1e3:g} mm of the goal; tau: peak motor torque")
    for c, s in r["controllers"].items():
        if s["stopped"] and math.isfinite(s["error_max_max_ran"]):
            print(f"  {c}: over the {s['samples'] - s['stopped']} runs that ran, error max "
                  f"{s['error_max_max_ran'] * 1e3:.3f} mm, goal distance max "
                  f"{s['goal_distance_max_ran'] * 1e3:.4f} mm")
    for c, v in r["sensitivity"].items():
        top = ", ".join(f"{x['parameter']} {x['spearman']:+.2f}" for x in v[:4])
        print(f"  {c}: parameters that matter most (Spearman rho with the error): {top}")
    if "identification" in r:
        i, e = r["identification"], r["excitation"]
        print(f"excitation: {e['source']}, regressor condition number "
              f"{e['condition_number']:.4g}, least |kappa_2| {e['kappa2_min']:.3f}, peak torque "
              f"{e['torque_peak']:.3f} N m, peak motor speed {e['speed_peak']:.2f} rad/s")
        print(f"identified: {i['identified']} of {i['samples']} plants; the crossing's "
              "condition (the true plant's relative t_s . W_p on the identified plan) p50 "
              f"{i.get('condition_p50', math.nan):.3g}, p95 "
              f"{i.get('condition_p95', math.nan):.3g}")
        for key, what in (("feedforward_error", "all it feeds forward"),
                          ("feedforward_error_invertible", "without the hysteresis it follows")):
            print(f"  feedforward on case D against the true plant's on its own (rms relative), "
                  f"{what}: p50 {i.get(key + '_p50', math.nan):.3g}, p95 "
                  f"{i.get(key + '_p95', math.nan):.3g}, within 2 % in "
                  f"{100 * i.get(key + '_within_2_percent', math.nan):.1f}% of the plants")
        for x in i["refused"]:
            print(f"  sample {x['sample']} not identified: {x['error']}")
        for x in i.get("parameters", []):
            print(f"  {x['name']:28s} within 3 se {100 * x['within_3_se']:5.1f}%  relative "
                  f"error p50 {x['relative_error_p50']:.3g}, p95 {x['relative_error_p95']:.3g}")
    for path in r.get("plots", []):
        print(f"  plot: {path}")
