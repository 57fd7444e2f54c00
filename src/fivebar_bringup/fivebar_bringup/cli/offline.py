"""`fivebar plan` and `fivebar feedforward`: the model core, offline."""
from __future__ import annotations

import csv
import math
import sys
import time

import numpy as np

from fivebar_common.limits import HOLDS, MAX_PERIODS, SUBSTEPS_MAX, check_period_grid
from fivebar_dynamics.feedforward import feedforward
from fivebar_planner.plan import PAPER_COEFFICIENTS

from ..plots import plot_feedforward
from . import status
from .common import (UsageError, add_drive_args, add_plan_args, add_robot_args, drive_from_args,
                     dump_json, gains_from_args, model_and_plant, plan_from_args,
                     robot_from_args, spec_from_args, writable)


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
    x.add_argument("--period", type=float, default=4.0, metavar="S", help="default 4 s")
    x.add_argument("--periods", type=int, default=3, help="default 3")
    x.add_argument("--margin", type=float, default=0.2, metavar="KAPPA",
                   help="least |kappa_2| and |kappa_1,i| along the motion (default 0.2)")
    x.add_argument("--torque-max", type=float, default=8.0, metavar="TAU",
                   help="peak motor torque of the feedforward, N m (default 8)")
    x.add_argument("--speed-max", type=float, default=60.0, metavar="W",
                   help="peak motor speed, rad/s (default 60)")
    x.add_argument("--evaluations", type=int, default=300,
                   help="condition-number evaluations of the optimisation (default 300)")
    x.add_argument("--seed", type=int, default=0)
    x.add_argument("--csv", metavar="FILE", help="the excitation sampled at 1 kHz: t, C, link "
                   "and motor angles, feedforward torques (what a bench controller follows)")
    ap.set_defaults(func=cmd_plan)
    register_drive(sub)

    ap = sub.add_parser("feedforward", help="motor angles and torques along a plan")
    add_plan_args(ap)
    add_robot_args(ap)
    ap.add_argument("--t", nargs="+", type=float, metavar="T", help="instants in s")
    ap.add_argument("--rate", type=float, help="evaluate on a grid of this rate (Hz) over [0, T]")
    ap.add_argument("--csv", metavar="FILE", help="write t, q1, q2, qa1, qa2, tau1, tau2")
    ap.add_argument("--plot", metavar="PNG", help="plot torques, spring deflection, kappa_2")
    ap.add_argument("--json", action="store_true")
    ap.set_defaults(func=cmd_feedforward)

    ap = sub.add_parser("simulate", help="run a plan's feedforward through the plant (open "
                        "loop, or with the drives' feedback)")
    add_plan_args(ap)
    add_robot_args(ap)
    add_drive_args(ap)
    ap.add_argument("--control", choices=("feedforward", "none"), default="feedforward")
    ap.add_argument("--hold", choices=HOLDS, default="zoh",
                    help="zoh: the period's mean torque held; foh: ramp to the period-end torque")
    ap.add_argument("--exact", action="store_true",
                    help="evaluate the torque at every integrator stage instead of holding it")
    ap.add_argument("--period", type=float, default=1e-3,
                    help="control period in s (default 1 ms)")
    ap.add_argument("--substeps", type=int, default=10,
                    help="RK4 substeps per period (default 10)")
    ap.add_argument("--torque-limit", type=float, help="saturation per motor, N m")
    ap.add_argument("--c-motor", type=float, default=0.0, help="motor viscous friction, N m s/rad")
    ap.add_argument("--c-link", type=float, default=0.0, help="link viscous friction, N m s/rad")
    ap.add_argument("--sim-time", dest="sim_duration", type=float,
                    help="simulated time, s (default: the plan duration T)")
    ap.add_argument("--torque-csv", metavar="FILE", help="drive with this history (t, tau1, tau2)")
    ap.add_argument("--csv", metavar="FILE", help="write the simulated state per period")
    ap.add_argument("--plot", metavar="PNG")
    ap.add_argument("--json", action="store_true")
    ap.set_defaults(func=cmd_simulate)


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


def _instants(args, plan):
    if args.t and args.rate:
        raise UsageError("give --t or --rate, not both")
    if args.rate is not None:
        if not np.isfinite(args.rate) or args.rate <= 0:
            raise UsageError(f"--rate {args.rate} is invalid: must be > 0 Hz")
        n = int(round(plan.T * args.rate))
        if n > MAX_PERIODS:
            raise UsageError(f"--rate {args.rate:g} gives {n} instants over T = {plan.T:g} s: at "
                             f"most {MAX_PERIODS} (rate <= {MAX_PERIODS / plan.T:g} Hz)")
        return np.arange(n + 1) / args.rate
    if args.t:
        t = np.array(args.t, dtype=float)
        bad = ~np.isfinite(t) | (t < 0) | (t > plan.T)
        if bad.any():
            raise UsageError(f"--t {t[bad][0]} is outside the plan [0, {plan.T:g}] s")
        return t
    return np.linspace(0.0, plan.T, 9)


