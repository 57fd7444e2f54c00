"""Node-suite speed: case D, 2 s at 1 kHz, lockstep, pure feedforward, in three processes and
composed in one, each run a few times; prints the real-time factor while stepping and the
clock -> setpoint -> command latency of the loop (median, p99) as the sim measured them.

    .venv/bin/python bench/bench_ros.py [--repeat 3]
"""
import argparse
import json
import os
import subprocess
import sys
import statistics


def run(composed, domain):
    exe = os.path.join(os.path.dirname(sys.executable), "fivebar")
    args = [exe, "run", "--case", "D", "--json", "--domain-id", str(domain)] + (["--composed"] if composed else [])
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    r = subprocess.run(args, capture_output=True, text=True, timeout=300, env=env)
    if r.returncode != 0:
        raise SystemExit(f"fivebar run failed: {r.stderr[-2000:]}")
    s = json.loads(r.stdout)
    sim = s["sim"]
    return s["real_time_factor"], float(sim["latency_median_us"]), float(sim["latency_p99_us"]), s["ee_error_max"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    base = 180 + os.getpid() % 20
    for composed, target in ((False, 1.0), (True, 3.0)):
        rows = [run(composed, base + i) for i in range(a.repeat)]
        rtf = [r[0] for r in rows]
        name = "composed (one process)" if composed else "three processes"
        print(f"{name:24s} real time x {statistics.median(rtf):5.2f} (median of {a.repeat}: "
              f"{', '.join(f'{v:.2f}' for v in rtf)}; target >= {target:g})")
        print(f"{'':24s} loop latency median {statistics.median(r[1] for r in rows):6.0f} us, "
              f"p99 {statistics.median(r[2] for r in rows):6.0f} us; max |C - C_plan| "
              f"{max(r[3] for r in rows):.3e} m")


if __name__ == "__main__":
    main()
