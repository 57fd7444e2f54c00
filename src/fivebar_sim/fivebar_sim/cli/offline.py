"""`fivebar plan` and `fivebar feedforward`: the model core, offline."""
from __future__ import annotations

import csv
import sys

import numpy as np

from fivebar_dynamics.feedforward import feedforward
from fivebar_planner.plan import PAPER_COEFFICIENTS

from .common import UsageError, add_plan_args, add_robot_args, dump_json, plan_from_args


def register(sub):
    ap = sub.add_parser("plan", help="solve a motion law and show it")
    add_plan_args(ap)
    add_robot_args(ap)
    ap.add_argument("--json", action="store_true")
    ap.set_defaults(func=cmd_plan)

    ap = sub.add_parser("feedforward", help="motor angles and torques along a plan")
    add_plan_args(ap)
    add_robot_args(ap)
    ap.add_argument("--t", nargs="+", type=float, metavar="T", help="instants in s")
    ap.add_argument("--rate", type=float, help="evaluate on a grid of this rate (Hz) over [0, T]")
    ap.add_argument("--csv", metavar="FILE", help="write t, q1, q2, qa1, qa2, tau1, tau2")
    ap.add_argument("--plot", metavar="PNG", help="plot torques, spring deflection, kappa_2")
    ap.add_argument("--json", action="store_true")
    ap.set_defaults(func=cmd_feedforward)


def plan_report(plan) -> dict:
    out = plan.summary()
    out["paper_coefficients"] = PAPER_COEFFICIENTS.get(plan.spec.case)
    return out


def cmd_plan(args):
    p, plan = plan_from_args(args)
    rep = plan_report(plan)
    if args.json:
        dump_json(rep)
        return 0
    print(f"case {rep['case']}: {rep['model']} model, C0 = {tuple(rep['start'])} -> Cf = "
          f"{tuple(rep['goal'])} m in T = {rep['duration']:g} s")
    print(f"degree {rep['degree']} ({len(rep['conditions'])} conditions), condition number "
          f"{rep['condition_number']:.3g}, max residual {rep['max_residual']:.2e}")
    paper = rep["paper_coefficients"]
    print(f"{'j':>3} {'c_j (t in s)':>22} {'paper':>12}")
    for j, c in enumerate(rep["coefficients"]):
        pv = f"{paper[j]:12.6g}" if paper is not None and j < len(paper) else ""
        print(f"{j:>3} {c:22.12g} {pv}")
    print("conditions  (t [s], order, value, residual):")
    for (t, k, v), r in zip(rep["conditions"], rep["residuals"]):
        print(f"  s^({k})({t:g}) = {v:.15g}   residual {r:.2e}")
    if not rep["crossings"]:
        print("no type 2 crossing on the segment")
    for i, c in enumerate(rep["crossings"], 1):
        sdd = f"{c['sddot']:.12g} (imposed)" if c["imposed"] else "not imposed"
        print(f"crossing {i}: t_s = {c['t_s']:.12g} s, s* = {c['s_star']:.15g}, C = "
              f"({c['point'][0]:.9g}, {c['point'][1]:.12g}) m, s' = {c['speed']:.9g}, s'' = {sdd}")
        state = "met" if c["condition_met"] else "NOT met: torques grow without bound there"
        print(f"            t_s . W_p = {c['residual_N']:.3e} N (relative {c['residual_rel']:.2e}): "
              f"condition {state}")
    return 0


def _instants(args, plan):
    if args.t and args.rate:
        raise UsageError("give --t or --rate, not both")
    if args.rate is not None:
        if not np.isfinite(args.rate) or args.rate <= 0:
            raise UsageError(f"--rate {args.rate} is invalid: must be > 0 Hz")
        n = int(round(plan.T * args.rate))
        return np.arange(n + 1) / args.rate
    if args.t:
        t = np.array(args.t, dtype=float)
        bad = ~np.isfinite(t) | (t < 0) | (t > plan.T)
        if bad.any():
            raise UsageError(f"--t {t[bad][0]} is outside the plan [0, {plan.T:g}] s")
        return t
    return np.linspace(0.0, plan.T, 9)


def cmd_feedforward(args):
    p, plan = plan_from_args(args)
    t = _instants(args, plan)
    ff = feedforward(p, plan, t)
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
        rows = range(len(t)) if len(t) <= 40 else list(range(5)) + [None] + list(range(len(t) - 5, len(t)))
        print(f"{'t [s]':>9} {'q1 [rad]':>11} {'q2 [rad]':>11} {'qa1 [rad]':>12} {'qa2 [rad]':>12}"
              f" {'tau1 [N m]':>12} {'tau2 [N m]':>12}")
        for i in rows:
            if i is None:
                print(f"{'...':>9}")
                continue
            flag = "  unbounded (crossing condition not met)" if ff.unbounded[i] else ""
            print(f"{t[i]:9.4f} {ff.q[0, 0, i]:11.6f} {ff.q[0, 1, i]:11.6f} {ff.qa[0, 0, i]:12.5f} "
                  f"{ff.qa[0, 1, i]:12.5f} {ff.tau[0, 0, i]:12.6g} {ff.tau[0, 1, i]:12.6g}{flag}")
    finite = np.isfinite(ff.tau[0])
    peak = [np.max(np.abs(ff.tau[0, i][finite[i]])) if finite[i].any() else np.nan for i in range(2)]
    print(f"case {plan.spec.case}: {len(t)} instants, peak |tau| = {peak[0]:.6g}, {peak[1]:.6g} N m"
          + ("; flagged unbounded near a crossing whose condition is not met" if ff.unbounded.any() else ""),
          file=sys.stderr if args.csv and not args.t else sys.stdout)
    return 0


def plot_feedforward(plan, ff, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    tau = np.where(ff.unbounded, np.nan, ff.tau[0])
    p = plan.params
    for i in range(2):
        ax[0].plot(ff.t, tau[i], label=f"actuator {i + 1}")
        if not ff.rigid:
            ax[1].plot(ff.t, -(ff.qa[0, i] / p.n + ff.q[0, i]), label=f"joint {i + 1}")
    ax[0].set_ylabel("motor torque tau [N m]")
    ax[1].set_ylabel("spring deflection\n-(q_d + q_a/n) [rad]")
    ax[2].plot(ff.t, ff.kappa2, color="k")
    ax[2].axhline(0, color="grey", lw=0.5)
    ax[2].set_ylabel("type 2 measure kappa_2")
    ax[2].set_xlabel("t [s]")
    for c in plan.crossings:
        for a in ax:
            a.axvline(c.t_s, color="r", ls=":", lw=1)
    for a in ax[:2]:
        a.legend(loc="best")
        a.grid(alpha=0.3)
    title = f"case {plan.spec.case}: {plan.spec.model} model, degree {plan.law.degree}"
    if ff.unbounded.any():
        title += " (torques unbounded at the crossing: not drawn there)"
    ax[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
