"""`fivebar run` (the node suite, one command) and `fivebar topic` (inspection without ros2cli)."""
from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import time

from fivebar_common.process import die_with_parent
from fivebar_dynamics.params import ParameterError
from fivebar_sim.settings import SETTINGS as DRIVE_HOST

from ..bringup import NODES, observers, parameter_files, plan_parameters, recorder_command
from .common import UsageError, add_plan_args, dump_json, keep_stdout_for_json, spec_from_args
from . import status


def config_dir():
    """The installed config/ (share/fivebar_bringup/config), else the package source's."""
    try:
        from ament_index_python.packages import get_package_share_directory
        d = os.path.join(get_package_share_directory("fivebar_bringup"), "config")
        if os.path.isfile(os.path.join(d, "suite.yaml")):
            return d
    except Exception:  # noqa: BLE001 - no ament index: fall back to the checkout
        pass
    here = os.path.dirname(os.path.abspath(__file__))
    return os.path.normpath(os.path.join(here, "..", "..", "config"))


def ros_env(domain_id):
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    prefix = sys.prefix
    paths = env.get("AMENT_PREFIX_PATH", "")
    if prefix not in paths.split(os.pathsep):
        env["AMENT_PREFIX_PATH"] = prefix + (os.pathsep + paths if paths else "")
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    # publish in the caller's thread: lower and steadier loop latency than the asynchronous default
    env.setdefault("RMW_FASTRTPS_PUBLICATION_MODE", "SYNCHRONOUS")
    return env


DOMAINS = range(100, 233)


def domain_in_use(domain: int) -> bool:
    """A DDS participant of this host is in the domain: a UDP port of the domain's range
    (7400 + 250 d .. + 249, the RTPS port mapping) is bound (/proc/net/udp, udp6)."""
    lo, hi = 7400 + 250 * domain, 7400 + 250 * domain + 249
    for name in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            with open(name) as f:
                next(f)
                for line in f:
                    port = int(line.split()[1].rsplit(":", 1)[1], 16)
                    if lo <= port <= hi:
                        return True
        except (OSError, StopIteration, ValueError, IndexError):
            continue
    return False


def default_domain():
    """A domain in 100..232 that no participant on this host uses (first free one from a
    pid-dependent start); UsageError when all are taken."""
    start = os.getpid() % len(DOMAINS)
    for i in range(len(DOMAINS)):
        d = DOMAINS[(start + i) % len(DOMAINS)]
        if not domain_in_use(d):
            return d
    raise UsageError("no free ROS_DOMAIN_ID in 100..232 on this host: give one with --domain-id")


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
    ap.add_argument("--timeout", type=float, default=300.0, help="wall-clock limit, s")
    ap.add_argument("--digest", action="store_true",
                    help="also take every joint state and report a "
                    "SHA-256 of them (lockstep determinism)")
    ap.add_argument("--json", action="store_true")
    ap.set_defaults(func=cmd_run)

    ap = sub.add_parser("watch",
                        help="observe a running suite until its "
                        "plan is done; exit status as `run`")
    ap.add_argument("--namespace", default="", help="the machine's namespace")
    ap.add_argument("--timeout", type=float, default=300.0, help="wall-clock limit, s")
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


# the drive host's settings that `fivebar run` takes as options (from fivebar_sim.settings)
RUN_SETTING_NAMES = ("mode", "rate", "hold", "torque_limit", "kp", "kd", "kp_link", "kd_link")
RUN_SETTINGS = tuple(s for s in DRIVE_HOST if s.name in RUN_SETTING_NAMES)


def option_name(s) -> str:
    return "--" + s.name.replace("_", "-")


def add_setting_option(group, s):
    """An argparse option for a setting: its type, arity and choices, its doc line, unit and
    range as help (the value is checked by the setting itself)."""
    kw = {"help": f"{s.description}" + (f" [{s.unit}]" if s.unit else "")
          + f"; valid: {s.valid_text()}", "dest": s.name}
    if s.choices is not None:
        kw["choices"] = s.choices
    elif s.kind == "floats":
        kw.update(nargs=s.length or "+", type=float,
                  metavar=tuple(f"J{i + 1}" for i in range(s.length)) if s.length else "V")
    elif s.kind in ("float", "int"):
        kw["type"] = float if s.kind == "float" else int
    group.add_argument(option_name(s), **kw)


