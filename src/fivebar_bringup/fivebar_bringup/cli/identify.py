"""`fivebar identify`: the machine's parameters from recorded motion (fivebar_dynamics.identify),
written as a ROS 2 parameter file that --robot, --params-file and the nodes take."""
from __future__ import annotations

import math
import sys
import time

import numpy as np
from fivebar_dynamics.motion_signals import BAND

from . import status
from .common import UsageError, add_robot_args, drive_from_args, dump_json, robot_from_args, \
    writable

NEED = ("motor_1", "motor_2", "joint_a", "joint_e")


def register(sub):
    ap = sub.add_parser("identify", help="identify the machine from recordings of an exciting "
                        "motion (joint_states with motor and link encoders and motor efforts)")
    ap.add_argument("files", nargs="+", metavar="REC", help=".mcap files or rosbag2 bag "
                    "directories")
    add_robot_args(ap)
    ap.add_argument("--write", metavar="YAML", help="write the identified robot.* and drive.* "
                    "as a ROS 2 parameter file")
    ap.add_argument("--cutoff", type=float, default=25.0, metavar="HZ",
                    help="the zero-phase low-pass filter of angles and torques (default 25 Hz)")
    ap.add_argument("--band", type=float, default=BAND, metavar="HZ",
                    help="the second low-pass, of every term of the equations and the torques "
                    f"(parallel filtering; at most --cutoff; default {BAND:g} Hz)")
    ap.add_argument("--instant-efforts", action="store_true",
                    help="the recorded motor efforts are the torques at their stamps (default: "
                    "each is the mean over the period that ends at its stamp, as the suite's "
                    "drives report it)")
    ap.add_argument("--plot", metavar="PNG", help="the residuals of the four equations")
    ap.add_argument("--json", action="store_true")
    ap.set_defaults(func=cmd_identify)


def recording_samples(path, p, start_mode="left", progress=None) -> dict:
    """(t, q_a, q_d, tau, c) arrays of a recording's joint_states; an error naming the channels
    it lacks."""
    from ..analysis import AnalysisError, end_effector_from_joints, joint_table, load
    try:
        _, data, _, _ = load(path, progress)
    except AnalysisError as e:
        raise UsageError(str(e)) from None
    msgs = data.get("joint_states", [])
    if not msgs:
        raise UsageError(f"{path} holds no joint_states: identification needs the motor and "
                         f"link encoders and the motor efforts ({', '.join(NEED)})")
    js, passive, seen = joint_table(msgs)
    missing = [n for n in NEED if n not in seen]
    if missing:
        raise UsageError(f"{path}: joint_states lack {', '.join(missing)} (identification "
                         f"needs positions of {', '.join(NEED)} and efforts of motor_1, "
                         "motor_2)")
    keys = sorted(js)
    pos = np.array([js[k][0] for k in keys], dtype=float)
    eff = np.array([js[k][2][:2] for k in keys], dtype=float)
    lacking = [n for i, n in enumerate(NEED) if not np.all(np.isfinite(pos[:, i]))]
    if lacking:
        raise UsageError(f"{path}: joint_states hold no position of {', '.join(lacking)}")
    no_effort = [n for i, n in enumerate(NEED[:2]) if not np.all(np.isfinite(eff[:, i]))]
    if no_effort:
        raise UsageError(f"{path}: joint_states hold no effort of {', '.join(no_effort)}: "
                         "identification needs the motor torques")
    ee, _ = end_effector_from_joints(p, js, passive, start_mode)
    c = np.array([ee[k] for k in keys])
    t = (np.array(keys, dtype=np.int64) - keys[0]) * 1e-9
    return {"t": t, "q_a": pos[:, 0:2], "q_d": pos[:, 2:4], "tau": eff, "c": c}


