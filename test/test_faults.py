"""Fault injection on real DDS, each in a domain of its own: foreign and future-stamped messages,
bad plans, a frozen or restarted node, two runs in one domain. Each asserts what the suite does,
how it reports it and the exit status (README, fault table)."""
import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import time

import pytest

from rosutil import BIN, children, cmdline, domain_id, env, node, wait_for

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]


class Injector:
    """A foreign node in the run's domain; `fivebar run` started beside it, its output kept."""

    def __init__(self, d):
        import rclpy
        os.environ.update(env(d))
        rclpy.init()
        self.rclpy = rclpy
        self.d = d
        self.n = rclpy.create_node("injector")
        self.clock_ns = 0
        # stamps of the ticks this node sends itself: not the run's time
        self.own = set()
        from rosgraph_msgs.msg import Clock

        from fivebar_common.ros_interface import stamp_to_ns
        from fivebar_common.ros_node import QOS_STREAM

        def on_clock(m):
            t = stamp_to_ns(m.clock)
            if t not in self.own:
                self.clock_ns = max(self.clock_ns, t)
        self.n.create_subscription(Clock, "/clock", on_clock, QOS_STREAM)

    def publisher(self, msg_type, topic, qos=None):
        from fivebar_common.ros_node import QOS_STREAM
        return self.n.create_publisher(msg_type, topic, qos or QOS_STREAM)

    def run(self, tmp_path, *args, every=0.05, action=None, during=None):
        """`fivebar run ARGS --json --domain-id d`; action(wall_s) every `every` s, during(proc)
        once per loop; returns (exit status, summary or None, stderr)."""
        out, err = tmp_path / "out.json", tmp_path / "err.log"
        with open(out, "w") as fo, open(err, "w") as fe:
            p = subprocess.Popen([os.path.join(BIN, "fivebar"), "run", *args, "--json",
                                  "--domain-id", str(self.d)],
                                 stdout=fo, stderr=fe, env=env(self.d))
            t0 = time.monotonic()
            next_act = t0
            while p.poll() is None and time.monotonic() - t0 < 240:
                self.rclpy.spin_once(self.n, timeout_sec=0.01)
                if action is not None and time.monotonic() >= next_act:
                    next_act += every
                    action(time.monotonic() - t0)
                if during is not None:
                    during(p)
            if p.poll() is None:
                p.kill()
            p.wait()
        text = out.read_text()
        return p.returncode, (json.loads(text) if text.strip() else None), err.read_text()

    def close(self):
        self.n.destroy_node()
        self.rclpy.try_shutdown()


@pytest.fixture
def injector():
    inj = Injector(domain_id())
    yield inj
    inj.close()


def _setpoint_window(stamp_ns, rows=20):
    import numpy as np

    from fivebar_common.cdr import encode_window
    from fivebar_common.ros_interface import FRAME, SETPOINT_CHANNELS
    values = np.zeros((rows, len(SETPOINT_CHANNELS)))
    return encode_window(stamp_ns, FRAME, SETPOINT_CHANNELS, 1_000_000, values)


@pytest.mark.realtime
def test_future_stamps_and_clock_jumps_move_no_node_for_good(injector, tmp_path):
    """Throughout a realtime run: /clock ticks 5 s and 1 ms ahead and setpoint windows 20 s ahead.
    The planner drops the unconfirmed jumps, the dynamics node rejects the windows, the plan is
    followed as without them, and the run reports the foreign source with status 4."""
    from rosgraph_msgs.msg import Clock
    from trajectory_msgs.msg import JointTrajectory

    from fivebar_common.cdr import encode_clock
    clock = injector.publisher(Clock, "/clock")
    sp = injector.publisher(JointTrajectory, "fivebar/setpoint")
    sent = []

    def act(_):
        t = injector.clock_ns
        injector.own.update((t + 5_000_000_000, t + 1_000_000))
        clock.publish(encode_clock(t + 5_000_000_000))
        clock.publish(encode_clock(t + 1_000_000))
        sp.publish(_setpoint_window(t + 20_000_000_000))
        sent.append(t)
    status, s, err = injector.run(tmp_path, "--case", "D", "--mode", "realtime", action=act)
    assert status == 4, err[-3000:]
    assert len(sent) > 20
    assert s["reached_goal"] and s["ee_error_max"] <= 1e-6 and s["assembly_after"] == "right", {
        k: s.get(k) for k in ("goal_distance", "ee_error_max", "assembly_after", "sim",
                              "dynamics", "final_C")}
    assert int(s["sim"]["underruns"]) == 0 and int(s["sim"]["late_commands"]) == 0
    assert "rejected a message (setpoint from the future)" in err
    assert "rejected a message (clock jump)" in err
    assert "publishers on /clock" in err and "exit status 4" in err


