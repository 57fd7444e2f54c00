"""`fivebar analyze`, `play`, `mcap recover`, `record` and `reproduce`: working with recordings."""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time

import numpy as np

from . import status
from .report import drives_lines
from .common import UsageError, dump_json, writable


def register(sub):
    ap = sub.add_parser("analyze", help="summarise a recorded run (and plot it)")
    ap.add_argument("file", help="an .mcap file or a rosbag2 bag directory")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--plot", metavar="DIR",
                    help="write torques.png, path.png, error.png, linkage.png")
    ap.add_argument("--plan", metavar="FILE", help="the plan to compare with when the recording "
                    "has none (or another one): a plan file as --plan-file takes it, or a plan "
                    "document (fivebar.plan/1, JSON)")
    ap.add_argument("--t-start", metavar="T", help="the plan's start on the "
                    "recording's stamps, s (default: the plan's t_start; needed with wall-clock "
                    "stamps)")
    ap.add_argument("--robot", metavar="YAML", help="robot.* for a --plan file (default: the "
                    "paper's values), and drive.*: the harmonic drives, which a recording does "
                    "not hold, for the motor angle error and the springs' energy (default: the "
                    "paper's linear springs)")
    ap.add_argument("--namespace", metavar="NS", help="the robot to analyse, for a recording "
                    "of several (e.g. robot1; '' or / for the root namespace)")
    ap.add_argument("--plan-id", metavar="ID", help="the recorded plan to analyse, for a "
                    "recording of several (goals at run time; default: the last one followed)")
    ap.set_defaults(func=cmd_analyze)

    ap = sub.add_parser("play", help="republish a recording with its timing, like `ros2 bag play`")
    ap.add_argument("file", help="an .mcap file or a rosbag2 bag directory")
    ap.add_argument("--rate", type=float, default=1.0)
    ap.add_argument("--topics", nargs="+")
    ap.add_argument("--loop", action="store_true")
    ap.add_argument("--clock", action="store_true",
                    help="publish /clock from the recording's time")
    ap.add_argument("--clock-rate", type=float, default=100.0,
                    help="Hz of recording time (default 100)")
    ap.add_argument("--wait", type=float, default=3.0,
                    help="s to wait for subscribers (default 3)")
    ap.set_defaults(func=cmd_play)

    ap = sub.add_parser("mcap", help="MCAP file tools")
    msub = ap.add_subparsers(dest="mcap_cmd", required=True, metavar="VERB")
    a = msub.add_parser("recover", help="rebuild a valid, indexed file from a truncated one")
    a.add_argument("file")
    a.add_argument("-o", "--output", help="default: FILE with .recovered.mcap")
    a.add_argument("--overwrite", action="store_true", help="replace an existing output")
    a.set_defaults(func=cmd_recover)
    a = msub.add_parser("live", help="a copy with the live view's /fivebar/live added, for the "
                        "Foxglove layout in playback")
    a.add_argument("file")
    a.add_argument("-o", "--output", help="default: FILE with .live.mcap")
    a.add_argument("--overwrite", action="store_true", help="replace an existing output")
    a.add_argument("--namespace", help="the robot's, where the file holds several")
    from .run_options import LIVE, add_setting_option
    rate = next(s for s in LIVE if s.name == "live_rate")
    add_setting_option(a, rate, default=rate.default)
    a.set_defaults(func=cmd_mcap_live)

    ap = sub.add_parser("record", help="record the suite's topics (the recorder node, alone)",
                        add_help=False)
    ap.add_argument("args", nargs=argparse.REMAINDER,
                    help="recorder options, e.g. --output run.mcap")
    ap.set_defaults(func=cmd_record)

    ap = sub.add_parser("reproduce", help="the paper's Table 1 through the node suite, recorded")
    ap.add_argument("--out", default="out/reproduce")
    ap.add_argument("--torque-limit", type=float, default=50.0,
                    help="plant saturation, N m (default 50: the unbounded cases stay simulable)")
    ap.add_argument("--cases", nargs="+", default=["A1", "A2", "B", "C", "D"])
    ap.set_defaults(func=cmd_reproduce)


