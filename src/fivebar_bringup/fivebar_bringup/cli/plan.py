"""`fivebar plan`: a motion law solved and shown, optimised (--minimize) or an excitation for
identification (--excitation)."""
from __future__ import annotations

import sys
import time

import numpy as np

from fivebar_dynamics.feedforward import feedforward
from fivebar_planner import excitation_limits as xl
from fivebar_planner.plan import PAPER_COEFFICIENTS

from .common import (UsageError, add_plan_args, add_robot_args, drive_from_args, dump_json,
                     plan_from_args, robot_from_args, spec_from_args, writable)


def register(sub):
    ap = sub.add_parser("plan", help="solve a motion law and show it (or optimise it)")
    add_plan_args(ap)
    add_robot_args(ap)
    ap.add_argument("--json", action="store_true")
    g = ap.add_argument_group("optimisation", "every boundary and crossing condition kept; "
                              "free: t_s, s'(t_s) and --free-derivatives at each crossing")
    g.add_argument("--minimize", choices=("peak-torque", "time"),
                   help="peak-torque: lowest peak |tau| at the plan's T; time: shortest T with "
                        "|tau_i| <= --torque-limit (beside the paper's law time-scaled to it)")
    g.add_argument("--torque-limit", type=float, metavar="TAU", help="N m, for --minimize time")
    g.add_argument("--free-derivatives", type=int, default=2, metavar="N",
                   help="s^(3) .. s^(2+N) at each t_s are free (default 2; 0: minimum degree)")
    g.add_argument("--write-plan", metavar="YAML", help="the optimum as a plan file "
                   "(fivebar run --plan-file)")
    g.add_argument("--plot", metavar="PNG", help="torques of the optimum and the paper's law")
    x = ap.add_argument_group("excitation", "a periodic motion for `fivebar identify` about C0 "
                              "(--start), rest to rest, optimised for the regressor's condition "
                              "number within the margins and limits")
    x.add_argument("--excitation", action="store_true")
    x.add_argument("--period", type=float, default=xl.PERIOD, metavar="S",
                   help=f"default {xl.PERIOD:g} s")
    x.add_argument("--periods", type=int, default=xl.PERIODS, help=f"default {xl.PERIODS}")
    x.add_argument("--margin", type=float, default=xl.MARGIN, metavar="KAPPA",
                   help=f"least |kappa_2| and |kappa_1,i| along the motion (default "
                   f"{xl.MARGIN:g})")
    x.add_argument("--torque-max", type=float, default=xl.TORQUE_MAX, metavar="TAU",
                   help=f"peak motor torque of the feedforward, N m (default {xl.TORQUE_MAX:g})")
    x.add_argument("--speed-max", type=float, default=xl.SPEED_MAX, metavar="W",
                   help=f"peak motor speed, rad/s (default {xl.SPEED_MAX:g})")
    x.add_argument("--evaluations", type=int, default=xl.EVALUATIONS,
                   help="condition-number evaluations of each start's optimisation (default "
                   f"{xl.EVALUATIONS})")
    x.add_argument("--seed", type=int, default=0,
                   help="the first start's seed (each further start takes the next)")
    x.add_argument("--starts", type=int, default=xl.STARTS,
                   help="seeded starts of the optimisation, --evaluations each; the best of "
                   f"them (default {xl.STARTS}; one start's optimum depends on the start)")
    x.add_argument("--csv", metavar="FILE", help="the excitation sampled at 1 kHz: t, C, link "
                   "and motor angles, feedforward torques (what a bench controller follows)")
    ap.set_defaults(func=cmd_plan)


def plan_report(plan) -> dict:
    out = plan.summary()
    out["paper_coefficients"] = PAPER_COEFFICIENTS.get(plan.spec.case)
    return out


