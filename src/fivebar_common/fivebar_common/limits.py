"""Limits and choices shared by every node, the CLI and the offline tools, named once.

Each bounds work that follows from user input before it starts: a rate or period sets how many
periods a run allocates, so both are bounded here.
"""
from __future__ import annotations

RATE_MAX = 20000.0             # Hz: the highest servo, command and state rate
PERIOD_MIN = 1.0 / RATE_MAX    # s: the shortest control period
PERIOD_MAX = 1.0               # s: the longest control period
SUBSTEPS_MAX = 1000            # RK4 substeps per period
MAX_PERIODS = 10_000_000       # periods one plan, simulation or command table may allocate
HOLDS = ("zoh", "foh")         # zoh: the period's mean torque held; foh: a ramp to its end torque
# when the drives' PD acts: at every integrator stage (a servo much faster than the period), or
# once per period on the sampled state
SERVO_UPDATES = ("stage", "period")


def check_period_grid(period, duration, what="period"):
    """ValueError naming `what` unless `period` (s) is in [PERIOD_MIN, PERIOD_MAX] and
    duration / period is at most MAX_PERIODS; returns the number of periods."""
    if not (isinstance(period, (int, float)) and PERIOD_MIN <= period <= PERIOD_MAX):
        raise ValueError(f"{what} = {period!r} is invalid: must be in [{PERIOD_MIN:g}, "
                         f"{PERIOD_MAX:g}] s (rate at most {RATE_MAX:g} Hz)")
    n = int(round(duration / period))
    if n > MAX_PERIODS:
        raise ValueError(f"{what} = {period:g} s over {duration:g} s gives {n} periods: at most "
                         f"{MAX_PERIODS} (a longer period or a shorter run)")
    return n