@pytest.mark.realtime
def test_bad_and_second_plans_are_refused(injector, tmp_path):
    """A malformed plan latched before the run, then again and again a plan with duration -1 and
    a valid plan of another case (t_start 0): all refused with their reasons (a second plan
    while one runs; later, a plan that starts before the commands already sent); the run follows
    case D's plan exactly, its summary names that plan, and it ends with status 4."""
    from std_msgs.msg import String

    from fivebar_dynamics.params import RobotParams
    from fivebar_dynamics.plan_document import plan_document
    from fivebar_common.ros_node import QOS_LATCHED
    from fivebar_planner.plan import build_plan, case_spec
    pub = injector.publisher(String, "fivebar/plan", QOS_LATCHED)
    pub.publish(String(data="{not json"))
    other = plan_document(build_plan(case_spec("B"), RobotParams()), 0.0, 1000.0)
    negative = json.loads(json.dumps(other))
    negative["spec"]["duration"] = -1
    negative["plan_id"] = "negative"

    def act(t):
        # once the plan runs (sim time, not wall time: a loaded host starts the run later)
        if injector.clock_ns > 500_000_000:
            pub.publish(String(data=json.dumps(negative)))
            pub.publish(String(data=json.dumps(other)))
    status, s, err = injector.run(tmp_path, "--case", "D", "--duration", "6", "--crossing-times",
                                  "3",
                                  "--crossing-speeds", "0.3333333333333333", "--mode", "realtime",
                                  action=act, every=0.2)
    assert status == 4, err[-3000:]
    # within 0.1 mm: when the foreign plan came first, the periods served before the switch came
    # from the setpoints' own jets (the torque at the instant instead of the period's mean)
    assert (s["case"] == "D" and s["reached_goal"] and s["ee_error_max"] <= 1e-4 and s["duration"]
            == 6.0)
    assert all(rc in (0, -2) for rc in s["exit_codes"].values())
    # on a failure, the run's lines about plans (not an elided repr of all its stderr)
    about_plans = "\n".join(ln for ln in err.splitlines() if "plan" in ln)[-4000:]
    assert "plan spec.duration = -1 is out of range: must be > 0" in err, about_plans
    assert (f"rejected a message (second plan): plan {other['plan_id']} arrived while plan"
            in err), about_plans
    assert (f"plan {other['plan_id']} starts at t = 0 s, not after the commands already sent"
            in err), about_plans
    assert int(s["dynamics"]["plans_refused"]) >= 2


@pytest.mark.realtime
def test_a_second_command_source_is_detected(injector, tmp_path):
    """Another publisher sends 20 N m commands for the periods ahead: the drives count the
    conflicting commands and warn, and the run ends with status 4 instead of 0."""
    from trajectory_msgs.msg import JointTrajectory

    from fivebar_common.cdr import encode_window
    pub = injector.publisher(JointTrajectory, "fivebar/joint_command")
    import numpy as np

    def act(_):
        k = injector.clock_ns // 1_000_000 + 500
        pub.publish(encode_window(k * 1_000_000, "base", ("motor_1", "motor_2"), 1_000_000,
                                  np.zeros((5, 2)), np.zeros((5, 2)), np.full((5, 2), 20.0)))
    status, s, err = injector.run(tmp_path, "--case", "D", "--mode", "realtime", action=act)
    assert status == 4, err[-3000:]
    assert int(s["sim"]["conflicting_commands"]) > 0
    assert "2 publishers on fivebar/joint_command" in err and "conflicting drive commands" in err


@pytest.mark.realtime
def test_two_runs_in_one_domain_do_not_both_pass(tmp_path):
    """Two runs given one ROS_DOMAIN_ID: the later one finds the first's suite and starts
    nothing (4), or, where discovery between the runs is late, the two disturb each other: never
    may both exit 0, and each that fails says why."""
    d = domain_id()
    cmd = [os.path.join(BIN, "fivebar"), "run", "--mode", "realtime", "--domain-id", str(d)]
    # run a follows an 8 s law (case D's path); b starts once a's drives run
    err_file = tmp_path / "a.log"
    with open(err_file, "w") as fa:
        a = subprocess.Popen(cmd + ["--duration", "8", "--crossing-times", "4",
                                    "--crossing-speeds", "0.125"], stdout=subprocess.DEVNULL,
                             stderr=fa, text=True, env=env(d))
    assert wait_for(lambda: "first period at t = " in err_file.read_text(), 90)
    b = subprocess.run(cmd + ["--case", "B"], capture_output=True, text=True, env=env(d),
                       timeout=200)
    a.wait(timeout=200)
    err_a = err_file.read_text()
    assert (a.returncode, b.returncode) != (0, 0), (err_a[-2000:], b.stderr[-2000:])
    for rc, err in ((a.returncode, err_a), (b.returncode, b.stderr)):
        assert rc in (0, 1, 4), err[-3000:]
        if rc:
            assert re.search(r"another suite is already|messages from another source|the drives "
                             r"report an error", err), err[-3000:]
    if b.returncode == 4 and "another suite is already" in b.stderr:
        assert a.returncode == 0, err_a[-3000:]            # refused: the first undisturbed


