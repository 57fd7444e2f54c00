"""Node-suite timing on this machine: the simulated drives in realtime and in lockstep.

For case D (2 s) and a 60 s plan (case D geometry, t_s = 30 s, s'(t_s) = 1/30: a slow law), each
layout run --repeat times through `fivebar run --record`:
  realtime, three processes + recorder at 1 kHz and 2 kHz, composed + recorder at 1 kHz (and,
  for comparison, three processes at 1 kHz with spin_margin 0: a servo loop that only sleeps):
    underruns, late commands, real-time factor, period lateness p50/p99/max and overruns, beside
    the lateness of a bare Python loop sleeping to the same absolute deadlines during the same run
    (the host's noise floor: a process of its own, at the servo loop's SCHED_FIFO priority, its
    deadlines the servo loop's, the multiples of the period on the monotonic clock, its lateness
    taken over the same wall-clock interval as the servo loop's plan), max
    abs(C - C_plan) against lockstep's;
  lockstep, three processes + recorder at 1 and 2 kHz, composed + recorder at 1 kHz: real-time
    factor and the joint-state digest (composed: the same as three processes), beside
    the host's floor for a lockstep period, measured in the same run: the drive's own cost per
    period (the plant and the drive stepping case D's commands, in this process) plus a bare
    publisher of the drives' per-period messages (a pre-serialised sensor_msgs/JointState of six
    joints and a geometry_msgs/PointStamped every period, a /clock every tenth, their QoS) to a
    bare subscriber in another process; floor factor = period / (drive + publication), and the
    ratio floor factor / lockstep factor (the issue's target: <= 2). CPU seconds of every process
    of a lockstep run per simulated second are printed with it.

    .venv/bin/python bench/bench_realtime.py [--repeat 3] [--plans D,60s] [--floor-only]
"""
import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

PLANS = {"D": ["--case", "D"],
         "60s": ["--duration", "60", "--crossing-times", "30", "--crossing-speeds",
                 str(1.0 / 30.0)]}
DURATION = {"D": 2.0, "60s": 60.0}
BARE = r"""
import os, signal, sys, time
import numpy as np
from fivebar_sim.servo import first_deadline
period = int(sys.argv[1]); prio = int(sys.argv[2]); out = sys.argv[3]
stop = []
signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
if prio > 0:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
n = int(300e9 / period)
wall = np.empty(n, dtype=np.int64)
late = np.empty(n, dtype=np.int64)
t0 = first_deadline(time.monotonic_ns(), period)      # the servo loop's grid
k = 0
while k < n and not stop:
    dl = t0 + k * period
    now = time.monotonic_ns()
    if now < dl:
        time.sleep((dl - now) * 1e-9)
    late[k] = time.monotonic_ns() - dl
    wall[k] = time.time_ns()
    k += 1
np.savez(out, wall=wall[:k], late=late[:k])
"""


# the bare loop runs as the drives' servo loop does (config/suite.yaml realtime_priority)
PRIORITY = 50

# the floor's publication: role 'pub' publishes N periods of the drives' messages once the
# subscriber is matched and prints the wall time per period; role 'sub' takes them (raw)
PUBLISH = r"""
import os, sys, time
import rclpy
from rclpy.experimental import EventsExecutor
from geometry_msgs.msg import PointStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from fivebar_common import cdr
from fivebar_common.ros_node import QOS_CLOCK, QOS_STATES
role, n, period = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
rclpy.init()
node = rclpy.create_node("floor_" + role)
names = ("motor_1", "motor_2", "joint_a", "joint_e", "joint_b", "joint_d")
if role == "pub":
    js = node.create_publisher(JointState, "floor/joint_states", QOS_STATES)
    ee = node.create_publisher(PointStamped, "floor/end_effector", QOS_STATES)
    ck = node.create_publisher(Clock, "floor/clock", QOS_CLOCK)
    while js.get_subscription_count() < 1 or ee.get_subscription_count() < 1:
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(1.0)
    vals = tuple(0.1 * i for i in range(6))
    msgs = [(cdr.encode_joint_state(k * period, names, vals, vals, vals),
             cdr.encode_point_stamped(k * period, "base", 0.1, 0.2)) for k in range(n)]
    t0 = time.perf_counter()
    for k, (a, b) in enumerate(msgs):
        if k % 10 == 0:
            ck.publish(cdr.encode_clock(k * period))
        js.publish(a)
        ee.publish(b)
    dt = time.perf_counter() - t0
    print(dt / n * 1e6, flush=True)
    time.sleep(1.0)
else:
    got = [0]
    def take(_):
        got[0] += 1
    node.create_subscription(JointState, "floor/joint_states", take, QOS_STATES, raw=True)
    node.create_subscription(PointStamped, "floor/end_effector", take, QOS_STATES, raw=True)
    ex = EventsExecutor()
    ex.add_node(node)
    end = time.monotonic() + float(sys.argv[4])
    while time.monotonic() < end and got[0] < 2 * n:
        ex.spin_once(timeout_sec=0.1)
    print(got[0], flush=True)
rclpy.try_shutdown()
"""


