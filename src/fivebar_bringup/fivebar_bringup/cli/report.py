"""A run's summary as the user reads it: JSON, or a few lines of text."""
from __future__ import annotations

from .common import dump_json


def report(summary, as_json):
    if as_json:
        dump_json(summary)
    else:
        print_run(summary)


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
    after = s.get("sim_after_plan") or {}
    if str(after.get("level")) == "2":
        print(f"  after the plan, at t = {after.get('sim_time')} s: {after.get('message')} (the "
              f"plan was done; its figures above stand)")
    rtf = f"{s['real_time_factor']:.2f}x" if s.get("real_time_factor") else "?"
    print(f"  {s['sim_time']:.3f} s of sim time, {rtf} real time while stepping")
