"""`fivebar run` (the node suite, one command), `fivebar watch` (observe a running suite) and
`fivebar topic` (inspection without ros2cli): their options and their course; supervision,
domains, options, exit status and report have modules of their own."""
from __future__ import annotations

import os
import sys

from ..bringup import NODES, recorder_command
from .common import UsageError, add_plan_args, keep_stdout_for_json, spec_from_args
from .domains import PROFILE_VARS, default_domain, ros_env, with_discovery_profile
from .report import report
from .run_options import (LIVE, NAME, RUN_SETTINGS, add_live_options, add_setting_option,
                          add_supervision_options, check_run_args, check_supervision, config_dir,
                          node_args, overrides, write_overrides)
from .status import cross_talk, run_status
from .supervise import (Interrupts, RunSupervisor, await_recorder, close_observer, drain,
                        live_view, observe, watchdog)


def register(sub):
    ap = sub.add_parser("run", help="run the node suite on a plan, stop when the plan is done")
    add_plan_args(ap)
    ap.add_argument("--composed", action="store_true", help="the three nodes in one process")
    ap.add_argument("--external-drives", action="store_true",
                    help="start no joint_sim_node: the drives (hardware, or a sim on another "
                    "host) are already running in the domain")
    ap.add_argument("--record", metavar="FILE.mcap", help="record every topic to this file")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing --record file")
    g = ap.add_argument_group("the drives' settings", "each a joint_sim_node parameter "
                              "(docs/parameters.md), given to the nodes that declare it; "
                              "default: the parameter files")
    for s in RUN_SETTINGS:
        add_setting_option(g, s)
    ap.add_argument("--params-file", action="append", default=[], metavar="YAML",
                    help="more ROS parameter files (after "
                    "config/fivebar.yaml and config/suite.yaml)")
    ap.add_argument("--domain-id", type=int,
                    help="ROS_DOMAIN_ID (default: a free one of 100-232; given: "
                    "used as it is, e.g. to meet --external-drives)")
    ap.add_argument("--namespace", default="", help="run the machine under /NAMESPACE")
    add_supervision_options(ap)
    add_live_options(ap.add_argument_group("the live view (foxglove-sdk)"))
    ap.add_argument("--digest", action="store_true",
                    help="also take every joint state and report a "
                    "SHA-256 of them (lockstep determinism)")
    ap.add_argument("--json", action="store_true")
    ap.set_defaults(func=cmd_run)

    ap = sub.add_parser("watch",
                        help="observe a running suite until its "
                        "plan is done; exit status as `run`")
    ap.add_argument("--namespace", default="", help="the machine's namespace")
    add_supervision_options(ap)
    add_live_options(ap.add_argument_group("the live view (foxglove-sdk)"))
    ap.add_argument("--json", action="store_true")
    ap.set_defaults(func=cmd_watch)

    ap = sub.add_parser("topic", help="list, echo, hz: like `ros2 topic`, through rclpy")
    tsub = ap.add_subparsers(dest="topic_cmd", required=True, metavar="VERB")
    a = tsub.add_parser("list")
    a.add_argument("-t", "--show-types", action="store_true")
    a = tsub.add_parser("echo")
    a.add_argument("topic")
    a.add_argument("--once", action="store_true")
    a = tsub.add_parser("hz")
    a.add_argument("topic")
    a.add_argument("--window", type=int, default=1000)
    for a in tsub.choices.values():
        a.add_argument("--wait", type=float, default=2.0, help="discovery wait, s")
        a.add_argument("--count", type=int,
                       help="stop after this many messages (echo) or reports (hz)")
    ap.set_defaults(func=cmd_topic)


def _run_commands(args, ros, ns):
    """(name, argv) of each process of the run: the recorder first, then the nodes."""
    if args.composed and args.external_drives:
        raise UsageError("--composed and --external-drives exclude each "
                         "other (the composed process holds the sim)")
    if args.composed:
        cmds = [("composed", [sys.executable, "-m", "fivebar_bringup.composed", *ros])]
    else:
        cmds = [(name, [sys.executable, "-m", mod, *ros]) for _, name, mod in NODES
                if not (args.external_drives and name == "joint_sim_node")]
    if args.record:
        cmds.insert(0, ("recorder", recorder_command(args.record, True, ns)))
    return cmds