def cmd_plan(args):
    if args.excitation:
        return cmd_excitation(args)
    if args.csv is not None:
        raise UsageError("--csv needs --excitation")
    if args.minimize:
        return cmd_optimize(args)
    for opt in ("torque_limit", "write_plan", "plot"):
        if getattr(args, opt) is not None:
            raise UsageError(f"--{opt.replace('_', '-')} needs --minimize")
    p, plan = plan_from_args(args)
    rep = plan_report(plan)
    if args.json:
        dump_json(rep)
        return 0
    print(f"case {rep['case']}: {rep['model']} model, C0 = {tuple(rep['start'])} -> Cf = "
          f"{tuple(rep['goal'])} m in T = {rep['duration']:g} s")
    print(f"degree {rep['degree']} ({len(rep['conditions'])} conditions), condition number "
          f"{rep['condition_number']:.3g}, max residual {rep['max_relative_residual']:.2e} "
          f"(relative to max |s^(k)|)")
    paper = rep["paper_coefficients"]
    print(f"{'j':>3} {'c_j (t in s)':>22} {'paper':>12}")
    for j, c in enumerate(rep["coefficients"]):
        pv = f"{paper[j]:12.6g}" if paper is not None and j < len(paper) else ""
        print(f"{j:>3} {c:22.12g} {pv}")
    print("conditions  (t [s], order, value, residual relative to max |s^(k)| over [0, T]):")
    for (t, k, v), r in zip(rep["conditions"], rep["relative_residuals"]):
        print(f"  s^({k})({t:g}) = {v:.15g}   residual {r:.2e}")
    if not rep["crossings"]:
        print("no type 2 crossing on the segment")
    for i, c in enumerate(rep["crossings"], 1):
        sdd = f"{c['sddot']:.12g} (imposed)" if c["imposed"] else "not imposed"
        print(f"crossing {i}: t_s = {c['t_s']:.12g} s, s* = {c['s_star']:.15g}, C = "
              f"({c['point'][0]:.9g}, {c['point'][1]:.12g}) m, s' = {c['speed']:.9g}, s'' = {sdd}")
        state = "met" if c["condition_met"] else "NOT met: torques grow without bound there"
        print(f"            t_s . W_p = {c['residual_N']:.3e} N (relative "
              f"{c['residual_rel']:.2e}): condition {state}")
    return 0


def _plan_file(spec) -> dict:
    return {"start": list(spec.start), "goal": list(spec.goal), "duration": float(spec.duration),
            "model": spec.model, "crossing_times": [float(v) for v in spec.crossing_times],
            "crossing_speeds": [float(v) for v in spec.crossing_speeds],
            "crossing_derivatives": [[float(v) for v in e]
                                     for e in (spec.crossing_derivatives or ())] or None,
            "waypoints": [[float(v) for v in w] for w in (spec.waypoints or ())] or None}


def cmd_optimize(args):
    import yaml

    from fivebar_planner import optimize as op

    if not 0 <= args.free_derivatives <= 8:
        raise UsageError(f"--free-derivatives {args.free_derivatives} is invalid: must be 0..8")
    if args.minimize == "time" and args.torque_limit is None:
        raise UsageError("--minimize time needs --torque-limit TAU (N m)")
    if args.minimize == "peak-torque" and args.torque_limit is not None:
        raise UsageError("--torque-limit is for --minimize time")
    if args.write_plan:
        writable(args.write_plan, "--write-plan")
    if args.plot:
        writable(args.plot, "--plot")
    p, paper = plan_from_args(args)
    drive = drive_from_args(args)
    t0 = time.monotonic()

    def progress(T, peak):
        print(f"  T = {T:.6f} s: optimised peak |tau| {peak:.6g} N m "
              f"({time.monotonic() - t0:.0f} s)", file=sys.stderr, flush=True)

    if args.minimize == "peak-torque":
        opt = op.minimize_peak(paper.spec, p, args.free_derivatives, drive=drive)
        base_T, base_plan = paper.T, paper
        base_peak = op.checked_peak(paper, p, drive=drive)[0]
    else:
        T, opt, (base_T, base_plan, base_peak) = op.minimize_time(
            paper.spec, p, args.torque_limit, args.free_derivatives, progress=progress,
            drive=drive)
    plan = opt.plan
    rep = {"minimize": args.minimize, "torque_limit": args.torque_limit,
           "free_derivatives": args.free_derivatives, "duration": plan.T,
           "peak_torque": opt.checked_peak, "t_peak": opt.t_peak,
           "degree": plan.law.degree, "evaluations": opt.evaluations,
           "max_relative_residual": float(np.max(np.abs(plan.law.relative_residuals))),
           "crossings": [{"t_s": c.t_s, "speed": c.speed, "sddot": c.sddot,
                          "residual_rel": c.residual_rel, "condition_met": c.condition_met}
                         for c in plan.crossings],
           "baseline": {"duration": base_T, "peak_torque": base_peak,
                        "degree": base_plan.law.degree},
           "plan": _plan_file(opt.spec), "seconds": time.monotonic() - t0}
    if args.write_plan:
        with open(args.write_plan, "w") as f:
            yaml.safe_dump(rep["plan"], f, sort_keys=False)
    if args.plot:
        from ..plots import plot_optimum
        plot_optimum(args.plot, p, plan, base_plan, args.torque_limit, drive)
    if args.json:
        dump_json(rep)
        return 0
    what = ("lowest peak |tau|" if args.minimize == "peak-torque"
            else f"shortest T with |tau_i| <= {args.torque_limit:g} N m")
    print(f"{what}: T = {plan.T:.6g} s, peak |tau| = {opt.checked_peak:.6g} N m at "
          f"t = {opt.t_peak:.6g} s (10 kHz grid, refined), degree {plan.law.degree}, "
          f"{opt.evaluations} evaluations, {rep['seconds']:.0f} s")
    for i, c in enumerate(plan.crossings, 1):
        print(f"  crossing {i}: t_s = {c.t_s:.9g} s, s' = {c.speed:.9g} 1/s, s'' = "
              f"{c.sddot:.9g} 1/s^2, t_s . W_p relative residual {c.residual_rel:.2e} "
              f"({'met' if c.condition_met else 'NOT met'})")
    print(f"  law residuals <= {rep['max_relative_residual']:.2e} (relative)")
    print(f"minimum-degree law (the paper's){' time-scaled' if args.minimize == 'time' else ''}"
          f": T = {base_T:.6g} s, "
          f"peak |tau| = {base_peak:.6g} N m, degree {base_plan.law.degree}")
    if args.minimize == "time":
        print(f"T is {100 * (1 - plan.T / base_T):.1f} % shorter than the paper's law's")
    else:
        print(f"peak |tau| is {100 * (1 - opt.checked_peak / base_peak):.1f} % lower")
    if args.write_plan:
        print(f"plan file: {args.write_plan} (fivebar run --plan-file {args.write_plan})")
    return 0