def _two_robots_side_by_side(tmp_path, mode, alone_digests=None, alone_d=None):
    """`fivebar run --namespace robot1 --case D` and `--namespace robot2 --case B` at once in one
    domain, recorded: both reach their goals (0), neither counts the other's /diagnostics as a
    second source, each file holds only its robot's topics (and /diagnostics), each summary is
    its own case, 0 underruns and 0 late commands; in lockstep each robot's joint states are those
    of its case run alone (digest), in realtime robot1 has a state for every period of case D and
    the offline plant's error (1e-9 m; alone_d: (count, error)) (before: both exited 4, '6
    publishers on /diagnostics', and the recorders took both robots)."""
    from fivebar_bringup.analysis import analyze
    d = domain_id()
    runs = {}
    for ns, case in (("robot1", "D"), ("robot2", "B")):
        rec = tmp_path / f"{ns}.mcap"
        err = open(tmp_path / f"{ns}.log", "w")
        runs[ns] = (subprocess.Popen(
            [os.path.join(BIN, "fivebar"), "run", "--case", case, "--namespace", ns,
             "--mode", mode, "--domain-id", str(d), "--record", str(rec), "--json",
             "--digest"],
            stdout=subprocess.PIPE, stderr=err, text=True, env=env(d)), rec, case, err)
    for ns, (p, rec, case, err) in runs.items():
        out, _ = p.communicate(timeout=200)
        err.close()
        log = (tmp_path / f"{ns}.log").read_text()
        assert p.returncode == 0, log[-3000:]
        s = json.loads(out)
        assert s["case"] == case and s["reached_goal"] and s["cross_talk"] == [], s
        topics = {t["topic"] for t in analyze(rec)["topics"]}
        assert all(t.startswith(f"/{ns}/") or t == "/diagnostics" for t in topics), topics
        assert f"/{ns}/joint_states" in topics and f"/{ns}/clock" in topics
        assert int(s["sim"]["underruns"]) == 0 and int(s["sim"]["late_commands"]) == 0, s["sim"]
        if mode == "lockstep":
            assert (s["joint_states_digest"], s["joint_states_count"]) == alone_digests[case]
        elif case == "D":
            assert s["joint_states_count"] == alone_d[0], s
            assert s["ee_error_max"] == pytest.approx(alone_d[1], abs=1e-9), s


def test_two_robots_side_by_side_in_one_domain(tmp_path, alone_digests):
    _two_robots_side_by_side(tmp_path, "lockstep", alone_digests)


test_two_robots_side_by_side_in_one_domain.__doc__ = _two_robots_side_by_side.__doc__


@pytest.mark.realtime
@pytest.mark.alone
def test_two_realtime_robots_side_by_side_in_one_domain(tmp_path, paper, plans):
    """As in lockstep, in realtime, with the planner's default 1 s of setpoints ahead: two
    realtime suites, their recorders and runs on this 2-core host (the drives' node takes every
    waiting command before it publishes more states, and its /clock is the servo loop's: see
    drive_hosts.RealtimeHost)."""
    from fivebar_sim.simulate import SimConfig, simulate
    cfg = SimConfig()
    alone = simulate(paper, plans["D"], cfg).summary["ee_error_max"]
    _two_robots_side_by_side(tmp_path, "realtime",
                             alone_d=(round(plans["D"].T / cfg.period) + 1, alone))


def test_a_bag_of_two_robots_needs_a_namespace():
    from fivebar_bringup.analysis import AnalysisError, _suffix
    topics = {"/robot1/joint_states": 0, "/robot2/joint_states": 0, "/diagnostics": 0}
    with pytest.raises(AnalysisError, match="several robots.*/robot1, /robot2.*--namespace"):
        _suffix(topics, "joint_states")
    assert _suffix(topics, "joint_states", "robot2") == "/robot2/joint_states"
    assert _suffix(topics, "diagnostics", "robot2") == "/diagnostics"
    assert _suffix({"/joint_states": 0}, "joint_states", "") == "/joint_states"


def test_a_run_picks_a_free_domain():
    from fivebar_bringup.cli.domains import DOMAINS, default_domain, domain_in_use
    busy = DOMAINS[os.getpid() % len(DOMAINS)]            # where default_domain() starts looking
    p = node("planner_node", domain=busy)
    try:
        assert wait_for(lambda: domain_in_use(busy), timeout=30)
        assert default_domain() != busy
    finally:
        p.stop()


def test_the_preflight_is_skipped_only_when_nobody_can_be_discovered():
    """A domain whose RTPS ports no socket of this host holds, with discovery kept on this host,
    has nobody to look for (no 3 s preflight); a bound port of its range, a wider discovery
    range or static peers each mean someone may be there."""
    import socket

    from fivebar_bringup.cli.domains import DOMAINS, domain_in_use, nobody_to_discover
    d = next(d for d in DOMAINS[::-1] if not domain_in_use(d))
    local = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    assert nobody_to_discover(local, d)
    assert nobody_to_discover({"ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF"}, d)
    for wider in ({}, {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"},
                  {**local, "ROS_STATIC_PEERS": "192.168.7.2"}):
        assert not nobody_to_discover(wider, d), wider
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 7400 + 250 * d + 11))       # a participant's unicast port there
        assert not nobody_to_discover(local, d)
    assert nobody_to_discover(local, d)


