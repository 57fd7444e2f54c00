"""The robustness study's speed: 1000 plants x 3 controllers (ff, pd, link), case D, every drive
effect on, on this machine's cores; target: under 2 minutes. Prints the time and the ratio."""
import os
import sys
import time

from fivebar_dynamics.harmonic_drive import DriveParams
from fivebar_dynamics.params import RobotParams
from fivebar_planner.plan import build_plan, case_spec
from fivebar_sim import robustness as rb

TARGET_S = 120.0


def main(samples=1000):
    p = RobotParams()
    plan = build_plan(case_spec("D"), p)
    drive = DriveParams.catalog()
    t0 = time.perf_counter()
    job = rb.prepare(p, plan, drive, ["ff", "pd", "link"], rb.DEFAULT_SPREAD)
    t1 = time.perf_counter()
    names, rows = rb.draw(rb.DEFAULT_SPREAD, drive, samples, 1)
    results = rb.run_study(job, rows)
    t2 = time.perf_counter()
    runs = 3 * samples
    print(f"robustness study, case D, {samples} plants x 3 controllers on {os.cpu_count()} "
          f"core(s): {t2 - t0:.1f} s (command table {t1 - t0:.2f} s, {runs} runs "
          f"{1e3 * (t2 - t1) / runs:.1f} ms each of wall time)")
    print(f"  {t2 - t0:.1f} s / {TARGET_S:g} s target = {(t2 - t0) / TARGET_S:.2f} "
          f"({'met' if t2 - t0 < TARGET_S else 'MISSED'})")
    s = rb.summary(results, ["ff", "pd", "link"])
    for c, v in s.items():
        print(f"  {c:<5} crossed {100 * v['crossed_as_planned']:.1f} %, reached "
              f"{100 * v['reached_goal']:.1f} %, error max p50 {1e3 * v['error_max_p50']:.3f} mm,"
              f" max {1e3 * v['error_max_max']:.3f} mm")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1000)