def cmd_feedforward(args):
    writable(args.csv, "--csv")
    writable(args.plot, "--plot")
    p, plan = plan_from_args(args)
    t = _instants(args, plan)
    ff = feedforward(p, plan, t, drive=drive_from_args(args))
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["t", "q1", "q2", "qa1", "qa2", "tau1", "tau2", "kappa2", "unbounded"])
            for i in range(len(t)):
                w.writerow([f"{t[i]:.9f}", *(f"{v:.12g}" for v in ff.q[0, :, i]),
                            *(f"{v:.12g}" for v in ff.qa[0, :, i]),
                            *(f"{v:.12g}" for v in ff.tau[0, :, i]), f"{ff.kappa2[i]:.9g}",
                            int(ff.unbounded[i])])
    if args.plot:
        plot_feedforward(plan, ff, args.plot)
    if args.json:
        dump_json({"case": plan.spec.case, "t": t, "q": ff.q[0].T, "qa": ff.qa[0].T,
                   "tau": ff.tau[0].T, "unbounded": ff.unbounded})
        return 0
    if not args.csv or args.t:
        rows = range(len(t)) if len(t) <= 40 else list(range(5)) + [None] + list(range(len(t) - 5,
                                                                                       len(t)))
        print(f"{'t [s]':>9} {'q1 [rad]':>11} {'q2 [rad]':>11} {'qa1 [rad]':>12} {'qa2 [rad]':>12}"
              f" {'tau1 [N m]':>12} {'tau2 [N m]':>12}")
        for i in rows:
            if i is None:
                print(f"{'...':>9}")
                continue
            flag = "  unbounded (crossing condition not met)" if ff.unbounded[i] else ""
            print(f"{t[i]:9.4f} {ff.q[0, 0, i]:11.6f} {ff.q[0, 1, i]:11.6f} "
                  f"{ff.qa[0, 0, i]:12.5f} {ff.qa[0, 1, i]:12.5f} "
                  f"{ff.tau[0, 0, i]:12.6g} {ff.tau[0, 1, i]:12.6g}{flag}")
    finite = np.isfinite(ff.tau[0])
    peak = [np.max(np.abs(ff.tau[0,
                                 i][finite[i]])) if finite[i].any() else np.nan for i in range(2)]
    print(f"case {plan.spec.case}: {len(t)} instants, "
          f"peak |tau| = {peak[0]:.6g}, {peak[1]:.6g} N m"
          + ("; flagged unbounded near a crossing whose condition is not met"
             if ff.unbounded.any() else ""),
          file=sys.stderr if args.csv and not args.t else sys.stdout)
    return 0


def _progress(who, every=2.0):
    """A progress callback (k of n) printing to stderr at most every `every` s of wall time."""
    started = time.monotonic()
    shown = [started]

    def progress(k, n):
        now = time.monotonic()
        if now - shown[0] >= every or (k == n and now - started >= every):
            shown[0] = now
            print(f"{who}: {k}/{n} periods ({100 * k // n}%), {now - started:.1f} s",
                  file=sys.stderr, flush=True)
    return progress


def _write_simulation_csv(path, res):
    from fivebar_sim.plant_kernels import OUT_NAMES
    head = ["t", "x", "y", "xd", "yd", "qa1", "qa2", "qda1", "qda2", "work", "dissipated",
            "z1", "z2", *OUT_NAMES, "tau1", "tau2"]
    tau = np.vstack([res.tau, res.tau[-1:]])
    np.savetxt(path, np.column_stack([res.t, res.y, res.out, tau]), delimiter=",",
               header=",".join(head), comments="", fmt="%.12g")