def _shown(v):
    return " ".join(map(str, v)) if isinstance(v, (list, tuple)) else str(v)


def _overrides(args, spec, given_plan):
    """{node: {parameter: value}} of what the user gave on the command line (nothing else: the
    parameter files keep their say on the rest)."""
    sets = {"planner_node": {}, "dynamics_node": {}, "joint_sim_node": {}}
    if given_plan:
        for n, v in plan_parameters(spec).items():
            sets[n].update(v)
    from ..parameters import node_settings
    for s in RUN_SETTINGS:
        v = getattr(args, s.name)
        if v is not None:
            for n in sets:
                if s.name in node_settings(n):
                    sets[n][s.name] = list(v) if isinstance(v, tuple) else v
    sim = sets["joint_sim_node"]
    sim["wait_for_subscribers"] = observers(bool(args.record), monitor=not args.record)
    return sets


def _node_args(args, cfg, overrides_file):
    ros = ["--ros-args"] + [a for f in parameter_files(cfg) for a in ("--params-file", f)]
    for f in args.params_file:
        if not os.path.isfile(f):
            raise UsageError(f"--params-file {f}: no such file")
        ros += ["--params-file", f]
    return ros + ["--params-file", overrides_file]


def write_overrides(path, sets):
    """The command line's settings as a parameter file whose sections match the nodes in any
    namespace (/**/name), loaded last so that they win."""
    import yaml
    doc = {f"/**/{n}": {"ros__parameters": v} for n, v in sets.items() if v}
    with open(path, "w") as f:
        yaml.safe_dump(doc, f, sort_keys=True)


NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")


def _finite(name, v, lo, hi=math.inf, lo_open=False):
    if not (math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi):
        rng = f"{'>' if lo_open else '>='} {lo:g}" + (f" and <= {hi:g}" if math.isfinite(hi)
                                                      else "")
        raise UsageError(f"{name} {v!r} is invalid: must be a finite number {rng}")


def check_run_args(args):
    """The run's own options, before anything starts (the nodes check their parameters again)."""
    for s in RUN_SETTINGS:
        v = getattr(args, s.name)
        if v is not None:
            try:
                setattr(args, s.name, s.check(v))
            except ParameterError:
                raise UsageError(f"{option_name(s)} {_shown(v)} is invalid: must be "
                                 f"{s.valid_text()}") from None
    _finite("--timeout", args.timeout, 0.0, lo_open=True)
    ns = args.namespace.strip("/")
    if ns and not NAME.fullmatch(ns):
        raise UsageError(f"--namespace {args.namespace!r} is invalid: ROS names are letters, "
                         f"digits and '_' separated by '/', not starting with a digit")
    if args.record:
        from types import SimpleNamespace

        from ..recorder import RecorderError, check_output
        try:
            check_output(SimpleNamespace(output=args.record, bag_dir=None,
                                         overwrite=args.overwrite))
        except RecorderError as e:
            raise UsageError(f"--record: {e}") from None
    from ..parameters import check_file
    for f in args.params_file:
        try:
            check_file(f)
        except ParameterError as e:
            raise UsageError(f"--params-file {f}: {e}") from None


# exit codes of a child that the run stopped: clean, or ended by the stop while still importing
STOPPED = (0, -signal.SIGINT, -signal.SIGTERM)
# s of discovery in which a run in a given domain looks for another suite before it starts
PREFLIGHT_S = 3.0           # first discovery takes 1-3 s
# s of wall time the run waits, after the plan, for the recorder to take the rest
RECORDER_CATCH_UP_S = 60.0
# beyond --timeout: a run or watch still alive then is hung (traceback, status 1)
TEARDOWN_S = 300.0