def _child(parent, name):
    out = subprocess.run(["pgrep", "-P", str(parent.pid), "-f", name], capture_output=True,
                         text=True).stdout.split()
    return int(out[0]) if out else None


def _cont(frozen):
    """SIGCONT the frozen process once (it may be gone: then nothing)."""
    if "pid" in frozen and "cont" not in frozen:
        frozen["cont"] = True
        try:
            os.kill(frozen["pid"], signal.SIGCONT)
        except ProcessLookupError:
            pass


@pytest.mark.realtime
def test_frozen_dynamics_node_trips_the_drives(injector, tmp_path):
    """SIGSTOP of the dynamics node in realtime: the drives run on the buffered commands, then
    hold for underrun_hold periods and stop safely (ERROR); the run ends at once with status 1."""
    frozen = {}

    def during(p):
        if "t" not in frozen and injector.clock_ns > 2_000_000_000:
            pid = _child(p, "dynamics_node")
            if pid:
                os.kill(pid, signal.SIGSTOP)
                frozen.update(t=injector.clock_ns, pid=pid, wall=time.monotonic())
        elif "t" in frozen and "cont" not in frozen and time.monotonic() > frozen["wall"] + 3.0:
            _cont(frozen)
    status, s, err = injector.run(tmp_path, "--case", "D", "--duration", "10", "--crossing-times",
                                  "5",
                                  "--crossing-speeds", "0.2", "--mode", "realtime", during=during)
    _cont(frozen)
    assert status == 1, err[-3000:]
    assert ("fivebar run: the drives report an error: fault: "
            "command underrun: no command for 11 period(s)" in err)
    t_stop = float(err.split("period(s) at t = ")[1].split(" s")[0])
    # the 1 s horizon, then the hold
    assert frozen["t"] * 1e-9 < t_stop < frozen["t"] * 1e-9 + 1.5
    assert float(s["sim"]["fault_time"]) == t_stop      # within the plan (0 .. 10 s): it fails
    assert not s["reached_goal"]


def test_lockstep_stall_ends_the_run(injector, tmp_path):
    """SIGSTOP of the dynamics node in lockstep: the drives wait, report the stall after
    stall_timeout of wall time (ERROR), and the run ends with status 1."""
    cfg = tmp_path / "stall.yaml"
    cfg.write_text("/**/joint_sim_node:\n  ros__parameters:\n    stall_timeout: 1.0\n")
    frozen = {}

    def during(p):
        if "pid" not in frozen and injector.clock_ns > 1_000_000_000:
            pid = _child(p, "dynamics_node")
            if pid:
                os.kill(pid, signal.SIGSTOP)
                frozen.update(pid=pid, wall=time.monotonic())
        elif "pid" in frozen and "cont" not in frozen and time.monotonic() > frozen["wall"] + 3.0:
            _cont(frozen)
    status, s, err = injector.run(tmp_path, "--case", "D", "--duration", "60", "--crossing-times",
                                  "30",
                                  "--crossing-speeds", "0.033", "--params-file", str(cfg),
                                  during=during)
    _cont(frozen)
    assert status == 1, err[-3000:]
    assert "fivebar run: the drives report an error: lockstep stalled: no command for t = " in err


def test_an_error_of_the_drives_fails_the_run_when_a_later_report_clears_it():
    """The run's observer takes an ERROR of the drives and, before it looks, their next report
    (a stall that resumed: OK again): the run still fails on the ERROR. Another robot's ERROR on
    the shared /diagnostics does not count."""
    import io

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.executors import SingleThreadedExecutor

    from fivebar_bringup import monitor
    from fivebar_bringup.cli import status
    from fivebar_bringup.cli.supervise import observe
    from fivebar_common.ros_interface import DRIVES_STATUS
    os.environ.update(env(domain_id()))
    rclpy.init()
    try:
        mon = monitor.Monitor(namespace="/r1")

        def report(ns, level, message, t):
            mon._diag(DiagnosticArray(status=[DiagnosticStatus(
                level=level, name=f"{ns}/joint_sim_node: {DRIVES_STATUS}", message=message,
                values=[KeyValue(key="sim_time", value=str(t))])]))
        report("/r2", DiagnosticStatus.ERROR, "lockstep stalled: the other robot", 1.0)
        assert mon.sim_error is None
        report("/r1", DiagnosticStatus.ERROR, "lockstep stalled: no command for t = 2.06 s", 2.06)
        report("/r1", DiagnosticStatus.OK, "lockstep, t = 3.000 s", 3.0)
        assert mon.sim_diag["level"] == 0
        ex = SingleThreadedExecutor()
        ex.add_node(mon)
        log = io.StringIO()
        assert observe(mon, ex, 5.0, "fivebar run", log, lambda: 0) == status.FAILED
        assert ("fivebar run: the drives report an error: lockstep stalled: no command for "
                "t = 2.06 s") in log.getvalue()
        ex.shutdown()
        mon.destroy_node()
    finally:
        rclpy.try_shutdown()