def fivebar(args, domain, timeout=900, log=None):
    exe = os.path.join(os.path.dirname(sys.executable), "fivebar")
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    r = subprocess.run([exe, "run", *args, "--json", "--domain-id", str(domain)],
                       capture_output=True, text=True, timeout=timeout, env=env)
    if r.returncode != 0:
        raise SystemExit(f"fivebar run {' '.join(args)} failed "
                         f"({r.returncode}): {r.stderr[-2000:]}")
    if log is not None:
        log.append(r.stderr)
    return json.loads(r.stdout)


def servo_window(log, duration):
    """Wall-clock interval of the servo loop's plan: from the drives' 'first period' log line."""
    m = re.search(r"\[(\d+\.\d+)\] \[[^]]*joint_sim_node\]: first period at", log)
    if m is None:
        raise SystemExit("no 'first period' line in the run's log")
    t = float(m.group(1))
    return t, t + duration


def realtime_run(plan, rate, composed, domain, tmp, extra=()):
    """One realtime run with a bare deadline loop beside it; the loop's lateness is taken over the
    same wall-clock interval as the servo loop's plan."""
    out = os.path.join(tmp, "bare.npz")
    bare = subprocess.Popen([sys.executable, "-c", BARE, str(int(round(1e9 / rate))),
                             str(PRIORITY), out])
    args = PLANS[plan] + ["--mode", "realtime", "--rate", str(rate), "--record",
                          os.path.join(tmp, "rt.mcap"), "--overwrite"]
    log = []
    try:
        s = fivebar(args + (["--composed"] if composed else []) + list(extra), domain, log=log)
    finally:
        bare.terminate()
        bare.wait(timeout=30)
    os.remove(os.path.join(tmp, "rt.mcap"))
    t0, t1 = servo_window(log[0], DURATION[plan])
    with np.load(out) as z:
        wall, late = z["wall"] * 1e-9, z["late"] * 1e-3
    sel = late[(wall >= t0) & (wall <= t1)]
    if sel.size < 0.9 * DURATION[plan] * rate:
        raise SystemExit(f"the bare loop covered {sel.size} periods of the servo's "
                         f"{DURATION[plan] * rate:.0f}")
    d = s["sim"]
    return {"underruns": int(d["underruns"]), "late": int(d["late_commands"]),
            "rtf": float(d["real_time_factor"]),
            "p50": float(d["period_lateness_p50_us"]), "p99": float(d["period_lateness_p99_us"]),
            "max": float(d["period_lateness_max_us"]),
            "overruns": int(d["period_lateness_overruns"]),
            "bare_p50": float(np.percentile(sel, 50)), "bare_p99": float(np.percentile(sel, 99)),
            "bare_max": float(sel.max()), "err": s["ee_error_max"], "goal": s["reached_goal"]}


def drive_cost_us(rate, periods=4000):
    """The drive's own cost per period: the plant and the drive (buffer, step) on case D's
    commands at the suite's defaults, in this process, best of three."""
    from fivebar_dynamics.feedforward import command_table
    from fivebar_dynamics.params import RobotParams
    from fivebar_planner.plan import build_plan, case_spec
    from fivebar_sim import servo
    from fivebar_sim.drive import Command
    from fivebar_sim.settings import SETTINGS
    p = RobotParams()
    plan = build_plan(case_spec("D"), p)
    tb = command_table(p, plan, 1.0 / rate, "zoh")
    cmds = [Command(tuple(tb.qa[min(k, tb.n)]), tuple(tb.qad[min(k, tb.n)]),
                    tuple(tb.cmd[min(k, tb.n)])) for k in range(periods)]
    best = float("inf")
    for _ in range(3):
        plant, drive = servo.make_drive(p, None, rate, {s.name: s.default for s in SETTINGS})
        for k, c in enumerate(cmds):
            drive.buffer.insert(k, c, 0)
        drive.step(0)
        t0 = time.perf_counter()
        for k in range(1, periods):
            drive.step(k)
        best = min(best, (time.perf_counter() - t0) / (periods - 1))
    return best * 1e6


