"""Node-suite timing on this machine: the simulated drives in realtime and in lockstep.

For case D (2 s) and a 60 s plan (case D geometry, t_s = 30 s, s'(t_s) = 1/30: a slow law), each
layout run --repeat times through `fivebar run --record`:
  realtime, three processes + recorder at 1 kHz and 2 kHz, composed + recorder at 1 kHz:
    underruns, late commands, real-time factor, period lateness p50/p99/max and overruns, beside
    the lateness of a bare Python loop sleeping to the same absolute deadlines during the same run
    (the host's noise floor: a process of its own, at the servo loop's SCHED_FIFO priority), max
    abs(C - C_plan) against lockstep's;
  lockstep, three processes + recorder: real-time factor and the joint-state digest.

    .venv/bin/python bench/bench_realtime.py [--repeat 3] [--plans D,60s] [--quick]
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

PLANS = {"D": ["--case", "D"],
         "60s": ["--duration", "60", "--crossing-times", "30", "--crossing-speeds",
                 str(1.0 / 30.0)]}
BARE = r"""
import os, sys, time
import numpy as np
period = int(sys.argv[1]); dur = float(sys.argv[2]); prio = int(sys.argv[3])
if prio > 0:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
n = int(dur * 1e9 / period)
t0 = time.monotonic_ns() + period
late = np.empty(n, dtype=np.int64)
for k in range(n):
    dl = t0 + k * period
    now = time.monotonic_ns()
    if now < dl:
        time.sleep((dl - now) * 1e-9)
    late[k] = time.monotonic_ns() - dl
a = late / 1e3
p50, p99 = np.percentile(a, 50), np.percentile(a, 99)
print(f"{p50:.1f} {p99:.1f} {a.max():.1f} {int((late >= period).sum())}")
"""


# the bare loop runs as the drives' servo loop does (config/suite.yaml realtime_priority)
PRIORITY = 50


def fivebar(args, domain, timeout=900):
    exe = os.path.join(os.path.dirname(sys.executable), "fivebar")
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    r = subprocess.run([exe, "run", *args, "--json", "--domain-id", str(domain)],
                       capture_output=True, text=True, timeout=timeout, env=env)
    if r.returncode != 0:
        raise SystemExit(f"fivebar run {' '.join(args)} failed "
                         f"({r.returncode}): {r.stderr[-2000:]}")
    return json.loads(r.stdout)


def realtime_run(plan, rate, composed, domain, tmp):
    """One realtime run with a bare deadline loop beside it for the run's duration."""
    dur = 62.0 if plan == "60s" else 4.0
    bare = subprocess.Popen([sys.executable, "-c", BARE, str(int(round(1e9 / rate))), str(dur),
                             str(PRIORITY)], stdout=subprocess.PIPE, text=True)
    args = PLANS[plan] + ["--mode", "realtime", "--rate", str(rate), "--record",
                          os.path.join(tmp, "rt.mcap"), "--overwrite"]
    s = fivebar(args + (["--composed"] if composed else []), domain)
    b = [float(v) for v in bare.communicate()[0].split()]
    os.remove(os.path.join(tmp, "rt.mcap"))
    d = s["sim"]
    return {"underruns": int(d["underruns"]), "late": int(d["late_commands"]),
            "rtf": float(d["real_time_factor"]),
            "p50": float(d["period_lateness_p50_us"]), "p99": float(d["period_lateness_p99_us"]),
            "max": float(d["period_lateness_max_us"]),
            "overruns": int(d["period_lateness_overruns"]),
            "bare_p50": b[0], "bare_p99": b[1], "bare_max": b[2], "err": s["ee_error_max"],
            "goal": s["reached_goal"]}


def lockstep_run(plan, rate, domain, tmp):
    args = PLANS[plan] + ["--mode", "lockstep", "--rate", str(rate), "--record",
                          os.path.join(tmp, "ls.mcap"), "--overwrite", "--digest"]
    s = fivebar(args, domain)
    os.remove(os.path.join(tmp, "ls.mcap"))
    return {"rtf": s["real_time_factor"], "err": s["ee_error_max"],
            "digest": s["joint_states_digest"], "goal": s["reached_goal"]}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--plans", default="D,60s")
    a = ap.parse_args()
    domain = 150 + os.getpid() % 30
    tmp = tempfile.mkdtemp(prefix="fivebar_bench_")
    t_start = time.monotonic()
    ok = True
    for plan in a.plans.split(","):
        ref = {}
        for rate in (1000, 2000):
            ls = [lockstep_run(plan, rate, domain, tmp) for _ in range(a.repeat)]
            ref[rate] = ls[0]["err"]
            same = len({r["digest"] for r in ls}) == 1
            rtf = [r["rtf"] for r in ls]
            good = min(rtf) >= 3.0 and same and all(r["goal"] for r in ls)
            ok &= good or rate != 1000
            print(f"{plan:4s} lockstep {rate} Hz, three processes + recorder: real time x "
                  f"{', '.join(f'{v:.2f}' for v in rtf)} (target >= 3 at 1 kHz); digest "
                  f"{'identical' if same else 'DIFFERS'} ({ls[0]['digest'][:12]}); max |C - "
                  f"C_plan| {ls[0]['err']:.3e} m", flush=True)
        for rate, composed in ((1000, False), (2000, False), (1000, True)):
            rows = [realtime_run(plan, rate, composed, domain, tmp) for _ in range(a.repeat)]
            name = (f"realtime {rate} Hz, "
                    f"{'composed' if composed else 'three processes'} + recorder")
            print(f"{plan:4s} {name}:", flush=True)
            for r in rows:
                ratio = r["p99"] / r["bare_p99"] if r["bare_p99"] > 0 else float("nan")
                derr = abs(r["err"] - ref[rate])
                good = (r["underruns"] == 0 and r["late"] == 0 and abs(r["rtf"] - 1.0) <= 0.005
                        and ratio <= 1.5 and derr <= 1e-9 and r["goal"])
                ok &= good
                print(f"       underruns {r['underruns']}, late {r['late']}, "
                      f"real-time factor {r['rtf']:.5f}; lateness p50/p99/max "
                      f"{r['p50']:.0f}/{r['p99']:.0f}/{r['max']:.0f} us, "
                      f"{r['overruns']} overruns; bare loop "
                      f"{r['bare_p50']:.0f}/{r['bare_p99']:.0f}/{r['bare_max']:.0f} "
                      f"us (p99 ratio {ratio:.2f}); |err - lockstep| {derr:.1e} m; "
                      f"goal {'reached' if r['goal'] else 'NOT reached'} "
                      f"{'' if good else '  <-- misses a target'}",
                      flush=True)
    print(f"bench_realtime: {'all targets met' if ok else 'some targets missed'} "
          f"({time.monotonic() - t_start:.0f} s)")


if __name__ == "__main__":
    main()