def test_a_fault_after_the_plan_is_reported_apart_and_fails_neither_run_nor_recording():
    """The drives' first report past the plan's end (t_end 2 s) is an ERROR whose fault came at
    t = 2.3 s (the drives lingered; what fed them had stopped): the observer ends 0, the run's
    status is 0, a recording's analysis takes the report at the end and keeps the fault as
    sim_after_plan. The same ERROR latched at t = 1.9 s fails both, as does a plant stop (no
    fault_time)."""
    import io

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    from fivebar_bringup import analysis, monitor
    from fivebar_bringup.cli import status
    from fivebar_bringup.cli.supervise import observe
    from fivebar_common.ros_interface import DRIVES_STATUS

    def report(level, message, t, **more):
        vals = {"sim_time": f"{t:.6f}", "underruns": "11" if level == 2 else "0", **more}
        return DiagnosticStatus(level=level, name=f"/r1/joint_sim_node: {DRIVES_STATUS}",
                                message=message, values=[KeyValue(key=k, value=v)
                                                         for k, v in vals.items()])
    fault = "fault: command underrun: no command for 11 period(s)"
    os.environ.update(env(domain_id()))
    rclpy.init()
    try:
        for t_fault, want in ((2.3, 0), (1.9, status.FAILED), (None, status.FAILED)):
            mon = monitor.Monitor(namespace="/r1")
            mon._status(String(data=json.dumps({"status": "running", "plan_id": "p",
                                                "t_end": 2.0})))
            mon._diag(DiagnosticArray(status=[report(0, "realtime, t = 1.500 s", 1.5)]))
            more = {} if t_fault is None else {"fault_time": f"{t_fault:.6f}"}
            last = report(2, fault if t_fault is not None else "plant stopped: out of reach",
                          2.4, **more)
            mon._diag(DiagnosticArray(status=[last]))
            ex = SingleThreadedExecutor()
            ex.add_node(mon)
            log = io.StringIO()
            assert observe(mon, ex, 5.0, "fivebar run", log, lambda: 0) == want, t_fault
            summary = {"sim": mon.sim_diag, "t_start": 0.0, "duration": 2.0,
                       "reached_goal": True}
            assert status.run_status(0, summary, "fivebar run", io.StringIO()) == want, t_fault
            ex.shutdown()
            mon.destroy_node()
        reports = [{"sim_time": t, "underruns": u} for t, u in
                   (("1.000000", "0"), ("2.000000", "0"), ("2.500000", "0"), ("3.710000", "11"))]
        at, after = analysis.drives_at_end(reports, 2.0)
        assert at is reports[1] and after is reports[3]
        assert analysis.drives_at_end(reports, 5.0) == (reports[3], None)   # ended early
        assert analysis.drives_at_end(reports, 3.71) == (reports[3], None)
    finally:
        rclpy.try_shutdown()


def test_a_node_whose_shutdown_hangs_is_killed_and_named_without_failing_a_good_run():
    """A child still alive when the stop's wait runs out is killed and named (its shutdown hung,
    as rcl's destroy_node now and then does under load); the run's verdict stays the data's. A
    child that died on its own with -9 still fails the run."""
    import io
    import sys

    from fivebar_bringup.cli import status
    from fivebar_bringup.cli.supervise import stop_all

    ends = [sys.executable, "-c", "import time; time.sleep(30)"]
    hangs = [sys.executable, "-c", "import signal, sys, time; "
             "signal.signal(signal.SIGTERM, signal.SIG_IGN); print(flush=True); time.sleep(30)"]
    procs = [(n, subprocess.Popen(c, stdout=subprocess.PIPE))
             for n, c in (("planner_node", ends), ("dynamics_node", hangs))]
    procs[1][1].stdout.readline()                       # its handler is in place
    t0 = time.monotonic()
    assert stop_all(procs, timeout=1.0) == ["dynamics_node"]
    assert 1.0 <= time.monotonic() - t0 < 5.0
    codes = {n: p.returncode for n, p in procs}
    assert codes == {"planner_node": -signal.SIGTERM, "dynamics_node": -signal.SIGKILL}
    good = {"reached_goal": True, "exit_codes": codes}
    log = io.StringIO()
    assert status.run_status(0, {**good, "killed_at_stop": ["dynamics_node"]}, "fivebar run",
                             log) == 0
    assert "dynamics_node had not ended when the run's stop timed out and was killed" \
        in log.getvalue()
    log = io.StringIO()
    assert status.run_status(0, {**good, "killed_at_stop": []}, "fivebar run", log) \
        == status.FAILED
    assert "node(s) ended with a status: {'dynamics_node': -9}" in log.getvalue()


