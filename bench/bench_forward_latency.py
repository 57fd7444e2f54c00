"""Case D through the ros2_control command form: what the crossing tolerates in command latency.

The dynamics node streams each period's command as std_msgs/Float64MultiArray [position,
velocity, effort] per motor (command_form forward, as ros2_control's
MultiInterfaceForwardCommandController forwards them), on each /clock tick; the drives
(realtime, clock_rate = rate = 1 kHz, gains 0: the paper's pure feedforward) apply the latest
command from the next period. forward_latency adds whole periods of delay. For each latency,
--repeat runs of `fivebar run --case D --mode realtime`: max abs(C - C_plan), the distance to
the goal at the end, the goal verdict, the drives' underruns (periods without a new command,
held; underrun_hold raised to HOLD periods) and the commands the stream missed. The stamped
window form (commands buffered ahead) is the first row, for comparison.

    .venv/bin/python bench/bench_forward_latency.py [--latencies-ms 0,1,2,5] [--repeat 1]
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

BIN = os.path.dirname(sys.executable)
# periods a drive holds the last command before it stops (default 10): the stream's gaps are
# counted (underruns), the crossing's tolerance is measured rather than the safety stop
HOLD = 100


def run(form, latency_s, tmp):
    f = os.path.join(tmp, "forward.yaml")
    with open(f, "w") as fh:
        fh.write("/**/dynamics_node:\n  ros__parameters:\n"
                 f"    command_form: {form}\n    forward_latency: {latency_s!r}\n"
                 "/**/joint_sim_node:\n  ros__parameters:\n    clock_rate: 1000.0\n"
                 f"    underrun_hold: {HOLD}\n")
    r = subprocess.run([os.path.join(BIN, "fivebar"), "run", "--case", "D", "--mode",
                        "realtime", "--params-file", f, "--json"], capture_output=True,
                       text=True, timeout=600)
    try:
        s = json.loads(r.stdout)
    except json.JSONDecodeError:
        return {"exit": r.returncode, "error": r.stderr[-400:]}
    sim, dyn = s.get("sim", {}), s.get("dynamics", {})
    return {"exit": r.returncode, "ee_error_max": s.get("ee_error_max"),
            "goal_distance": s.get("goal_distance"), "reached_goal": s.get("reached_goal"),
            "assembly_after": s.get("assembly_after"), "underruns": sim.get("underruns"),
            "faults": sim.get("faults"), "forward_missing": dyn.get("forward_missing", "-")}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--latencies-ms", default="0,1,2,5")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        cases = [("window", 0.0)] + [("forward", float(x) * 1e-3)
                                     for x in a.latencies_ms.split(",")]
        for form, lat in cases:
            for i in range(a.repeat):
                print(f"{form} {lat * 1e3:g} ms, run {i + 1}/{a.repeat}", file=sys.stderr,
                      flush=True)
                rows.append({"form": form, "latency_ms": lat * 1e3, **run(form, lat, tmp)})
    if a.json:
        print(json.dumps(rows, indent=1))
        return
    print("| form | added latency | max abs(C - C_plan) | goal distance | goal | assembly after "
          "| underruns | missed | exit |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if "error" in r:
            print(f"| {r['form']} | {r['latency_ms']:g} ms | - | - | - | - | - | - | "
                  f"{r['exit']} |")
            continue
        print(f"| {r['form']} | {r['latency_ms']:g} ms | {r['ee_error_max']:.3e} m | "
              f"{r['goal_distance']:.3e} m | {'reached' if r['reached_goal'] else 'NOT reached'} "
              f"| {r['assembly_after']} | {r['underruns']} | {r['forward_missing']} | "
              f"{r['exit']} |")


if __name__ == "__main__":
    main()