def cmd_excitation(args):
    """`fivebar plan --excitation`: design, report and write an excitation motion."""
    from fivebar_planner import excitation as exm
    if args.minimize:
        raise UsageError("--excitation and --minimize exclude each other")
    checks = (("period", args.period > 0, "> 0 s"), ("periods", args.periods >= 1, ">= 1"),
              ("margin", 0 < args.margin < 1, "in (0, 1)"),
              ("torque-max", args.torque_max > 0, "> 0 N m"),
              ("speed-max", args.speed_max > 0, "> 0 rad/s"),
              ("evaluations", args.evaluations >= 0, ">= 0"),
              ("starts", args.starts >= 1, ">= 1"))
    for name, ok, valid in checks:
        if not ok:
            raise UsageError(f"--{name} {getattr(args, name.replace('-', '_'))!r} is invalid: "
                             f"must be {valid}")
    from fivebar_dynamics.harmonic_drive import DriveParams
    p = robot_from_args(args)
    drive = drive_from_args(args) or DriveParams()
    start = tuple(args.start) if args.start else spec_from_args(args).start
    t0 = time.monotonic()

    def progress(i, n):
        print(f"\rexcitation: {i}/{n} evaluations, {time.monotonic() - t0:.1f} s", end="",
              file=sys.stderr, flush=True)
    try:
        ex, rep = exm.design(p, drive, start, args.period, args.periods, margin=args.margin,
                             torque_max=args.torque_max, speed_max=args.speed_max,
                             seed=args.seed, evaluations=args.evaluations, progress=progress,
                             starts=args.starts)
    except exm.ExcitationError as e:
        raise UsageError(str(e)) from None
    print(file=sys.stderr)
    out = {"excitation": ex.to_dict(), "assessment": rep}
    if args.write_plan:
        writable(args.write_plan, "--write-plan")
        ex.write(args.write_plan)
    if args.csv:
        writable(args.csv, "--csv")
        _excitation_csv(p, drive, ex, args.csv)
    if args.json:
        dump_json(out)
        return 0
    print(f"excitation about C0 = {start} m: {args.periods} x {args.period:g} s, "
          f"{ex.a.shape[1]} harmonics")
    print(f"regressor condition number {rep['condition_number']:.4g}; least |kappa_2| "
          f"{rep['kappa2_min']:.3f}, least |kappa_1| {rep['kappa1_min']:.3f} (margin "
          f"{args.margin:g}); peak torque {rep['torque_peak']:.3f} N m, peak motor speed "
          f"{rep['speed_peak']:.2f} rad/s")
    return 0


def _excitation_csv(p, drive, ex, path):
    t = np.arange(0.0, ex.T + 5e-4, 1e-3)
    ff = feedforward(p, ex, t, drive=drive.model_part())
    c = ex.c_jet(t, 0)
    cols = np.column_stack([t, c[0][0], c[1][0], ff.q[0].T, ff.qa[0].T, ff.tau[0].T])
    np.savetxt(path, cols, delimiter=",", header="t,x,y,q_1,q_2,q_a1,q_a2,tau1,tau2",
               comments="", fmt="%.12g")