class Interrupts:
    """The first SIGINT or SIGTERM since the command began, taken from its first line on (also
    where the shell left SIGINT ignored, as for a background job): a run that is still starting
    ends with 130 or 143 as surely as one that is running. Restores the old handlers on exit."""

    def __init__(self):
        self.signum = 0
        self._old = {}

    def __enter__(self):
        self._old = {s: signal.signal(s, self._take) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)

    def _take(self, signum, frame):
        self.signum = self.signum or signum

    def __call__(self) -> int:
        return self.signum


def _watchdog(timeout):
    """However the run's teardown goes, the process ends: past timeout + TEARDOWN_S every thread's
    traceback goes to stderr and the process exits with status 1."""
    import faulthandler
    faulthandler.dump_traceback_later(timeout + TEARDOWN_S, exit=True)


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
    _watchdog(args.timeout)
    domain = args.domain_id if args.domain_id is not None else default_domain()
    if not 0 <= domain <= 232:
        raise UsageError(f"--domain-id {domain} is invalid: must be 0..232")
    env = ros_env(domain)
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                           "AMENT_PREFIX_PATH", "RMW_FASTRTPS_PUBLICATION_MODE")})
    tmp = tempfile.TemporaryDirectory(prefix="fivebar_run_")
    overrides_file = os.path.join(tmp.name, "command_line.yaml")
    write_overrides(overrides_file, _overrides(args, spec, given_plan))
    ros = _node_args(args, config_dir(), overrides_file)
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