def _analysis(args):
    from ..analysis import AnalysisError, analyze, plan_from_file, seconds_to_ns
    from .common import drive_from_args, robot_from_args
    started = time.monotonic()

    def progress(n):
        print(f"analyze: {n} messages read, {time.monotonic() - started:.1f} s", file=sys.stderr,
              flush=True)

    try:
        t0 = None if args.t_start is None else seconds_to_ns(args.t_start)
    except ValueError as e:
        raise UsageError(f"--t-start {e}") from None
    try:
        plan = None if args.plan is None else plan_from_file(args.plan, robot_from_args(args))
        return analyze(args.file, progress, plan=plan, t_start_ns=t0,
                       namespace=args.namespace, plan_id=args.plan_id,
                       drive=drive_from_args(args))
    except AnalysisError as e:
        raise UsageError(str(e)) from None


def cmd_analyze(args):
    writable(args.plot, "--plot", directory=True)
    res = _analysis(args)
    files = []
    if args.plot:
        from ..plots import plot_analysis
        from fivebar_dynamics.params import RobotParams
        files = plot_analysis(RobotParams.from_dict(res["robot"]), res, args.plot,
                              f"case {res['case']}:")
    res.pop("series")
    code = status.of_recording(res)
    if res.get("incomplete"):
        print(f"fivebar analyze: incomplete: {res['incomplete']}: no verdict", file=sys.stderr)
    for t in res.get("recording_cross_talk", ()):
        print(f"fivebar analyze: another source: {t}", file=sys.stderr)
    if args.json:
        dump_json(dict(res, plots=files))
        return code
    print(f"{res['file']}: {res['messages']} messages over {res['recording_duration_s']:.3f} s")
    for what, src in res["sources"].items():
        print(f"  {what}: {src}")
    print(f"  {'topic':34s} {'count':>8s} {'rate [Hz]':>10s} {'max gap [s]':>12s}")
    for r in res["topics"]:
        rate = f"{r['rate_hz']:.1f}" if r.get("rate_hz") else "-"
        gap = f"{r['max_gap_s']:.4f}" if "max_gap_s" in r else "-"
        print(f"  {r['topic']:34s} {r['count']:8d} {rate:>10s} {gap:>12s}")
    cr = ", ".join(f"t_s = {c['t_s']:.6g} s ({'met' if c['condition_met'] else 'NOT met'})" for c
                   in res["crossings"])
    if len(res["plans"]) > 1:
        print(f"  {len(res['plans'])} plans recorded (pick one with --plan-id):")
        for p in res["plans"]:
            print(f"    {p['plan_id']}  t = {p['t_start']:g} s, {p['start']} -> {p['goal']} m, "
                  f"T = {p['duration']:g} s")
    print(f"plan {res['plan_id']}: case {res['case']}, {res['model']}, "
          f"degree {res['degree']}, {cr or 'no crossing'}")
    if "peak_command" in res:
        print(f"  peak |tau|: actuator 1 {res['peak_command'][0]:.5g} N m at t = "
              f"{res['peak_command_time'][0]:.4f} s, actuator 2 {res['peak_command'][1]:.5g} N m "
              f"at t = {res['peak_command_time'][1]:.4f} s")
    crs = f", at the crossing {res['ee_error_crossing']:.3e}" if "ee_error_crossing" in res else ""
    print(f"  end-effector error: max {res['ee_error_max']:.3e} m, rms {res['ee_error_rms']:.3e} "
          f"m{crs}, final {res['ee_error_end']:.3e} m")
    if "link_error_max" in res:
        print(f"  link angle error max {res['link_error_max']:.3e} rad"
              + (f", motor angle error max {res['motor_error_max']:.3e} rad" if "motor_error_max"
                 in res else ""))
    print(f"  assembly {res['assembly_before']} -> {res['assembly_after']} "
          f"({res['type2_crossings']} type 2 "
          f"crossing(s)); goal {_goal_text(res['reached_goal'])} "
          f"(distance {res['goal_distance']:.3e} m)")
    print(f"  time near type 2 (|kappa_2| < 0.05): {res['time_near_type2_s']:.3f} s, near type 1: "
          f"{res['time_near_type1_s']:.3f} s")
    if "off_command_periods" in res:
        print(f"  applied torque differs from the commanded feedforward in "
              f"{res['off_command_periods']} period(s) (the drives' feedback or a torque limit)")
    if "energy_balance_rel" in res:
        print(f"  energy balance (sampled): {res['energy_balance_rel']:.2e} of the work")
    for line in drives_lines(res):
        print(line)
    for f in files:
        print(f"  plot: {f}")
    return code


