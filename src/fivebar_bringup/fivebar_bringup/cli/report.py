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
    for line in drives_lines(s, at_end=False):
        print(line)
    rtf = f"{s['real_time_factor']:.2f}x" if s.get("real_time_factor") else "?"
    print(f"  {s['sim_time']:.3f} s of sim time, {rtf} real time while stepping")


def drives_lines(s, at_end=True):
    """The drives' own report in a summary: at the plan's end (their counts), and a fault latched
    after it, which the plan's figures do not include."""
    out = []
    sim, after = s.get("sim") or {}, s.get("sim_after_plan") or {}
    if at_end and "underruns" in sim:
        out.append(f"  drives at t = {sim.get('sim_time')} s: {sim.get('state')}, "
                   f"{sim['underruns']} underrun(s), {sim.get('late_commands', '?')} late "
                   f"command(s)")
    if str(after.get("level")) == "2":
        out.append(f"  after the plan, at t = {after.get('sim_time')} s: {after.get('message')} "
                   f"(the plan was done; the figures above stand)")
    return out