class RunSupervisor:
    """`fivebar run` once its input is checked: starts the processes (recorder first), watches
    them and the run's observer until the plan is done or something fails, stops them, and sums
    the run up with its exit status."""

    WHO = "fivebar run"

    def __init__(self, args, cmds, env, domain, ns, interrupted):
        self.args, self.cmds, self.env, self.domain, self.ns = args, cmds, env, domain, ns
        self.interrupted = interrupted  # () -> the number of the signal that stops the run
        self.log = sys.stderr
        self.procs = []
        self.started = None             # wall time of the first period the observer saw
        self.recorder_failed = None     # its exit status
        self.preflight = {}             # another suite's publishers found before the start
        self.t0 = time.monotonic()
        self.wall = 0.0
        self.mon = self.ex = None       # the run's observer and its executor (run())

    def _say(self, text):
        print(f"{self.WHO}: {text}", file=self.log)

    def _status_of(self, name):
        return next((p.returncode for n, p in self.procs if n == name), None)

    def _ended(self, name):
        return any(n == name and p.poll() is not None for n, p in self.procs)

    def check(self):
        """The run's own failures: the recorder (the run goes on unrecorded, unless no period was
        seen yet), a node that ended (2 when it refused its parameters before the start)."""
        if self.recorder_failed is None and self._ended("recorder"):
            self.recorder_failed = rc = self._status_of("recorder")
            if self.started is None and not self.mon.started():
                self._say(f"the recorder failed (status {rc}) before the first period: nothing "
                          "has moved, the run is not started")
                return status.FAILED
            self._say(f"the recorder failed (status {rc}): the run goes on unrecorded; its "
                      f"summary will cover what was written, and `fivebar mcap recover "
                      f"{self.args.record}` salvages it")
        dead = [(n, p.returncode) for n, p in self.procs
                if p.poll() is not None and n != "recorder"]
        if dead and dead[0][1] == 2 and self.started is None:
            self._say(f"{dead[0][0]} refused its parameters (its message is above)")
            return status.USAGE
        if dead:
            self._say(f"{dead[0][0]} exited with status {dead[0][1]}")
            return status.FAILED
        if self.started is None and self.mon.started():
            self.started = time.monotonic()
        return None

    def run(self) -> int:
        """Start, observe, drain and stop: the status of the run so far (observe())."""
        import rclpy
        from rclpy.experimental import EventsExecutor
        from rclpy.signals import SignalHandlerOptions

        from .. import monitor as mon_mod
        from .. import shm
        stale = shm.clean_stale()
        if stale:
            self._say(f"removed {len(stale)} shared-memory file(s) left by an earlier run")
        segments = shm.RunSegments()
        ns = self.ns
        remap = ["--ros-args", "-r", f"/clock:=/{ns}/clock"] if ns else []
        rclpy.init(args=["fivebar_run"] + remap, signal_handler_options=SignalHandlerOptions.NO)
        self.mon = mon_mod.Monitor(namespace=f"/{ns}" if ns else "", digest=self.args.digest,
                                   commands=self.args.digest, streams=not self.args.record)
        self.ex = EventsExecutor()
        self.ex.add_node(self.mon)
        code = 0
        try:
            if self.args.domain_id is not None:
                found = self._suite_already_there()
                if found:
                    self.preflight = found
                    self._say(f"another suite is already in ROS_DOMAIN_ID={self.domain}"
                              f"{' under /' + ns if ns else ''}: "
                              f"{', '.join(f'{n} publisher(s) on {t}' for t, n in found.items())}"
                              f"; nothing started")
                    return status.FOREIGN
            for name, cmd in self.cmds:
                if self.interrupted():
                    break
                p = subprocess.Popen(cmd, env=self.env, stdin=subprocess.DEVNULL,
                                     start_new_session=True, preexec_fn=die_with_parent)
                self.procs.append((name, p))
                if name == "recorder":
                    time.sleep(0.5)
            code = observe(self.mon, self.ex, self.args.timeout, self.WHO, self.log,
                           self.interrupted, self.check,
                           lambda: segments.note([os.getpid()] + self._alive_pids()))
            self.wall = time.monotonic() - (self.started or self.t0)
            drain(self.mon, self.ex, code)
            if self.args.record and code == 0:
                self._await_recorder()
        finally:
            self.mon.check_sources()
            stop_all(self.procs, spin=lambda: self.ex.spin_once(timeout_sec=0.02))
            segments.finish()
        return code

    def _await_recorder(self):
        """Before the recorder is stopped: wait until it has taken the states up to the plan's
        end (it may lag a fast lockstep run by seconds; stopped, it drains 3 s at most)."""
        await_recorder(self.mon, self.ex, self.WHO, self.log,
                       lambda: self._ended("recorder"))

    def _suite_already_there(self) -> dict:
        """Publishers of another suite, seen within PREFLIGHT_S of discovery (a domain given with
        --domain-id may hold one: lingering `ros2 run` nodes whose latched 'finished' status
        would end this run at once): a planner's status, a feedforward's windows, a sim's states
        (those unless --external-drives). A foreign publisher of plans, setpoints, commands or
        ticks alone is met during the run (cross-talk, 4), as the suite must ride through it."""
        topics = ["fivebar/planner_status", "fivebar/feedforward"]
        if not self.args.external_drives:
            topics += ["joint_states", "fivebar/end_effector"]
        end = time.monotonic() + PREFLIGHT_S
        while time.monotonic() < end and not self.interrupted():
            _spin_for(self.ex, 0.1)
            names = [self.mon.resolve_topic_name(t) for t in topics]
            found = {t: n for t in names if (n := self.mon.count_publishers(t))}
            if found:
                return found
        return {}

    def _salvage(self):
        """A failed recorder's file, rebuilt into a temporary MCAP: its path (None if nothing is
        left)."""
        import struct
        import tempfile

        from ..mcap_io import recover
        if not os.path.exists(self.args.record):
            return None
        fd, path = tempfile.mkstemp(prefix="fivebar_salvage_", suffix=".mcap")
        os.close(fd)
        try:
            recover(self.args.record, path)
        except (OSError, ValueError, struct.error) as e:
            self._say(f"nothing could be salvaged from {self.args.record}: {e}")
            os.unlink(path)
            return None
        return path

    def _alive_pids(self):
        return [p.pid for _, p in self.procs if p.poll() is None]

    def finish(self, code) -> int:
        """Summary (from the recording when there is a complete one), report, exit status."""
        from .. import monitor as mon_mod
        args = self.args
        if code == status.USAGE:
            _close(self.ex, self.mon)
            self._say("exit status 2 (bad input)")
            return code
        if self.preflight:
            _close(self.ex, self.mon)
            _report({"error": "another suite is already in the domain: nothing started",
                     "cross_talk": [f"{n} publishers on {t}" for t, n in self.preflight.items()],
                     "domain_id": self.domain, "exit_codes": {}}, args.json)
            self._say(f"exit status {code} ({status.TEXT[code]})")
            return code
        rec_status = self._status_of("recorder") or 0
        if self.recorder_failed is None and rec_status not in STOPPED:
            self.recorder_failed = rec_status          # it failed on closing the file
        complete = args.record and self.recorder_failed is None and os.path.exists(args.record)
        salvage = None if complete or not args.record else self._salvage()
        summary = mon_mod.summarize_run(self.mon, args.record if complete else salvage)
        if salvage is not None:
            os.unlink(salvage)
            summary["salvaged"] = True
            if "error" in summary:          # it names the temporary file; the user knows theirs
                summary["error"] = summary["error"].replace(salvage, args.record)
                self._say(f"nothing of the plan is in what the recorder wrote: "
                          f"{summary['error']}")
            else:
                self._say(f"the summary covers the part of the recording that was written (up "
                          f"to t = {summary.get('t_last', 0.0):.3f} s)")
        sim = summary.get("sim", {})
        rtf = sim.get("real_time_factor")
        summary.update(wall_time=self.wall, sim_time=summary.get("t_last", 0.0),
                       real_time_factor=float(rtf) if rtf not in (None, "nan") else None,
                       mode=sim.get("mode", args.mode), composed=args.composed,
                       domain_id=self.domain, exit_codes={n: p.returncode for n, p in self.procs})
        summary["cross_talk"] = cross_talk(self.mon, summary)
        if args.record:
            summary.update(record=args.record, recorder_failed=self.recorder_failed is not None)
        _close(self.ex, self.mon)
        _report(summary, args.json)
        if self.recorder_failed is not None:
            self._say(f"the recording {args.record} is incomplete (the recorder failed)")
            code = code or status.FAILED
        return run_status(code, summary, self.WHO, self.log)