def cmd_identify(args):
    from fivebar_dynamics import identify as ident
    p = robot_from_args(args)
    drive = drive_from_args(args)
    from fivebar_dynamics.harmonic_drive import DriveParams
    drive = drive or DriveParams()
    if args.write:
        writable(args.write, "--write")
    if not (math.isfinite(args.cutoff) and args.cutoff > 0):
        raise UsageError(f"--cutoff {args.cutoff!r} is invalid: must be a number > 0 Hz")
    if not (math.isfinite(args.band) and 0 < args.band <= args.cutoff):
        raise UsageError(f"--band {args.band!r} is invalid: must be a number in (0, --cutoff = "
                         f"{args.cutoff:g}] Hz")
    started = time.monotonic()
    parts = []
    for path in args.files:
        s = recording_samples(path, p)
        try:
            parts.append(ident.signals_from_samples(p, s["t"], s["q_a"], s["q_d"], s["tau"],
                                                    s["c"], args.cutoff,
                                                    not args.instant_efforts, drive,
                                                    args.band))
        except ident.IdentificationError as e:
            raise UsageError(f"{path}: {e}") from None
        print(f"identify: {path}: {len(s['t'])} samples over {s['t'][-1]:.3f} s", file=sys.stderr)

    def progress(i, n):
        filled = int(30 * i / max(n, 1))
        print(f"\ridentify: [{'#' * filled}{'.' * (30 - filled)}] step {i}, "
              f"{time.monotonic() - started:.1f} s", end="", file=sys.stderr, flush=True)

    try:
        fit = ident.identify(p, drive, parts, progress=progress)
        failed = None
    except ident.IdentificationError as e:
        fit, failed = e.fit, str(e)
    print(file=sys.stderr)
    report = _report(fit, failed)
    if args.plot and fit is not None:
        writable(args.plot, "--plot")
        _plot(fit, args.plot)
    if failed is None and args.write:
        rp, dp = ident.identified_model(fit)
        write_model(args.write, rp, dp, args.files)
        report["written"] = args.write
    if args.json:
        dump_json(report)
    else:
        _print(report)
    if failed is not None:
        print(f"fivebar identify: error: {failed}", file=sys.stderr)
        return status.FAILED
    return status.OK


def _report(fit, failed) -> dict:
    if fit is None:
        return {"identified": False, "error": failed}

    def finite(v):
        return v if not isinstance(v, float) or math.isfinite(v) else None
    rows = [{k: finite(v) for k, v in r.items()} for r in fit.table()]
    return {"identified": failed is None, "error": failed, "parameters": rows,
            "unidentifiable": fit.unidentifiable, "link_scale": fit.scale,
            "link_scale_relative_se": finite(fit.scale_se), "ratios_to": fit.reference,
            "residual_rms": fit.residual_rms, "rows_used": fit.rows_used,
            "rows_total": fit.rows_total, "iterations": fit.iterations, "fixed": fit.fixed}


def _print(rep):
    if "parameters" not in rep:
        return
    print(f"{'parameter':28s} {'estimate':>13s} {'std error':>11s} {'nominal':>13s}  note")
    for r in rep["parameters"]:
        note = "" if r["identified"] else "NOT identified"
        se = "" if r["se"] is None else f"{r['se']:11.3g}"
        print(f"{r['name']:28s} {r['value']:13.6g} {se:>11s} {r['nominal']:13.6g}  {note}")
    print(f"link-side scale (masses and stiffnesses together, from the motor torques): "
          f"{rep['link_scale']:.4g} x the ratios' (relative standard error "
          f"{rep['link_scale_relative_se']:.3g}); ratios taken to {rep['ratios_to']}")
    print("residual rms (N m): " + ", ".join(f"{k} {v:.3g}" for k, v in
                                             rep["residual_rms"].items()))
    print(f"rows used: {rep['rows_used']} of {rep['rows_total']}")
    print("kept from the description: " + "; ".join(rep["fixed"]))
    if rep.get("written"):
        print(f"written: {rep['written']}")


def write_model(path, rp, dp, sources):
    """An identified robot and drive as a ROS 2 parameter file for every node (`/**`): what
    --robot and --params-file take; sources: what it was identified from (its first line)."""
    import yaml

    def plain(v):
        if isinstance(v, (list, tuple)):
            return [float(x) for x in v]
        return v if isinstance(v, (str, bool)) else float(v)
    robot = {f"robot.{k}": plain(v) for k, v in rp.to_dict().items()}
    drive = {f"drive.{k}": plain(v) for k, v in dp.to_dict().items()}
    doc = {"/**": {"ros__parameters": {**robot, **drive}}}
    with open(path, "w") as f:
        f.write("# identified by `fivebar identify` from " + ", ".join(sources) + "\n")
        yaml.safe_dump(doc, f, sort_keys=False)


def _plot(fit, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t, r = fit.residuals["t"], fit.residuals["r"]
    fig, axes = plt.subplots(4, 1, figsize=(9, 8), sharex=True)
    for ax, k, name in zip(axes, range(4), ("link 1", "link 2", "motor 1", "motor 2")):
        ax.plot(np.arange(len(t)), r[:, k], lw=0.5)
        ax.set_ylabel(f"{name} (N m)")
    axes[-1].set_xlabel("sample (recordings joined)")
    fig.suptitle("identification residuals")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