def test_restarted_nodes_recover_in_lockstep():
    """Three nodes started by hand, lockstep, a 20 s plan. The dynamics node killed (SIGKILL)
    before the crossing and started again, then the planner: the drives wait, then go on. The sim
    killed after the plan and
    started again: time goes back to 0 and the plan runs again. Both times the goal is reached."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped

    from fivebar_common.ros_node import QOS_STREAM
    d = domain_id()
    sim_args = ("-p", "joint_sim_node:max_time:=22.0", "-p",
                "joint_sim_node:diagnostics_period:=0.1",
                # this test's end-effector reader
                "-p", "joint_sim_node:wait_for_subscribers:=1")
    plan = ("-p", "planner_node:duration:=20.0", "-p", "planner_node:crossing_times:=[10.0]",
            "-p", "planner_node:crossing_speeds:=[0.1]")
    procs = {"sim": node("joint_sim_node", *sim_args, domain=d), "dyn": node("dynamics_node",
                                                                             domain=d),
             "plan": node("planner_node", *plan, domain=d)}
    os.environ.update(env(d))
    rclpy.init()
    n = rclpy.create_node("restart_test")
    diag = {}

    def on_diag(m):
        for st in m.status:
            if "harmonic drives" in st.name:
                diag.update({kv.key: kv.value for kv in st.values})
    n.create_subscription(DiagnosticArray, "/diagnostics", on_diag, QOS_STREAM)
    n.create_subscription(PointStamped, "fivebar/end_effector", lambda m: None, QOS_STREAM,
                          raw=True)

    def t_sim():
        return float(diag.get("sim_time", 0.0))

    def at_goal():
        return (abs(float(diag["c_x"]) + 0.1) < 1e-6 and abs(float(diag["c_y"]) - 0.145) < 1e-6
                and diag["assembly_mode"] == "right" and diag["faults"] == "0")

    def spin():
        rclpy.spin_once(n, timeout_sec=0.02)
    try:
        assert wait_for(lambda: t_sim() > 3.0, spin=spin, timeout=60)
        procs["dyn"].p.kill()
        procs["dyn"].p.wait()
        stopped_at = t_sim()
        procs["dyn"] = node("dynamics_node", domain=d)
        assert wait_for(lambda: t_sim() > stopped_at + 3.0, spin=spin, timeout=120)
        procs["plan"].p.kill()
        procs["plan"].p.wait()
        planner_stopped_at = t_sim()
        procs["plan"] = node("planner_node", *plan, domain=d)
        assert wait_for(lambda: t_sim() >= 22.0, spin=spin, timeout=120)
        assert stopped_at < planner_stopped_at < 20.0 and at_goal(), (stopped_at,
                                                                      planner_stopped_at, diag)
        procs["sim"].p.kill()
        procs["sim"].p.wait()
        diag.clear()
        procs["sim"] = node("joint_sim_node", *sim_args, domain=d)
        assert wait_for(lambda: diag and t_sim() < 5.0, spin=spin, timeout=60)
        assert wait_for(lambda: t_sim() >= 22.0, spin=spin, timeout=120)
        assert at_goal()
        assert all(p.p.poll() is None for p in procs.values())
    finally:
        n.destroy_node()
        rclpy.try_shutdown()
        outs = {k: p.stop() for k, p in procs.items()}
    assert "/clock went back to t = 0" in outs["plan"]


@pytest.mark.realtime
def test_a_killed_run_leaves_no_shared_memory_behind():
    """SIGKILL of `fivebar run` leaves the Fast DDS segment of its own participant in /dev/shm;
    the next run removes it (only participant segments that no process holds)."""
    from fivebar_bringup import shm
    d = domain_id()
    p = subprocess.Popen([os.path.join(BIN, "fivebar"), "run", "--case", "D", "--duration", "20",
                          "--crossing-times",
                          "10", "--crossing-speeds", "0.1", "--mode", "realtime", "--domain-id",
                          str(d)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env(d))
    state = os.path.join(shm.state_dir(), f"{p.pid}.json")

    def noted():
        try:
            with open(state) as f:
                return len(json.load(f)) >= 4
        except (OSError, ValueError):
            return False
    try:
        assert wait_for(noted, timeout=60)
        with open(state) as f:
            segments = json.load(f)
    finally:
        p.kill()
        p.wait()
    assert wait_for(lambda: not subprocess.run(["pgrep", "-P", str(p.pid)],
                                               capture_output=True).stdout, timeout=30)
    left = [s for s in segments if os.path.exists(s) and not shm.in_use(s)
            # ports: shared, Fast DDS's own
            and not os.path.basename(s).startswith("fastrtps_port")]
    assert left                                     # what SIGKILL leaves behind
    r = subprocess.run([os.path.join(BIN, "fivebar"), "run", "--case", "D", "--domain-id",
                        str(domain_id())], capture_output=True, text=True, env=env(d), timeout=200)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "shared-memory file(s) left by an earlier run" in r.stderr
    assert not [s for s in left if os.path.exists(s) and not shm.in_use(s)]
    assert not os.path.exists(state)


@contextlib.contextmanager
def _recorded_run(tmp_path, *args, where=None):
    """A recorded `fivebar run ARGS --json` in a domain of its own (the file in where, default
    tmp_path), once its recorder has matched: (the run's process, the recorder's pid, the run's
    stderr file)."""
    d = domain_id()
    rec, err = (where or tmp_path) / "run.mcap", tmp_path / "err.log"
    with open(err, "w") as fe:
        p = subprocess.Popen([os.path.join(BIN, "fivebar"), "run", *args, "--record", str(rec),
                              "--json", "--domain-id", str(d)],
                             stdout=subprocess.PIPE, stderr=fe, text=True, env=env(d))
        assert wait_for(lambda: "1 observer(s) matched" in err.read_text(), 90)
        recorder = [c for c in children(p.pid) if "fivebar_bringup.recorder" in cmdline(c)]
        assert len(recorder) == 1
        yield p, recorder[0], err


def _communicate_or_fail(p, timeout, err):
    """The run's stdout once it has ended; past timeout s it is stopped and the test fails with
    the tail of its log."""
    try:
        return p.communicate(timeout=timeout)[0]
    except subprocess.TimeoutExpired:
        p.send_signal(signal.SIGINT)
        try:
            p.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
        pytest.fail(f"the run did not end within {timeout} s:\n{err.read_text()[-4000:]}")


def test_a_stopped_recorder_pauses_lockstep_and_loses_nothing(tmp_path):
    """The recorder is stopped (SIGSTOP) in a 20 s lockstep plan: the drives wait for it
    (its fivebar/recorder_progress) instead of outrunning it, the file holds every state of the
    plan, and the verdict comes from complete data (before: 10565 of 20001 states, 'goal NOT
    reached', exit 3)."""
    patient = tmp_path / "patient.yaml"     # a loaded host: the recorder may need > 30 s
    patient.write_text("/**/joint_sim_node:\n  ros__parameters:\n    reader_wait_max: 300.0\n")
    with _recorded_run(tmp_path, "--case", "D", "--duration", "20", "--crossing-times", "10",
                       "--crossing-speeds", "0.1", "--params-file",
                       str(patient)) as (p, recorder, err):
        time.sleep(1.0)
        os.kill(recorder, signal.SIGSTOP)
        try:            # stopped until the drives are 10000 states ahead of it and wait
            waited = wait_for(lambda: "lockstep waits at t = " in err.read_text(), 60)
            time.sleep(2.0)
        finally:
            os.kill(recorder, signal.SIGCONT)
        out = _communicate_or_fail(p, 220, err)
    text = err.read_text()
    assert p.returncode == 0, text[-3000:]
    s = json.loads(out)
    assert s["coverage"]["complete"] and s["coverage"]["samples_missing"] == 0, s["coverage"]
    assert waited and "a recorder is" in text and "the recorder caught up" in text
    assert s["joint_states_count"] == 20001 and s["samples"] == 20001 and s["reached_goal"]
    assert s["sim"]["reader_waits_given_up"] == "0"


@contextlib.contextmanager
def _stopped_once_the_streams_flow(recorder, err):
    """The recorder stopped (SIGSTOP) 1 s after the drives run and the dynamics node follows the
    plan (its streams then flow), continued on leaving."""
    assert wait_for(lambda: "following plan" in err.read_text(), 60)
    time.sleep(1.0)
    os.kill(recorder, signal.SIGSTOP)
    try:
        yield
    finally:
        os.kill(recorder, signal.SIGCONT)


@contextlib.contextmanager
def _slow_disk(tmp_path):
    """A file system of its own (ext4 on a loop device) and a function that freezes it
    (fsfreeze) until the block leaves: a writer to it blocks in write(2), as on a stalled disk,
    while the rest of its process (the DDS threads that take the samples) runs on."""
    img, mnt = tmp_path / "disk.img", tmp_path / "disk"
    mnt.mkdir()
    with open(img, "wb") as f:
        f.truncate(256 << 20)
    ok = all(shutil.which(c) for c in ("mkfs.ext4", "fsfreeze", "mount", "umount")) and \
        subprocess.run(["mkfs.ext4", "-q", "-F", str(img)], capture_output=True).returncode == 0 \
        and subprocess.run(["mount", "-o", "loop", str(img), str(mnt)],
                           capture_output=True).returncode == 0
    if not ok:
        pytest.skip("cannot mount an ext4 image and freeze it here (needs root, mkfs.ext4, "
                    "fsfreeze)")
    frozen = []

    @contextlib.contextmanager
    def freeze():
        subprocess.run(["fsfreeze", "-f", str(mnt)], check=True)
        frozen.append(True)
        try:
            yield
        finally:
            subprocess.run(["fsfreeze", "-u", str(mnt)], check=True)
            frozen.pop()
    try:
        yield mnt, freeze
    finally:
        if frozen:
            subprocess.run(["fsfreeze", "-u", str(mnt)])
        subprocess.run(["umount", str(mnt)], capture_output=True)


def test_a_recorder_lagging_at_the_plans_end_is_waited_for(tmp_path):
    """The recorder's disk stalls (frozen) 1 s into the streams of an 8 s plan, until 3 s after
    the plan has ended: `fivebar run` waits for it to take the rest before stopping it (before: it
    was stopped at once and its 3 s drain lost the tail), and the file holds every state. The
    recorder lags, its DDS threads do not: a SIGSTOP of the whole process longer than Fast DDS's
    shared-memory health check (1 s; rmw_fastrtps sets it under LOCALHOST) may lose its port for
    good, and then the run says the recording is incomplete (exit 1): this test failed that way
    in 2 of 3 full-suite runs when it used SIGSTOP."""
    with _slow_disk(tmp_path) as (disk, freeze), \
            _recorded_run(tmp_path, "--case", "D", "--duration", "8", "--crossing-times", "4",
                          "--crossing-speeds", "0.1", where=disk) as (p, recorder, err):
        assert wait_for(lambda: "following plan" in err.read_text(), 60)
        time.sleep(1.0)
        with freeze():
            assert wait_for(lambda: "finished at t = 8 s" in err.read_text(), 60)
            time.sleep(3.0)
        out = _communicate_or_fail(p, 200, err)
    text = err.read_text()
    assert p.returncode == 0, text[-3000:]
    assert "waiting for the recorder to take the rest" in text
    s = json.loads(out)
    assert s["coverage"]["complete"] and s["joint_states_count"] == 8001 and s["reached_goal"]


def test_a_recorder_still_behind_after_the_wait_gives_no_verdict(tmp_path):
    """The recorder is stopped 1 s into the streams of an 8 s plan and continued only once the
    run has given up waiting for it (--recorder-wait 3): the run ends with 1, says what the
    recording lacks and judges the goal from the drives' own report, never from the file (before:
    exit 3, 'goal NOT reached', from a recording of 2 messages)."""
    with _recorded_run(tmp_path, "--case", "D", "--duration", "8", "--crossing-times", "4",
                       "--crossing-speeds", "0.1", "--recorder-wait", "3") as (p, recorder, err):
        with _stopped_once_the_streams_flow(recorder, err):
            assert wait_for(lambda: "did not reach the plan's end" in err.read_text(), 90)
        out = _communicate_or_fail(p, 200, err)
    text = err.read_text()
    assert p.returncode == 1, text[-3000:]
    s = json.loads(out)
    assert "is incomplete: the recorder took the streams up to t = " in s["incomplete"], s
    assert "within 3 s" in s["incomplete"] and s["reached_goal"] is None
    assert re.search(r"the observed data is incomplete .*: no verdict from it; the drives report "
                     r"C = .* goal reached", text), text[-3000:]
    assert "exit status 1" in text


def test_a_stale_suite_in_the_domain_is_another_source(tmp_path):
    """Nodes of an earlier suite linger in the domain (`ros2 run`, the plan finished, its status
    latched): `fivebar run --domain-id` there starts nothing and exits 4 naming them (before: it
    counted itself finished at once, exit 3 with cross_talk [])."""
    d = domain_id()
    procs = [node(n, domain=d, log=tmp_path / f"{n}.log")
             for n in ("joint_sim_node", "dynamics_node", "planner_node")]
    try:
        assert wait_for(lambda: "finished at t = 2 s" in procs[2].output(), 90)
        t0 = time.monotonic()
        r = subprocess.run([os.path.join(BIN, "fivebar"), "run", "--case", "D", "--json",
                            "--domain-id", str(d)], capture_output=True, text=True, timeout=120,
                           env=env(d))
        assert r.returncode == 4, r.stderr[-3000:]
        assert "another suite is already in ROS_DOMAIN_ID" in r.stderr and "nothing started" \
            in r.stderr
        s = json.loads(r.stdout)
        assert s["cross_talk"] and all(" publishers on /" in c for c in s["cross_talk"])
        assert "Traceback" not in r.stderr and time.monotonic() - t0 < 30
    finally:
        for p in procs:
            p.stop()


def _sigint_as_in_a_terminal():
    """SIGINT at its default, as for a command typed in a terminal: a shell without job control
    (a CI runner's) starts its background jobs with SIGINT ignored, and the child inherits that."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _sigint_ignored():
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def test_an_early_stop_leaves_no_traceback():
    """SIGINT just after `fivebar run` has started its nodes, while they are still importing:
    exit 130, no KeyboardInterrupt traceback from any child; SIGINT right after its first line
    when it was started with SIGINT ignored (a background job): 130, nothing started (before:
    lost until rclpy was up, and the run went on to exit 0); and SIGINT while the command itself
    is still loading its modules or building its parser (0.15 and 0.3 s: both fell in the
    parser's lazy imports once, and gave a traceback and -2): 130, quietly."""
    d = domain_id()
    for after, wait, disposition in (("ROS_DOMAIN_ID=", 1.0, _sigint_as_in_a_terminal),
                                     ("ROS_DOMAIN_ID=", 0.0, _sigint_ignored),
                                     (None, 0.15, _sigint_as_in_a_terminal),
                                     (None, 0.3, _sigint_as_in_a_terminal)):
        log = open(os.devnull, "w")
        p = subprocess.Popen([os.path.join(BIN, "fivebar"), "run", "--case", "D"], stdout=log,
                             stderr=subprocess.PIPE, text=True, env=env(d),
                             preexec_fn=disposition)
        if after is not None:   # the nodes are started right after this line; they import ~2 s
            assert after in p.stderr.readline()
        time.sleep(wait)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=60)
        log.close()
        assert p.returncode == 130, (after, wait, err[-3000:])
        assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-3000:]
