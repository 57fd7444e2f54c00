"""Run metrics, in one place: an offline plant run and a recorded run are summarised by the same
functions, from end-effector samples C(t) against the plan's C_plan(t).

Figures that judge the motion (tracking error, goal, assembly modes, singular proximity) are taken
over the plan, t_start <= t <= t_start + T: how long a run lingers after its plan (a loaded host
ends a lockstep run later) must not change them. What follows the plan is reported on its own.
"""
from __future__ import annotations

import numpy as np

from fivebar_dynamics.kinematics import mode_of

GOAL_TOLERANCE = 1e-3   # m: the goal counts as reached within this distance
NEAR_SINGULAR = 0.05    # |kappa| below this counts as near a singularity
STAMP_TOLERANCE = 1e-9  # s: sample times are compared with the plan's ends to within this


def plan_mask(t, t_start, duration):
    """Samples within the plan [t_start, t_start + duration]."""
    t = np.asarray(t, dtype=float)
    return (t >= t_start - STAMP_TOLERANCE) & (t <= t_start + duration + STAMP_TOLERANCE)


def after_mask(t, t_start, duration):
    """Samples after the plan (the drives hold the goal until the run stops them)."""
    return np.asarray(t, dtype=float) > t_start + duration + STAMP_TOLERANCE


def tracking(t, C, C_plan, goal, t_cross=None) -> dict:
    """End-effector error |C - C_plan| over the samples given (those of the plan), its value at the
    last one and at the sample nearest the crossing time, and the distance to the goal at the
    end."""
    e = np.hypot(*(np.asarray(C) - np.asarray(C_plan)).T)
    out = {"ee_error_max": float(e.max()), "ee_error_rms": float(np.sqrt(np.mean(e ** 2))),
           "ee_error_end": float(e[-1]), "final_C": np.asarray(C)[-1].tolist(),
           "t_final": float(t[-1]), "goal": list(goal)}
    out["goal_distance"] = float(np.hypot(*(np.asarray(C)[-1] - np.asarray(goal, dtype=float))))
    out["reached_goal"] = bool(out["goal_distance"] < GOAL_TOLERANCE)
    if t_cross is not None:
        t = np.asarray(t, dtype=float)
        i = int(np.argmin(np.abs(t - t_cross)))
        step = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
        if abs(t[i] - t_cross) <= step + STAMP_TOLERANCE:     # the samples cover the crossing
            out["crossing_time"] = float(t_cross)
            out["ee_error_crossing"] = float(e[i])
    return out


def coverage(t, t_start, duration) -> dict:
    """How completely samples t (those of the plan, sorted) cover [t_start, t_start + duration]
    at their own rate (the median step): expected and missing counts, the largest gap; complete
    when none is missing and the last sample is at the plan's end."""
    t = np.asarray(t, dtype=float)
    if len(t) < 2:
        return {"complete": False, "samples_expected": None, "samples_missing": None}
    step = float(np.median(np.diff(t)))
    expected = int(round(duration / step)) + 1
    end = t_start + duration
    complete = len(t) >= expected and t[-1] >= end - 0.5 * step and t[0] <= t_start + 0.5 * step
    return {"complete": bool(complete), "samples_expected": expected,
            "samples_missing": max(0, expected - len(t)),
            "max_gap_s": float(np.max(np.diff(t)))}


def after_plan(t, C, C_goal) -> dict:
    """The samples that follow the plan: how long they last and how far C strays from the goal."""
    if len(t) == 0:
        return {"after_plan_s": 0.0}
    d = np.hypot(*(np.asarray(C) - np.asarray(C_goal, dtype=float)).T)
    return {"after_plan_s": float(t[-1] - t[0]), "after_plan_drift_max": float(d.max())}


def assembly(kappa2) -> dict:
    """Assembly modes at the first and last sample, and the number of sign changes of kappa_2."""
    k2 = np.asarray(kappa2)
    return {"assembly_before": mode_of(k2[0]), "assembly_after": mode_of(k2[-1]),
            "type2_crossings": int(np.sum(np.sign(k2[1:]) != np.sign(k2[:-1])))}


def time_near(t, kappa) -> float:
    """Time spent with |kappa| < NEAR_SINGULAR: each sample counts until the next one."""
    dt = np.diff(np.asarray(t, dtype=float), append=t[-1])
    return float(np.sum(dt[np.abs(np.asarray(kappa)) < NEAR_SINGULAR]))


def energy_balance(E, W) -> float:
    """max |E - E_0 - W| relative to the larger of the work and the energy change."""
    E, W = np.asarray(E), np.asarray(W)
    scale = max(np.max(np.abs(W)), np.max(np.abs(E - E[0])), 1e-300)
    return float(np.max(np.abs(E - E[0] - W)) / scale)
