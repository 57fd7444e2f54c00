"""One identified plant through the node suite (the bench issue's "through the suite"): what a
user does once the machine is identified.

1. A plant of the robustness study (sample N of seed S, every drive effect on) runs the
   excitation under the motor PD, read through the bench's encoders, and is identified from
   it, as `fivebar robustness --identify` does for each plant.
2. model.yaml: the identified robot and drive (`fivebar identify --write`'s writer);
   plant.yaml: the true plant and the drive gains, for joint_sim_node only.
3. `fivebar run --case D --mode realtime --params-file model.yaml --params-file plant.yaml
   --record run.mcap`: the planner solves case D with the identified masses, the dynamics node
   feeds forward the identified model, the drives are the true plant under the motor PD.
4. `fivebar analyze run.mcap`, and the same plant run offline (the study's run of that sample).

Prints each check beside its bar: the goal reached, 0 underruns and 0 late commands, and the
suite's and the recording's max abs(C - C_plan) equal to the offline run's within 1e-9 m.

    python bench/bench_identified_suite.py [--sample N] [--seed S] [--excitation FILE]
                                           [--out DIR]
"""
import argparse
import json
import os
import subprocess
import sys

import yaml

from fivebar_bringup.cli.identify import write_model
from fivebar_dynamics import identify as ident
from fivebar_dynamics.harmonic_drive import DriveParams
from fivebar_dynamics.params import RobotParams
from fivebar_planner import excitation as exm
from fivebar_planner.plan import build_plan, case_spec
from fivebar_sim import robustness as rb
from fivebar_sim.identification import run_excitation
from fivebar_sim.sensors import Sensors
from fivebar_sim.simulate import GAINS

AGREE = 1e-9       # m


def fivebar(*args):
    """`fivebar ARGS --json`: its exit status and JSON."""
    r = subprocess.run([sys.executable, "-m", "fivebar_bringup.cli", *args, "--json"],
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if not r.stdout.strip():
        sys.exit(f"fivebar {' '.join(args)}: exit {r.returncode}\n{r.stderr[-3000:]}")
    return r.returncode, json.loads(r.stdout)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sample", type=int, default=0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--excitation", help="an excitation file (fivebar plan --excitation "
                    "--write-plan); default: designed for case D's start, as the study does")
    ap.add_argument("--out", default="out/identified_suite")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    p, dr = RobotParams(), DriveParams.catalog()
    spec = case_spec("D")
    if a.excitation:
        ex = exm.Excitation.read(a.excitation)
    else:
        ex, _ = exm.design(p, dr, spec.start)
    names, rows = rb.draw(rb.DEFAULT_SPREAD, dr, a.sample + 1, a.seed)
    row = rows[a.sample]
    p_true, d_true = rb.plant_of(p, dr, names, row)
    rec = run_excitation(p, dr, ex, p_true, d_true, GAINS["pd"],
                         Sensors.bench(a.seed * 100003 + a.sample))
    rp, dp = ident.identified_model(ident.identify(p, dr, rec.signals(p, dr)))
    model, plant = os.path.join(a.out, "model.yaml"), os.path.join(a.out, "plant.yaml")
    write_model(model, rp, dp, [f"the excitation of study sample {a.sample} (seed {a.seed})"])
    doc = yaml.safe_load(rb.sample_parameter_file(p, dr, names, row, GAINS["pd"]))
    with open(plant, "w") as f:
        f.write(f"# study sample {a.sample} (seed {a.seed}): the true plant and the motor PD\n")
        yaml.safe_dump({"/**/joint_sim_node": doc["/**/joint_sim_node"]}, f, sort_keys=False)
    job = rb.prepare(rp, build_plan(spec, rp), dp, ["pd"], rb.DEFAULT_SPREAD,
                     {"pd": GAINS["pd"]})
    offline = rb.run_one(job, p_true, d_true, GAINS["pd"])
    bag = os.path.join(a.out, "run.mcap")
    rc, run = fivebar("run", "--case", "D", "--mode", "realtime", "--params-file", model,
                      "--params-file", plant, "--record", bag, "--overwrite")
    rc_a, rep = fivebar("analyze", bag)
    drives = run.get("sim") or {}
    counts = [int(float(drives.get(k, -1))) for k in ("underruns", "late_commands")]
    print(f"sample {a.sample} (seed {a.seed}): model {model}, plant {plant}")
    print(f"  offline (the study's run): error max {offline['error_max']!r} m, final C "
          f"{offline['final_C']}")
    print(f"  suite (realtime, recorded, exit {rc}): error max {run['ee_error_max']!r} m, "
          f"goal reached {run['reached_goal']}, drives at t = {drives.get('sim_time')} s: "
          f"{drives.get('state')}, {counts[0]} underruns, {counts[1]} late commands")
    print(f"  analyze of the bag (exit {rc_a}): error max {rep['ee_error_max']!r} m")
    bars = [("fivebar run exits 0 and reaches the goal", f"exit {rc}, {run['reached_goal']}",
             rc == 0 and run["reached_goal"] is True),
            ("0 underruns, 0 late commands", f"{counts[0]}, {counts[1]}", counts == [0, 0]),
            (f"the suite's error = the offline run's within {AGREE:g} m",
             f"{abs(run['ee_error_max'] - offline['error_max']):.3g} m",
             abs(run["ee_error_max"] - offline["error_max"]) <= AGREE),
            (f"analyze's error = the suite's within {AGREE:g} m",
             f"{abs(rep['ee_error_max'] - run['ee_error_max']):.3g} m",
             rc_a == 0 and abs(rep["ee_error_max"] - run["ee_error_max"]) <= AGREE)]
    for what, got, ok in bars:
        print(f"  {'met   ' if ok else 'MISSED'} {what}: {got}")
    return 0 if all(ok for _, _, ok in bars) else 1


if __name__ == "__main__":
    sys.exit(main())