def publish_cost_us(rate, domain, periods=20000):
    """The bare publication of the drives' per-period messages to a bare subscriber in another
    process (us per period, the publisher's wall time), and how many the subscriber took."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain),
               RMW_FASTRTPS_PUBLICATION_MODE="SYNCHRONOUS")
    period = int(round(1e9 / rate))
    sub = subprocess.Popen([sys.executable, "-c", PUBLISH, "sub", str(periods), str(period),
                            "120"], stdout=subprocess.PIPE, text=True, env=env)
    pub = subprocess.run([sys.executable, "-c", PUBLISH, "pub", str(periods), str(period)],
                         capture_output=True, text=True, timeout=300, env=env)
    taken = int(sub.communicate(timeout=180)[0].split()[-1])
    if pub.returncode != 0:
        raise SystemExit(f"the floor's publisher failed: {pub.stderr[-2000:]}")
    return float(pub.stdout.split()[-1]), taken


def lockstep_run(plan, rate, composed, domain, tmp):
    args = PLANS[plan] + ["--mode", "lockstep", "--rate", str(rate), "--record",
                          os.path.join(tmp, "ls.mcap"), "--overwrite", "--digest"]
    if composed:
        args.append("--composed")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    s = fivebar(args, domain)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    os.remove(os.path.join(tmp, "ls.mcap"))
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"rtf": s["real_time_factor"], "err": s["ee_error_max"],
            "digest": s["joint_states_digest"], "goal": s["reached_goal"],
            "cpu_per_s": cpu / DURATION[plan]}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--plans", default="D,60s")
    ap.add_argument("--floor-only", action="store_true", help="the floor and lockstep only")
    a = ap.parse_args()
    domain = 150 + os.getpid() % 30
    tmp = tempfile.mkdtemp(prefix="fivebar_bench_")
    sleep_only_file = os.path.join(tmp, "sleep_only.yaml")
    with open(sleep_only_file, "w") as f:
        f.write("/**/joint_sim_node:\n  ros__parameters:\n    spin_margin: 0.0\n")
    t_start = time.monotonic()
    ok = True
    floor = {}
    for rate in (1000, 2000):
        drive_us = drive_cost_us(rate)
        pub_us, taken = publish_cost_us(rate, domain)
        floor[rate] = 1e6 / rate / (drive_us + pub_us)
        print(f"floor {rate} Hz: the drive {drive_us:.1f} us per period + the bare publication "
              f"{pub_us:.1f} us (its subscriber took {taken} of {2 * 20000}) = "
              f"{drive_us + pub_us:.1f} us: {floor[rate]:.2f}x real time", flush=True)
    for plan in a.plans.split(","):
        ref, digest = {}, {}
        for rate, composed in ((1000, False), (2000, False), (1000, True)):
            ls = [lockstep_run(plan, rate, composed, domain, tmp) for _ in range(a.repeat)]
            ref.setdefault(rate, ls[0]["err"])
            digest.setdefault(rate, ls[0]["digest"])
            # composed: the same states as three processes
            same = {r["digest"] for r in ls} == {digest[rate]}
            rtf = [r["rtf"] for r in ls]
            ratios = [floor[rate] / v for v in rtf]
            good = max(ratios) <= 2.0 and same and all(r["goal"] for r in ls)
            ok &= good or rate != 1000
            layout = "composed" if composed else "three processes"
            print(f"{plan:4s} lockstep {rate} Hz, {layout} + recorder: real time x "
                  f"{', '.join(f'{v:.2f}' for v in rtf)}; floor / lockstep "
                  f"{', '.join(f'{v:.2f}' for v in ratios)} (target <= 2 at 1 kHz); CPU "
                  f"{', '.join('%.2f' % r['cpu_per_s'] for r in ls)} s per simulated s; digest "
                  f"{'identical' if same else 'DIFFERS'} ({ls[0]['digest'][:12]}); max |C - "
                  f"C_plan| {ls[0]['err']:.3e} m", flush=True)
        if a.floor_only:
            continue
        for rate, composed, sleep_only in ((1000, False, False), (2000, False, False),
                                           (1000, True, False), (1000, False, True)):
            extra = ["--params-file", sleep_only_file] if sleep_only else []
            rows = [realtime_run(plan, rate, composed, domain, tmp, extra)
                    for _ in range(a.repeat)]
            name = (f"realtime {rate} Hz, "
                    f"{'composed' if composed else 'three processes'} + recorder"
                    + (", spin_margin 0 (sleeping to each deadline; not a target)"
                       if sleep_only else ""))
            print(f"{plan:4s} {name}:", flush=True)
            for r in rows:
                ratio = r["p99"] / r["bare_p99"] if r["bare_p99"] > 0 else float("nan")
                derr = abs(r["err"] - ref[rate])
                good = (r["underruns"] == 0 and r["late"] == 0 and abs(r["rtf"] - 1.0) <= 0.005
                        and ratio <= 1.5 and derr <= 1e-9 and r["goal"])
                ok &= good or sleep_only
                print(f"       underruns {r['underruns']}, late {r['late']}, "
                      f"real-time factor {r['rtf']:.5f}; lateness p50/p99/max "
                      f"{r['p50']:.0f}/{r['p99']:.0f}/{r['max']:.0f} us, "
                      f"{r['overruns']} overruns; bare loop "
                      f"{r['bare_p50']:.0f}/{r['bare_p99']:.0f}/{r['bare_max']:.0f} "
                      f"us (p99 ratio {ratio:.2f}); |err - lockstep| {derr:.1e} m; "
                      f"goal {'reached' if r['goal'] else 'NOT reached'} "
                      f"{'' if good or sleep_only else '  <-- misses a target'}",
                      flush=True)
    print(f"bench_realtime: {'all targets met' if ok else 'some targets missed'} "
          f"({time.monotonic() - t_start:.0f} s)")


if __name__ == "__main__":
    main()
