"""Exit statuses of every `fivebar` subcommand (README: exit status), named once, and the policy
that gives a run, a watch or a recording its status."""
from __future__ import annotations

import math
import signal

from fivebar_common.ros_interface import fault_after

OK = 0
FAILED = 1            # the run failed, the plant stopped, a write error
USAGE = 2             # bad input: a message names it
GOAL_MISSED = 3       # the motion ended but the goal was not reached
FOREIGN = 4           # another source published on the suite's topics
INTERRUPTED = 130     # SIGINT (128 + 2)
TERMINATED = 143      # SIGTERM (128 + 15)

TEXT = {FAILED: "the run failed", USAGE: "bad input", GOAL_MISSED: "the goal was not reached",
        FOREIGN: "another source published on the suite's topics", INTERRUPTED: "interrupted",
        TERMINATED: "terminated"}


def of_signal(signum) -> int:
    """The conventional status of a command ended by signal `signum`: 128 + signum."""
    return 128 + int(signum)


def of_goal(reached) -> int:
    """0 when the goal was reached (or the question does not arise), else GOAL_MISSED."""
    return GOAL_MISSED if reached is False else OK


def of_recording(summary) -> int:
    """The status of an analysed recording: FOREIGN when it shows a second source, FAILED when
    its samples do not cover the plan (no verdict from data that did not arrive), else the goal's.
    """
    if summary.get("recording_cross_talk"):
        return FOREIGN
    if summary.get("incomplete"):
        return FAILED
    return of_goal(summary.get("reached_goal"))


# exit codes of a child that the run stopped: clean, or ended by the stop while still importing
STOPPED = (0, -signal.SIGINT, -signal.SIGTERM)


def run_status(code, summary, who, log):
    """The exit status of a run from its summary (README: exit status), printed when not 0."""
    hung = [n for n in summary.get("killed_at_stop", ()) if n != "recorder"]
    for n in hung:
        print(f"{who}: {n} had not ended when the run's stop timed out and was killed: its "
              f"shutdown hung (its traceback above, if it printed one at 6 s, says where); "
              f"the run's figures stand", file=log)
    bad = {n: rc for n, rc in summary.get("exit_codes", {}).items()
           if rc not in STOPPED and n != "recorder" and n not in hung}
    if bad:
        print(f"{who}: node(s) ended with a status: {bad}", file=log)
        code = code or FAILED
    sim = summary.get("sim") or {}
    end = summary["t_start"] + summary["duration"] if "duration" in summary else None
    if str(sim.get("level")) == "2" and not code and not fault_after(sim, end):
        print(f"{who}: the drives report an error: {sim.get('message')}", file=log)
        code = FAILED                # a latched fault, reported after the plan's end
    if summary.get("cross_talk"):
        print(f"{who}: messages from another source: {'; '.join(summary['cross_talk'])}", file=log)
        code = code or FOREIGN
    if summary.get("incomplete"):
        drives = drives_verdict(summary)
        print(f"{who}: the observed data is incomplete ({summary['incomplete']}): no verdict "
              f"from it; {drives['text']}", file=log)
        summary["drives_verdict"] = drives
        code = code or FAILED
    if code == 0 and not summary.get("reached_goal"):
        code = GOAL_MISSED
    if code:
        print(f"{who}: exit status {code} ({TEXT.get(code, 'failed')})", file=log)
    return code


def drives_verdict(summary) -> dict:
    """The goal judged from the drives' own report at the plan's end (their C), for a run whose
    observers' data is incomplete."""
    from fivebar_sim.metrics import GOAL_TOLERANCE
    sim = summary.get("sim") or {}
    try:
        c = (float(sim["c_x"]), float(sim["c_y"]))
        t = float(sim["sim_time"])
    except (KeyError, TypeError, ValueError):
        return {"reached_goal": None, "text": "the drives sent no report of C either"}
    goal = summary.get("goal")
    if goal is None or not all(math.isfinite(v) for v in c):
        return {"reached_goal": None, "text": f"the drives report C = {c} at t = {t:g} s"}
    d = math.hypot(c[0] - goal[0], c[1] - goal[1])
    ok = d < GOAL_TOLERANCE
    return {"reached_goal": ok, "goal_distance": d, "C": list(c), "t": t,
            "text": f"the drives report C = ({c[0]:.6f}, {c[1]:.6f}) m at t = {t:g} s: goal "
                    f"{'reached' if ok else 'NOT reached'} (distance {d:.3e} m)"}


def cross_talk(mon, summary) -> list:
    """What says that something besides this run's nodes published on its topics."""
    out = [f"{n} publishers on {t}" for t, n in mon.check_sources().items()]
    out += summary.get("recording_cross_talk", [])
    if mon.bad_messages:
        out.append(f"{mon.bad_messages} malformed plan or status message(s)")
    for who, key, what in (("sim", "conflicting_commands", "conflicting drive commands"),
                           ("dynamics", "plans_refused", "plans refused while one was running")):
        n = int(summary.get(who, {}).get(key, 0) or 0)
        if n:
            out.append(f"{n} {what}")
    return out
