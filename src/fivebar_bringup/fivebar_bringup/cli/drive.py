"""`fivebar drive`: a drive description's torque-deflection curve, stiffness and friction law."""
from __future__ import annotations

import math

import numpy as np

from .common import (UsageError, add_robot_args, drive_from_args, dump_json, robot_from_args,
                     writable)


def register(sub):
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