def _goal_text(reached):
    return {True: "reached", False: "NOT reached", None: "unknown (incomplete samples)"}[reached]


def cmd_play(args):
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from ..mcap_io import resolve_mcap
    from ..player import Player
    args.file = resolve_mcap(args.file)
    if not os.path.isfile(args.file):
        raise UsageError(f"{args.file}: no such file")
    if not (args.rate > 0 and math.isfinite(args.rate)):
        raise UsageError(f"--rate {args.rate} is invalid: must be > 0")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rclpy.init(args=["fivebar_play"], signal_handler_options=SignalHandlerOptions.NO)
    stop = []
    import signal
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *a: stop.append(1))
    try:
        from mcap.exceptions import McapError
        try:
            player = Player(args.file, args.rate, args.topics, args.clock, args.clock_rate,
                            args.loop)
        except (ValueError, OSError, McapError, KeyError) as e:
            raise UsageError(f"{args.file} is not a readable MCAP recording ({e}); for a killed "
                             f"recording try `fivebar mcap recover`") from None
        ex = rclpy.executors.SingleThreadedExecutor()
        ex.add_node(player)
        player.wait_for_subscribers(args.wait, spin=lambda t: ex.spin_once(timeout_sec=t))
        t0 = time.monotonic()
        n = player.play(lambda: bool(stop), spin=lambda t: ex.spin_once(timeout_sec=t))
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        print(f"play: {n} messages in {time.monotonic() - t0:.3f} s", file=sys.stderr)
        player.close()
        player.destroy_node()
    finally:
        rclpy.try_shutdown()
    return 0


def _output(args, suffix):
    """The output of an `fivebar mcap` verb (-o, default FILE with suffix): never the input, and
    an existing file only with --overwrite."""
    out = args.output or (os.path.splitext(args.file)[0] + suffix)
    if os.path.exists(out) and not args.overwrite:
        raise UsageError(f"{out} exists: give --overwrite to replace it")
    if os.path.exists(out) and os.path.samefile(out, args.file):
        raise UsageError(f"the output {out} is the input: write to another file")
    writable(out, "--output")
    return out


def cmd_recover(args):
    from ..mcap_io import recover
    out = _output(args, ".recovered.mcap")
    try:
        counts, torn = recover(args.file, out)
    except (OSError, ValueError) as e:
        raise UsageError(str(e)) from None
    total = sum(counts.values())
    print(f"recovered {total} messages on {len(counts)} topics into {out}"
          + (f" ({torn} damaged chunk(s) dropped)" if torn else ""))
    return 0


def cmd_mcap_live(args):
    from ..analysis import AnalysisError
    from ..live_playback import add_live
    from .run_options import LIVE, check_supervision
    check_supervision(args, [s for s in LIVE if s.name == "live_rate"])
    out = _output(args, ".live.mcap")
    started = time.monotonic()

    def progress(n):
        print(f"mcap live: {n} messages copied, {time.monotonic() - started:.1f} s",
              file=sys.stderr, flush=True)
    try:
        r = add_live(args.file, out, args.live_rate, args.namespace, progress)
    except (OSError, AnalysisError) as e:
        raise UsageError(str(e)) from None
    print(f"{out}: the {r['messages']} recorded messages and {r['samples']} samples of "
          f"{r['topic']} ({args.live_rate:g} Hz of sim time)"
          + (f"; {r['plans_refused']} recorded plan(s) that are no valid document skipped"
             if r["plans_refused"] else ""))
    return 0