def _print_simulation(case, s):
    print(f"case {case}: {s['periods']} periods of {s['period'] * 1e3:g} ms, "
          f"{s['substeps']} RK4 substeps, torque {'at every stage' if s['exact'] else s['hold']}")
    if "ee_error_max" in s:
        cr = (f", at the crossing (t = {s['crossing_time']:.6g} s) {s['ee_error_crossing']:.3e} m"
              if "ee_error_crossing" in s else "")
        print(f"  end-effector error: max {s['ee_error_max']:.3e} m{cr}, at the end "
              f"{s['ee_error_end']:.3e} m")
        print(f"  link angle error max {s['link_error_max']:.3e} rad, motor angle error max "
              f"{s['motor_error_max']:.3e} rad")
        print(f"  final C = ({s['final_C'][0]:.6f}, {s['final_C'][1]:.6f}) m, goal "
              f"{'reached' if s['reached_goal'] else 'NOT reached'} (distance "
              f"{s['goal_distance']:.3e} m)")
    print(f"  assembly mode {s['assembly_before']} -> {s['assembly_after']} "
          f"({s['type2_crossings']} type 2 crossing(s))")
    print(f"  peak feedforward command |tau| = {s['peak_tau'][0]:.6g}, {s['peak_tau'][1]:.6g} N m"
          + (f"; with the drives' feedback the torque peaks at {s['max_torque_demand']:.4g} N m"
             if s.get("controller", "ff") != "ff" else ""))
    if s["torque_limit"]:
        print(f"  torque limit {s['torque_limit']:g} N m: saturated in {s['saturated_periods']} "
              f"period(s), max demand {s['max_torque_demand']:.4g} N m")
    print(f"  energy balance |E - E0 - (W_tau - D_friction)| / scale = "
          f"{s['energy_balance_rel']:.2e} (work of the torques {s['work_J']:.6g} J)")


def cmd_simulate(args):
    from fivebar_sim.plant import PlantError
    from ..plots import plot_simulation
    from fivebar_sim.simulate import SimConfig, csv_torque, simulate

    writable(args.csv, "--csv")
    writable(args.plot, "--plot")
    p, plan = plan_from_args(args)
    try:
        check_period_grid(args.period, args.sim_duration or plan.T, "--period")
    except ValueError as e:
        raise UsageError(str(e)) from None
    if not 1 <= args.substeps <= SUBSTEPS_MAX:
        raise UsageError(f"--substeps {args.substeps} is invalid: must be in [1, {SUBSTEPS_MAX}]")
    model_drive, plant_p, plant_drive = model_and_plant(args, p)
    cfg = SimConfig(period=args.period, substeps=args.substeps, hold=args.hold,
                    torque_limit=args.torque_limit, c_motor=args.c_motor, c_link=args.c_link,
                    control=args.control, exact=args.exact, duration=args.sim_duration,
                    gains=gains_from_args(args), drive=plant_drive, model_drive=model_drive)
    torque = None
    if args.torque_csv:
        try:
            torque, t_end = csv_torque(args.torque_csv)
        except (OSError, ValueError) as e:
            raise UsageError(str(e)) from None
        if cfg.duration is None:
            cfg.duration = t_end

    try:
        res = simulate(p, plan, cfg, torque, None if args.json else _progress("simulate"),
                       plant=plant_p)
    except ValueError as e:
        raise UsageError(str(e)) from None
    except PlantError as e:
        print(f"simulate: the plant stopped: {e}", file=sys.stderr)
        return status.FAILED
    s = res.summary
    s.update(controller=args.controller, gains=cfg.gains.to_dict(),
             drive=None if plant_drive is None else plant_drive.to_dict(),
             plant_is_model=plant_p == p and plant_drive == model_drive)
    if args.csv:
        _write_simulation_csv(args.csv, res)
    if args.plot:
        plot_simulation(p, plan, res, args.plot)
    code = status.of_goal(s.get("reached_goal"))
    if args.json:
        dump_json({"case": plan.spec.case, **s})
        return code
    _print_simulation(plan.spec.case, s)
    return code


def cmd_excitation(args):
    """`fivebar plan --excitation`: design, report and write an excitation motion."""
    import json

    from fivebar_planner import excitation as exm
    if args.minimize:
        raise UsageError("--excitation and --minimize exclude each other")
    checks = (("period", args.period > 0, "> 0 s"), ("periods", args.periods >= 1, ">= 1"),
              ("margin", 0 < args.margin < 1, "in (0, 1)"),
              ("torque-max", args.torque_max > 0, "> 0 N m"),
              ("speed-max", args.speed_max > 0, "> 0 rad/s"),
              ("evaluations", args.evaluations >= 0, ">= 0"))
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
                             seed=args.seed, evaluations=args.evaluations, progress=progress)
    except exm.ExcitationError as e:
        raise UsageError(str(e)) from None
    print(file=sys.stderr)
    out = {"excitation": ex.to_dict(), "assessment": rep}
    if args.write_plan:
        writable(args.write_plan, "--write-plan")
        with open(args.write_plan, "w") as f:
            json.dump(ex.to_dict(), f, indent=1)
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


