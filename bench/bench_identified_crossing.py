"""The crossing with what was identified, on the robustness study's plants: what a user with the
machine runs, from the commands a user types.

1. model.yaml: the catalog drive as `fivebar identify` writes it, its kinematic error, lost
   motion and hysteresis known, the hysteresis followed through a Gaussian of SMOOTHING s
   (drive.hysteresis_smoothing); drives.yaml: the same drive as a description, nothing known
   (what the study draws its plants around and identifies; its identified models keep the
   smoothing).
2. `fivebar plan --case D --minimize peak-torque --free-derivatives 3 --robot model.yaml`:
   case D's law planned for that drive (the same path, T and crossing; its free derivatives at
   t_s).
3. `fivebar robustness --identify --robot drives.yaml --plan-file plan.yaml --samples N`: every
   plant identified from the excitation read through bench encoders, its law solved again with
   the identified masses, and ff, pd, link run on the true plant.

Prints each of the bench issue's bars beside what was measured: pd crosses and reaches on every
plant, its max tracking error <= 0.3 mm, its peak torque <= 1.2 x the nominal feedforward's
(the paper's model on the paper's case D law, computed here), the study under 10 minutes, and
the identification's coverage and feedforward error.

    python bench/bench_identified_crossing.py [--samples N] [--smoothing S] [--out DIR]
                                              [--plan PLAN]   (a plan of step 2 again)
                                              [--excitation FILE]
"""
import argparse
import json
import os
import subprocess
import sys
import time

import yaml

from fivebar_dynamics.harmonic_drive import DriveParams
from fivebar_dynamics.params import RobotParams
from fivebar_planner.optimize import checked_peak
from fivebar_planner.plan import build_plan, case_spec

SMOOTHING = 0.014            # s: measured on 40 plants, 5-20 ms (docs/robustness.md)
ERROR_BAR = 3e-4             # m
TORQUE_FACTOR = 1.2
STUDY_BAR = 600.0            # s


def fivebar(*args):
    """`fivebar ARGS --json`: its JSON (progress passes through on stderr)."""
    out = subprocess.run([sys.executable, "-m", "fivebar_bringup.cli", *args, "--json"],
                         stdout=subprocess.PIPE, text=True, check=True)
    return json.loads(out.stdout)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--smoothing", type=float, default=SMOOTHING)
    ap.add_argument("--out", default="out/identified_crossing")
    ap.add_argument("--plan", help="a plan file of step 2 for the same model (skips step 2)")
    ap.add_argument("--excitation", help="the study's excitation (a file of fivebar plan "
                    "--excitation --write-plan); default: designed for case D's start")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    model, drives = os.path.join(a.out, "model.yaml"), os.path.join(a.out, "drives.yaml")
    plan_file = a.plan or os.path.join(a.out, "plan.yaml")
    drive = DriveParams.catalog(hysteresis_smoothing=a.smoothing)
    for path, d in ((drives, drive), (model, drive.replace(kinematic_error_known=True,
                                                           hysteresis_known=True))):
        with open(path, "w") as f:
            yaml.safe_dump({"/**": {"ros__parameters": {"drive": d.to_dict()}}}, f,
                           sort_keys=False, default_flow_style=None)
    p = RobotParams()
    nominal, _ = checked_peak(build_plan(case_spec("D"), p), p)
    bar = TORQUE_FACTOR * nominal
    t0 = time.perf_counter()
    planned = None if a.plan else fivebar(
        "plan", "--case", "D", "--minimize", "peak-torque", "--free-derivatives", "3",
        "--robot", model, "--write-plan", plan_file)
    t_plan = time.perf_counter() - t0
    t1 = time.perf_counter()
    study = fivebar("robustness", "--identify", "--robot", drives, "--plan-file", plan_file,
                    "--samples", str(a.samples),
                    *(("--excitation", a.excitation) if a.excitation else ()))
    t_study = time.perf_counter() - t1
    with open(os.path.join(a.out, "study.json"), "w") as f:
        json.dump(study, f, indent=1)
    print(f"model: the catalog drive, all known, hysteresis smoothing {1e3 * a.smoothing:g} ms "
          f"({model})")
    if planned is None:
        print(f"plan: {plan_file}, given")
    else:
        print(f"plan: case D's law for that drive, {planned['evaluations']} evaluations, "
              f"{t_plan:.0f} s: its feedforward peaks at {planned['peak_torque']:.3f} N m (the "
              f"paper's law {planned['baseline']['peak_torque']:.3f}); t_s = "
              f"{planned['crossings'][0]['t_s']:.4f} s ({plan_file})")
    e = study["excitation"]
    print(f"study: {study['samples']} plants, {study['elapsed_s']:.1f} s ({t_study:.1f} s with "
          f"the command's start); excitation {e['source']}, condition number "
          f"{e['condition_number']:.4g}")
    head = f"  {'controller':<6} {'crossed+reached':>15} {'err p50':>8} {'p95':>7} {'max mm':>7}"
    print(head + f" {'tau p50':>8} {'max N m':>8}")
    for c, s in study["controllers"].items():
        stopped = f" ({s['stopped']} stopped)" if s["stopped"] else ""
        print(f"  {c:<6} {100 * s['crossed_and_reached']:14.1f}% "
              f"{1e3 * float(s['error_max_p50']):8.4f} {1e3 * float(s['error_max_p95']):7.4f} "
              f"{1e3 * float(s['error_max_max']):7.4f} {s['peak_torque_p50']:8.3f} "
              f"{s['peak_torque_max']:8.3f}{stopped}")
    pd = study["controllers"]["pd"]
    idn = study["identification"]
    cover = min(x["within_3_se"] for x in idn["parameters"])
    bars = [
        ("pd: every plant crosses and reaches the goal",
         f"{100 * pd['crossed_and_reached']:.1f} %", pd["crossed_and_reached"] == 1.0),
        ("pd: max tracking error <= 0.3 mm", f"{1e3 * float(pd['error_max_max']):.4f} mm",
         float(pd["error_max_max"]) <= ERROR_BAR),
        (f"pd: peak torque <= {TORQUE_FACTOR} x {nominal:.4f} = {bar:.3f} N m",
         f"{pd['peak_torque_max']:.3f} N m (p50 {pd['peak_torque_p50']:.3f})",
         pd["peak_torque_max"] <= bar),
        ("the study under 10 minutes", f"{t_study:.1f} s", t_study < STUDY_BAR),
        ("every parameter within 3 se in >= 95 %", f"lowest {100 * cover:.1f} %", cover >= 0.95),
        ("identified feedforward within 2 % in >= 95 %",
         f"{100 * idn['feedforward_error_within_2_percent']:.1f} %",
         idn["feedforward_error_within_2_percent"] >= 0.95)]
    for what, got, ok in bars:
        print(f"  {'met   ' if ok else 'MISSED'} {what}: {got}")
    return 0 if all(ok for _, _, ok in bars) else 1


if __name__ == "__main__":
    sys.exit(main())
