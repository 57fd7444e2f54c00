"""Motions to goals given at run time (fivebar/goal): from the goal of the plan that has ended,
where the robot is at rest, to the new goal on the segment between them. Every type 2 crossing
of that segment gets its condition (t_s . W_p = 0) when the current plan imposes them, as many
crossings as the segment has. The duration is given, or the shortest for which the paper's law,
time-scaled, keeps |tau| within a limit (optimize.baseline_time, linear springs)."""
from __future__ import annotations

import math

from fivebar_dynamics.params import RobotParams

from .optimize import baseline_time
from .plan import PlanError, PlanSpec, build_plan


def goal_spec(current: PlanSpec, goal, duration: float) -> PlanSpec:
    """The spec from current's goal to `goal` (x, y, m) in `duration` s, with current's model
    and crossing policy (crossing times and speeds: the defaults of each crossing)."""
    x, y = (float(v) for v in goal)
    if not (math.isfinite(x) and math.isfinite(y)):
        raise PlanError(f"goal ({x!r}, {y!r}) is invalid: must be finite numbers, m")
    return PlanSpec(start=tuple(float(v) for v in current.goal), goal=(x, y),
                    duration=float(duration), model=current.model,
                    impose_crossings=current.impose_crossings, case="custom")


def plan_to_goal(current: PlanSpec, goal, p: RobotParams, duration: float,
                 torque_limit: float = 0.0):
    """The plan from current's goal to `goal`: of `duration` s, or with torque_limit > 0 (N m)
    the shortest whose checked peak |tau| is within it (duration: where the search starts).
    PlanError says why there is none (unreachable, a type 1 singularity on the way, ...)."""
    spec = goal_spec(current, goal, duration)
    if torque_limit > 0:
        return baseline_time(spec, p, torque_limit)[1]
    return build_plan(spec, p)
