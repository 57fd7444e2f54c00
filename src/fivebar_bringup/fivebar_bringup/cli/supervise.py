"""Supervision of a run: its processes started, watched and stopped; the run's observer spun
until the plan is done or something fails; signals and a watchdog so that it always ends."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from fivebar_common.process import die_with_parent

from . import status
from .common import UsageError
from .domains import nobody_to_discover
from .report import report
from .status import STOPPED, cross_talk, run_status


# s of discovery in which a run in a given domain looks for another suite before it starts
PREFLIGHT_S = 3.0           # first discovery takes 1-3 s
# beyond --timeout: a run or watch still alive then is hung (traceback, status 1)
TEARDOWN_S = 300.0
# how long the children have to end after the run's SIGTERM before they are killed
STOP_WAIT_S = 10.0
# after the plan's end, before the stop: what other topics published with the last states
# (0.5 s before: a lockstep case D ran 2700-4100 periods past its 2000; now 600-1300)
DRAIN_S = 0.1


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


def watchdog(timeout):
    """However the run's teardown goes, the process ends: past timeout + TEARDOWN_S every thread's
    traceback goes to stderr and the process exits with status 1."""
    import faulthandler
    faulthandler.dump_traceback_later(timeout + TEARDOWN_S, exit=True)


class DrivesActivation:
    """The managed drives' transitions, as the run drives them: configure once their
    change_state service is up, then activate (lifecycle_msgs/srv/ChangeState)."""

    STEPS = ("configure", "activate")

    def __init__(self, node, name):
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState
        self.request = ChangeState.Request
        self.ids = {"configure": Transition.TRANSITION_CONFIGURE,
                    "activate": Transition.TRANSITION_ACTIVATE}
        self.client = node.create_client(ChangeState, f"{name}/change_state")
        self.name = name
        self.step = 0
        self.future = None
        self.failed = None              # the transition the drives refused

    @property
    def done(self) -> bool:
        return self.step == len(self.STEPS)

    def poll(self):
        """Advance when the service is up and the last transition has succeeded."""
        if self.done or self.failed:
            return
        if self.future is None:
            if self.client.service_is_ready():
                req = self.request()
                req.transition.id = self.ids[self.STEPS[self.step]]
                self.future = self.client.call_async(req)
            return
        if self.future.done():
            res = self.future.result()
            if res is None or not res.success:
                self.failed = self.STEPS[self.step]
            self.step += 1
            self.future = None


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
        self.recorder_behind = None     # what it had not taken when the run gave up waiting
        self.preflight = {}             # another suite's publishers found before the start
        self.t0 = time.monotonic()
        self.wall = 0.0
        # the run's observer, its executor and its live view (run())
        self.mon = self.ex = self.view = None
        self.activation = None          # the drives' transitions, when the run starts them
        self.killed = []                # children still alive STOP_WAIT_S after the stop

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
        if self.activation is not None:
            self.activation.poll()
            if self.activation.failed == "configure":       # initial_position, drive.*, ...
                self._say("the drives refused to configure: a parameter their log names; "
                          "nothing has moved")
                return status.USAGE
            if self.activation.failed:
                self._say(f"the drives refused to {self.activation.failed} (their log says "
                          f"why): nothing has moved")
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
        look = self.args.domain_id is not None and not nobody_to_discover(self.env, self.domain)
        remap = ["--ros-args", "-r", f"/clock:=/{ns}/clock"] if ns else []
        rclpy.init(args=["fivebar_run"] + remap, signal_handler_options=SignalHandlerOptions.NO)
        self.mon = mon_mod.Monitor(namespace=f"/{ns}" if ns else "", digest=self.args.digest,
                                   commands=self.args.digest, streams=not self.args.record)
        if any(name in ("joint_sim_node", "composed") for name, _ in self.cmds):
            self.activation = DrivesActivation(self.mon, f"/{ns}/joint_sim_node" if ns
                                               else "/joint_sim_node")
        self.ex = EventsExecutor()
        self.ex.add_node(self.mon)
        code = 0
        try:
            self.view = live_view(self.args, ns)
            if look:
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
            if self.view is not None:       # the observer goes first: no reader of the nodes'
                self.view.close()           # topics is left in the view while they stop
                self.view = None
            self.killed = stop_all(self.procs, spin=lambda: self.ex.spin_once(timeout_sec=0.02))
            segments.finish()
        return code

    def _await_recorder(self):
        """Before the recorder is stopped: wait until it has taken the states up to the plan's
        end (it may lag a fast lockstep run by seconds; stopped, it drains 3 s at most)."""
        self.recorder_behind = await_recorder(self.mon, self.ex, self.WHO, self.log,
                                              lambda: self._ended("recorder"),
                                              self.args.recorder_wait)

    def _suite_already_there(self) -> dict:
        """Publishers of another suite, seen within PREFLIGHT_S of discovery (a domain given with
        --domain-id may hold one: lingering `ros2 run` nodes whose latched 'finished' status
        would end this run at once): a planner's status, a feedforward's windows, a sim's states
        (those unless --external-drives). A foreign publisher of plans, setpoints, commands or
        ticks alone is met during the run (cross-talk, 4), as the suite must ride through it.
        Not looked for when nobody_to_discover(): then nothing is there to be seen."""
        topics = ["fivebar/planner_status", "fivebar/feedforward"]
        if not self.args.external_drives:
            topics += ["joint_states", "fivebar/end_effector"]
        end = time.monotonic() + PREFLIGHT_S
        while time.monotonic() < end and not self.interrupted():
            spin_for(self.ex, 0.1)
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
            close_observer(self.ex, self.mon, self.view)
            self._say("exit status 2 (bad input)")
            return code
        if self.preflight:
            close_observer(self.ex, self.mon, self.view)
            report({"error": "another suite is already in the domain: nothing started",
                    "cross_talk": [f"{n} publishers on {t}" for t, n in self.preflight.items()],
                    "domain_id": self.domain, "exit_codes": {}}, args.json)
            self._say(f"exit status {code} ({status.TEXT[code]})")
            return code
        rec_status = self._status_of("recorder") or 0
        if self.recorder_failed is None and rec_status not in STOPPED:
            self.recorder_failed = rec_status          # on closing the file, or at the end
            self._say(f"the recorder failed (status {rec_status}) as the run ended")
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
                       domain_id=self.domain, exit_codes={n: p.returncode for n, p in self.procs},
                       killed_at_stop=self.killed)
        summary["cross_talk"] = cross_talk(self.mon, summary)
        if self.recorder_behind and self.recorder_failed is None:
            cov = summary.get("coverage") or {}
            lost = (f"; {cov['samples_missing']} of {cov['samples_expected']} end-effector "
                    f"samples of the plan are missing" if cov.get("samples_missing") else "")
            summary["incomplete"] = (f"the recording {args.record} is incomplete: "
                                     f"{self.recorder_behind}{lost}")
            summary["reached_goal"] = None
        if args.record:
            summary.update(record=args.record, recorder_failed=self.recorder_failed is not None)
        close_observer(self.ex, self.mon, self.view)
        report(summary, args.json)
        if self.recorder_failed is not None:
            self._say(f"the recording {args.record} is incomplete (the recorder failed)")
            code = code or status.FAILED
        return run_status(code, summary, self.WHO, self.log)


def await_recorder(mon, ex, who, log, ended, limit):
    """Wait until the recorder (its fivebar/recorder_progress) has taken the sim's streams up to
    the plan's end, at most `limit` s (--recorder-wait), or until ended(). Returns what it had
    not taken when the wait was given up ('' when it caught up or ended)."""
    t0 = time.monotonic()
    said = False
    while not mon.recorder_done() and time.monotonic() - t0 < limit and not ended():
        if not said and time.monotonic() - t0 > 1.0:
            said = True
            print(f"{who}: the plan is done; waiting for the recorder to take the rest", file=log)
        spin_for(ex, 0.05)
    if mon.recorder_done() or ended():
        return ""
    end = mon.t_end_ns()
    took = ("nothing of the streams" if mon.recorded_until is None else
            f"the streams up to t = {mon.recorded_until * 1e-9:.3f} s")
    behind = (f"the recorder took {took} and did not reach the plan's end"
              f"{'' if end is None else f' (t = {end * 1e-9:.3f} s)'} "
              f"within {limit:g} s")
    print(f"{who}: {behind}", file=log)
    return behind


def spin_for(ex, seconds):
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
        spin_for(ex, 0.05)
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
        if mon.sim_error is not None:             # a fault weighs more than a plan's end
            print(f"{who}: the drives report an error: {mon.sim_error.get('message')}", file=log)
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
    """Take what is in flight: DRAIN_S, and up to 10 s more until the streams reach the end (the
    verdict's report of the drives came before: observe())."""
    end = time.monotonic() + DRAIN_S
    while time.monotonic() < end or (code == 0 and not mon.streams_complete() and time.monotonic()
                                     < end + 10):
        spin_for(ex, 0.05)


def live_view(args, ns):
    """The live view (fivebar_bringup.live) of `--foxglove`, on a thread of its own
    (ViewThread); None without the option."""
    if args.foxglove is None:
        return None
    try:
        from ..live import LiveView, ViewThread
    except ImportError as e:
        raise UsageError(f"--foxglove needs foxglove-sdk (pip install foxglove-sdk==0.30.3): "
                         f"{e}") from None
    port = args.foxglove
    try:
        return ViewThread(lambda: LiveView(
            namespace=f"/{ns}" if ns else "", host=args.foxglove_host, port=port,
            page_port=port + 1 if port else 0, rate=args.live_rate,
            mode=getattr(args, "mode", None)))
    except (RuntimeError, OSError) as e:         # the port is taken, the address not ours
        raise UsageError(f"--foxglove {port} on {args.foxglove_host}: cannot serve: {e}") \
            from None


def close_observer(ex, mon, view=None):
    """Take the run's observer (and its live view) down with its rclpy context."""
    import rclpy

    from fivebar_common.ros_node import release
    if view is not None:
        view.close()
    release(ex)
    mon.destroy_node()
    rclpy.try_shutdown()


def stop_all(procs, timeout=STOP_WAIT_S, spin=None) -> list:
    """SIGTERM every child: once rclpy is up, a node takes it as SIGINT (a clean shutdown: the
    nodes publish their last diagnostics, which spin() takes in the meantime); a child still
    importing ends at once, without a KeyboardInterrupt traceback. Then SIGKILL if they hang:
    the names of those killed."""
    for _, p in procs[::-1]:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + timeout
    while any(p.poll() is None for _, p in procs) and time.monotonic() < deadline:
        spin() if spin is not None else time.sleep(0.02)
    killed = [n for n, p in procs if p.poll() is None]
    for _, p in procs:
        if p.poll() is None:
            p.kill()
    for _, p in procs:
        p.wait()
    if spin is not None:
        end = time.monotonic() + 0.2
        while time.monotonic() < end:
            spin()
    return killed