def run_status(code, summary, who, log):
    """The exit status of a run from its summary (README: exit status), printed when not 0."""
    bad = {n: rc for n, rc in summary.get("exit_codes", {}).items()
           if rc not in STOPPED and n != "recorder"}
    if bad:
        print(f"{who}: node(s) ended with a status: {bad}", file=log)
        code = code or status.FAILED
    if str((summary.get("sim") or {}).get("level")) == "2" and not code:
        print(f"{who}: the drives report an error: {summary['sim'].get('message')}", file=log)
        code = status.FAILED                # a latched fault, reported after the plan's end
    if summary.get("cross_talk"):
        print(f"{who}: messages from another source: {'; '.join(summary['cross_talk'])}", file=log)
        code = code or status.FOREIGN
    if summary.get("incomplete"):
        drives = drives_verdict(summary)
        print(f"{who}: the observed data is incomplete ({summary['incomplete']}): no verdict "
              f"from it; {drives['text']}", file=log)
        summary["drives_verdict"] = drives
        code = code or status.FAILED
    if code == 0 and not summary.get("reached_goal"):
        code = status.GOAL_MISSED
    if code:
        print(f"{who}: exit status {code} ({status.TEXT.get(code, 'failed')})", file=log)
    return code


def await_recorder(mon, ex, who, log, ended=lambda: False, limit=None):
    """Wait until the recorder (its fivebar/recorder_progress) has taken the sim's streams up to
    the plan's end, at most `limit` s (RECORDER_CATCH_UP_S), or until ended()."""
    limit = RECORDER_CATCH_UP_S if limit is None else limit
    t0 = time.monotonic()
    said = False
    while not mon.recorder_done() and time.monotonic() - t0 < limit and not ended():
        if not said and time.monotonic() - t0 > 1.0:
            said = True
            print(f"{who}: the plan is done; waiting for the recorder to take the rest", file=log)
        _spin_for(ex, 0.05)
    if not mon.recorder_done() and not ended():
        print(f"{who}: the recorder did not reach the plan's end within {limit:g} s", file=log)


