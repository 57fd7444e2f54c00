"""`fivebar feedforward` and `fivebar simulate`: the model and the plant, offline."""
from __future__ import annotations

import csv
import sys
import time

import numpy as np

from fivebar_common.limits import HOLDS, MAX_PERIODS, SUBSTEPS_MAX, check_period_grid
from fivebar_dynamics.feedforward import feedforward

from ..plots import plot_feedforward
from . import status
from .common import (UsageError, add_drive_args, add_plan_args, add_robot_args, drive_from_args,
                     dump_json, gains_from_args, model_and_plant, plan_from_args, writable)


def register(sub):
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