def cmd_run(args):
    with Interrupts() as interrupted:
        return _run(args, interrupted)


def _run(args, interrupted):
    import tempfile

    from fivebar_planner.plan import PlanError
    plan_keys = ("start", "goal", "duration", "model", "crossing_times", "crossing_speeds")
    given_plan = bool(args.case or args.plan_file or args.no_crossing_condition
                      or any(getattr(args, k) is not None for k in plan_keys))
    try:
        spec = spec_from_args(args)
    except (PlanError, ValueError, TypeError) as e:
        raise UsageError(str(e)) from None
    check_run_args(args)
    check_supervision(args, LIVE)
    watchdog(args.timeout)
    domain = args.domain_id if args.domain_id is not None else default_domain()
    if not 0 <= domain <= 232:
        raise UsageError(f"--domain-id {domain} is invalid: must be 0..232")
    env = ros_env(domain)
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                           "AMENT_PREFIX_PATH", "RMW_FASTRTPS_PUBLICATION_MODE",
                                           *PROFILE_VARS) if k in env})
    tmp = tempfile.TemporaryDirectory(prefix="fivebar_run_")
    overrides_file = os.path.join(tmp.name, "command_line.yaml")
    write_overrides(overrides_file, overrides(args, spec, given_plan))
    ros = node_args(args, config_dir(), overrides_file)
    ns = args.namespace.strip("/")
    if ns:
        ros += ["-r", f"__ns:=/{ns}", "-r", f"/clock:=/{ns}/clock"]
    cmds = _run_commands(args, ros, ns)
    print(f"fivebar run: case {spec.case}, {args.mode or 'mode of the parameter files'}, "
          f"{'composed' if args.composed else 'three processes'}, "
          f"ROS_DOMAIN_ID={domain}" + (f", namespace /{ns}" if ns else ""), file=sys.stderr,
          flush=True)
    if args.json:
        keep_stdout_for_json()
    sup = RunSupervisor(args, cmds, env, domain, ns, interrupted)
    return sup.finish(sup.run())


def cmd_watch(args):
    """Observe a running suite until its plan is done (or its drives fail), then summarise it
    with the exit status of `fivebar run`: what the launch file runs beside the nodes."""
    check_supervision(args)
    check_supervision(args, LIVE)
    with Interrupts() as interrupted:
        return _watch(args, interrupted)


def _watch(args, interrupted):
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    from .. import monitor as mon_mod
    ns = args.namespace.strip("/")
    if ns and not NAME.fullmatch(ns):
        raise UsageError(f"--namespace {args.namespace!r} is invalid")
    watchdog(args.timeout)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    with_discovery_profile(os.environ)
    if args.json:
        keep_stdout_for_json()
    remap = ["--ros-args", "-r", f"/clock:=/{ns}/clock"] if ns else []
    rclpy.init(args=["fivebar_watch"] + remap, signal_handler_options=SignalHandlerOptions.NO)
    mon = mon_mod.Monitor(namespace=f"/{ns}" if ns else "")
    ex = EventsExecutor()
    ex.add_node(mon)
    view = None
    try:
        view = live_view(args, ns)
        code = observe(mon, ex, args.timeout, "fivebar watch", sys.stderr, interrupted)
        drain(mon, ex, code)
        if code == 0 and mon.recorded_until is not None:       # a recorder beside the suite
            await_recorder(mon, ex, "fivebar watch", sys.stderr, lambda: bool(interrupted()),
                           args.recorder_wait)
        summary = mon_mod.summarize_run(mon)
        summary["cross_talk"] = cross_talk(mon, summary)
    finally:
        close_observer(ex, mon, view)
    if not args.json:
        summary.setdefault("sim_time", summary.get("t_last", 0.0))
        summary.setdefault("real_time_factor", None)
    report(summary, args.json)
    return run_status(code, summary, "fivebar watch", sys.stderr)


def cmd_topic(args):
    from .. import topic_tools
    return topic_tools.run(args)