def record(argv):
    """`fivebar record ...`: the recorder node in this process, with its own options."""
    from ..recorder import main as recorder_main
    try:
        recorder_main(argv)
    except SystemExit as e:
        return e.code if isinstance(e.code, int) else 1
    return 0


def cmd_record(args):
    return record(args.args)


def max_abs(a):
    return float(np.max(np.abs(a))) if np.size(a) else 0.0


def _model_torque_near_crossing(case):
    """max |tau| of the exact feedforward 1 us either side of the case's crossing (nan: none)."""
    from fivebar_dynamics.feedforward import feedforward
    from fivebar_dynamics.params import RobotParams
    from fivebar_planner.plan import build_plan, case_spec
    p = RobotParams()
    plan = build_plan(case_spec(case), p)
    if not plan.crossings:
        return math.nan
    ts = plan.crossings[0].t_s
    return max_abs(feedforward(p, plan, [ts - 1e-6, ts + 1e-6]).tau[0])


def cmd_reproduce(args):
    from ..plots import plot_table1
    writable(args.out, "--out", directory=True)
    os.makedirs(args.out, exist_ok=True)
    exe = os.path.join(os.path.dirname(sys.executable), "fivebar")
    rows = []
    table = []
    for i, case in enumerate(args.cases):
        rec = os.path.join(args.out, f"case_{case}.mcap")
        print(f"reproduce: case {case} through the node suite, recorded to {rec}", file=sys.stderr,
              flush=True)
        r = subprocess.run([exe, "run", "--case", case, "--record", rec, "--overwrite",
                            "--torque-limit",
                            str(args.torque_limit), "--json"], capture_output=True, text=True)
        if r.returncode not in (status.OK, status.GOAL_MISSED):     # 3: case C's result
            raise UsageError(f"case {case}: fivebar run failed:\n{r.stderr[-2000:]}")
        res = _analysis(argparse.Namespace(file=rec, plan=None, t_start=None, robot=None,
                                           namespace=None, plan_id=None))
        t, tau = res["series"]["t_cmd"], res["series"]["tau"]      # the plan's commands
        ratio = res.get("torque_ratio_near_crossing")
        crossing = res["crossings"][0]["t_s"] if res["crossings"] else None
        near_us = _model_torque_near_crossing(case)
        bounded = crossing is None or (res["crossings"][0]["condition_met"] and near_us < 10
                                       * max_abs(tau))
        rows.append((case, t, tau, crossing, bounded))
        peak = np.max(np.abs(tau), axis=0)
        table.append(dict(case=case, model=res["model"], degree=res["degree"],
                          peak1=float(peak[0]),
                          peak2=float(peak[1]), ratio=ratio, near_us=near_us, bounded=bounded,
                          reached=res["reached_goal"], error=res["ee_error_max"]))
    fig = os.path.join(args.out, "table1.png")
    plot_table1(rows, fig)
    md = ["| case | model | degree | recorded peak tau_1 [N m] | recorded peak tau_2 [N m] | "
          "max abs(tau) at t_s +- 1 us (model) [N m] | near the crossing | goal reached | max "
          "error abs(C - C_plan) [m] |",
          "|---|---|---|---|---|---|---|---|---|"]
    for r in table:
        near = "no crossing" if math.isnan(r["near_us"]) else ("finite" if r["bounded"]
                                                               else "grows without bound")
        nus = "-" if math.isnan(r["near_us"]) else f"{r['near_us']:.4g}"
        md.append(f"| {r['case']} | {r['model']} | {r['degree']} | {r['peak1']:.4g} | "
                  f"{r['peak2']:.4g} | {nus} | "
                  f"{near} | {'yes' if r['reached'] else 'no'} | {r['error']:.3g} |")
    text = "\n".join(md) + "\n"
    with open(os.path.join(args.out, "table1.md"), "w") as f:
        f.write(text)
    with open(os.path.join(args.out, "table1.json"), "w") as f:
        json.dump(table, f, indent=1)
    print(text)
    print(f"reproduce: {fig}, {os.path.join(args.out, 'table1.md')}")
    return 0