def drives_verdict(summary) -> dict:
    """The goal judged from the drives' own report at the plan's end (their C), for a run whose
    observers' data is incomplete."""
    from fivebar_sim.metrics import GOAL_TOLERANCE
    sim = summary.get("sim") or {}
    try:
        c = (float(sim["c_x"]), float(sim["c_y"]))
        t = float(sim["sim_time"])
    except (KeyError, TypeError, ValueError):
        return {"reached_goal": None, "text": "the drives sent no report of C either"}
    goal = summary.get("goal")
    if goal is None or not all(math.isfinite(v) for v in c):
        return {"reached_goal": None, "text": f"the drives report C = {c} at t = {t:g} s"}
    d = math.hypot(c[0] - goal[0], c[1] - goal[1])
    ok = d < GOAL_TOLERANCE
    return {"reached_goal": ok, "goal_distance": d, "C": list(c), "t": t,
            "text": f"the drives report C = ({c[0]:.6f}, {c[1]:.6f}) m at t = {t:g} s: goal "
                    f"{'reached' if ok else 'NOT reached'} (distance {d:.3e} m)"}


def _spin_for(ex, seconds):
    """Serve every callback that comes within `seconds` (one call, not one per message: the
    observer takes a message per period)."""
    from rclpy.task import Future
    ex.spin_until_future_complete(Future(), timeout_sec=seconds)


def observe(mon, ex, timeout, who, log, interrupted, check=None, every_second=None):
    """Spin the run's observer until the plan is done (0), the drives report an ERROR or no end
    comes within timeout s (1), interrupted() returns the number of a signal that came (128 +
    that number: 130 for SIGINT, 143 for SIGTERM), or check() returns a status."""
    t0, next_check = time.monotonic(), 0.0
    while True:
        _spin_for(ex, 0.05)
        mon.arm()
        if time.monotonic() >= next_check:
            next_check = time.monotonic() + 1.0
            mon.check_sources()
            if every_second is not None:
                every_second()
        signum = interrupted()
        if signum:
            print(f"{who}: {signal.Signals(signum).name}, stopping", file=log)
            return status.of_signal(signum)
        verdict = check() if check is not None else None
        if verdict is not None:
            return verdict
        if mon.sim_diag.get("level") == 2:         # a fault weighs more than a plan's end
            print(f"{who}: the drives report an error: {mon.sim_diag.get('message')}", file=log)
            return status.FAILED
        if mon.finished():
            return 0
        if time.monotonic() - t0 > timeout:
            why = mon.sim_diag.get("waiting_for")
            seen = (f"the drives wait for {why}" if why else
                    f"drives at t = {mon.sim_diag['sim_time']} s" if "sim_time" in mon.sim_diag
                    else "no diagnostics from the drives")
            plan = "plan seen" if mon.plan_doc is not None else "no plan seen"
            print(f"{who}: no end of plan after {timeout:g} s ({seen}; {plan})", file=log)
            return status.FAILED


def drain(mon, ex, code):
    """Take what is in flight: 0.5 s, and up to 10 s more until the streams reach the end."""
    end = time.monotonic() + 0.5
    while time.monotonic() < end or (code == 0 and not mon.streams_complete() and time.monotonic()
                                     < end + 10):
        _spin_for(ex, 0.05)