def register_drive(sub):
    ap = sub.add_parser("drive", help="a drive description's torque-deflection curve, stiffness "
                        "and friction law (to hold against a catalog or a measurement)")
    add_robot_args(ap)
    ap.add_argument("--torque-max", type=float, default=None, metavar="TAU",
                    help="the curve up to this link torque, N m (default: 1.5 x the catalog's "
                    "T2 at the curve's level, or 10 N m for a linear spring)")
    ap.add_argument("--speed-max", type=float, default=5.0, metavar="W",
                    help="the friction law up to this motor speed, rad/s (default 5)")
    ap.add_argument("--csv", metavar="FILE", help="the curves sampled: deflection e (rad), per "
                    "joint T (N m) and K = dT/de (N m/rad); motor speed w (rad/s), per joint "
                    "tau_f (N m)")
    ap.add_argument("--plot", metavar="PNG")
    ap.add_argument("--json", action="store_true")
    ap.set_defaults(func=cmd_drive)


def drive_curves(p, drive, torque_max=None, speed_max=5.0, n=801) -> dict:
    """The curve T(e), its stiffness K(e) and the motor friction tau_f(w) of both joints."""
    from fivebar_dynamics import harmonic_drive as hd
    if p.rigid:
        raise UsageError("robot.k is inf (rigid joints): there is no torque-deflection curve")
    out = {"joints": []}
    curves = [drive.curve(p.k, i) for i in range(2)]
    if torque_max is None:
        top = (1.5 * drive.curve_torques[1] * p.k / drive.curve_stiffness[2]
               * max(drive.stiffness_scale) if drive.stiffness_curve == "catalog" else 10.0)
        torque_max = top
    if not (math.isfinite(torque_max) and torque_max > 0):
        raise UsageError(f"--torque-max {torque_max!r} is invalid: must be a number > 0 N m")
    if not (math.isfinite(speed_max) and speed_max > 0):
        raise UsageError(f"--speed-max {speed_max!r} is invalid: must be a number > 0 rad/s")
    e_max = max(float(hd.inverse_curve(c, torque_max)) for c in curves)
    e = np.linspace(-e_max, e_max, n)
    w = np.linspace(-speed_max, speed_max, n)
    out.update(e=e, w=w, torque_max=torque_max)
    for i, c in enumerate(curves):
        T, K = hd.curve_derivatives(c, e)[:2]
        fr = hd.friction_derivatives(drive, i, w, 0)[0]
        marks = {}
        for tq in (0.25 * torque_max, 0.5 * torque_max, torque_max):
            ed = float(hd.inverse_curve(c, tq))
            k_at = float(hd.curve_derivatives(c, np.array([ed]))[1][0])
            marks[f"{tq:.4g}"] = {"deflection": ed, "stiffness": k_at}
        out["joints"].append({"T": T, "K": K, "friction": fr, "at_torque": marks,
                              "stiffness_at_rest": float(c[0]),
                              "coulomb": drive.coulomb[i], "stribeck": drive.stribeck[i],
                              "viscous": drive.viscous[i]})
    return out


def cmd_drive(args):
    writable(args.csv, "--csv")
    writable(args.plot, "--plot")
    from fivebar_dynamics.harmonic_drive import DriveParams
    p = robot_from_args(args)
    drive = drive_from_args(args) or DriveParams()
    d = drive_curves(p, drive, args.torque_max, args.speed_max)
    if args.csv:
        cols = [d["e"]] + [x for j in d["joints"] for x in (j["T"], j["K"])] + [d["w"]] + \
            [j["friction"] for j in d["joints"]]
        np.savetxt(args.csv, np.column_stack(cols), delimiter=",", comments="", fmt="%.12g",
                   header="e,T1,K1,T2,K2,w,tau_f1,tau_f2")
    if args.plot:
        from ..plots import plot_drive
        plot_drive(d, args.plot)
    rep = {"curve": drive.stiffness_curve, "robot_k": p.k,
           "joints": [{k: v for k, v in j.items() if k not in ("T", "K", "friction")}
                      for j in d["joints"]]}
    if args.json:
        dump_json(rep)
        return 0
    print(f"drive: {drive.stiffness_curve} curve at robot.k = {p.k:g} N m/rad")
    for i, j in enumerate(rep["joints"], 1):
        print(f"joint {i}: stiffness at rest {j['stiffness_at_rest']:.6g} N m/rad; friction "
              f"Coulomb {j['coulomb']:g} N m, Stribeck {j['stribeck']:g} N m, viscous "
              f"{j['viscous']:g} N m s/rad")
        for tq, m in j["at_torque"].items():
            print(f"  at {tq} N m: deflection {m['deflection']:.6e} rad "
                  f"({m['deflection'] * 10800 / math.pi:.3f} arcmin), stiffness "
                  f"{m['stiffness']:.6g} N m/rad")
    return 0