def cmd_watch(args):
    """Observe a running suite until its plan is done (or its drives fail), then summarise it
    with the exit status of `fivebar run`: what the launch file runs beside the nodes."""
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
    _watchdog(args.timeout)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if args.json:
        keep_stdout_for_json()
    remap = ["--ros-args", "-r", f"/clock:=/{ns}/clock"] if ns else []
    rclpy.init(args=["fivebar_watch"] + remap, signal_handler_options=SignalHandlerOptions.NO)
    mon = mon_mod.Monitor(namespace=f"/{ns}" if ns else "")
    ex = EventsExecutor()
    ex.add_node(mon)
    try:
        code = observe(mon, ex, args.timeout, "fivebar watch", sys.stderr, interrupted)
        drain(mon, ex, code)
        if code == 0 and mon.recorded_until is not None:       # a recorder beside the suite
            await_recorder(mon, ex, "fivebar watch", sys.stderr, lambda: bool(interrupted()))
        summary = mon_mod.summarize_run(mon)
        summary["cross_talk"] = cross_talk(mon, summary)
    finally:
        _close(ex, mon)
    if not args.json:
        summary.setdefault("sim_time", summary.get("t_last", 0.0))
        summary.setdefault("real_time_factor", None)
    _report(summary, args.json)
    return run_status(code, summary, "fivebar watch", sys.stderr)


def _close(ex, mon):
    """Take the run's observer down with its rclpy context."""
    import rclpy
    ex.remove_node(mon)
    mon.destroy_node()
    rclpy.try_shutdown()


def _report(summary, as_json):
    if as_json:
        dump_json(summary)
    else:
        print_run(summary)


def cross_talk(mon, summary) -> list:
    """What says that something besides this run's nodes published on its topics."""
    out = [f"{n} publishers on {t}" for t, n in mon.check_sources().items()]
    out += summary.get("recording_cross_talk", [])
    if mon.bad_messages:
        out.append(f"{mon.bad_messages} malformed plan or status message(s)")
    for who, key, what in (("sim", "conflicting_commands", "conflicting drive commands"),
                           ("dynamics", "plans_refused", "plans refused while one was running")):
        n = int(summary.get(who, {}).get(key, 0) or 0)
        if n:
            out.append(f"{n} {what}")
    return out


def stop_all(procs, timeout=10.0, spin=None):
    """SIGTERM every child: once rclpy is up, a node takes it as SIGINT (a clean shutdown: the
    nodes publish their last diagnostics, which spin() takes in the meantime); a child still
    importing ends at once, without a KeyboardInterrupt traceback. Then SIGKILL if they hang."""
    for _, p in procs[::-1]:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + timeout
    while any(p.poll() is None for _, p in procs) and time.monotonic() < deadline:
        spin() if spin is not None else time.sleep(0.02)
    for _, p in procs:
        if p.poll() is None:
            p.kill()
    for _, p in procs:
        p.wait()
    if spin is not None:
        end = time.monotonic() + 0.2
        while time.monotonic() < end:
            spin()


def print_run(s):
    if "error" in s:
        print(f"run: {s['error']}")
        return
    print(f"case {s['case']} (plan {s['plan_id']}, degree {s['degree']}): {s['samples']} "
          f"end-effector samples, t = {s['t_first']:.3f} .. {s['t_last']:.3f} s")
    cr = f", at the crossing {s['ee_error_crossing']:.3e} m" if "ee_error_crossing" in s else ""
    print(f"  end-effector error: max {s['ee_error_max']:.3e} m, rms {s['ee_error_rms']:.3e} "
          f"m{cr}, final {s['ee_error_end']:.3e} m")
    print(f"  final C = ({s['final_C'][0]:.6f}, {s['final_C'][1]:.6f}) m, goal "
          f"{ {True: 'reached', False: 'NOT reached'}.get(s['reached_goal'], 'unknown')}; "
          f"assembly {s['assembly_before']} "
          f"-> {s['assembly_after']} ({s['type2_crossings']} type 2 crossing(s))")
    if "peak_command" in s:
        print(f"  peak command |tau| = {s['peak_command'][0]:.5g}, {s['peak_command'][1]:.5g} N m "
              f"(over the plan; {s['commands']} commands received)")
    rtf = f"{s['real_time_factor']:.2f}x" if s.get("real_time_factor") else "?"
    print(f"  {s['sim_time']:.3f} s of sim time, {rtf} real time while stepping")


def cmd_topic(args):
    from .. import topic_tools
    return topic_tools.run(args)
