"""Exit statuses of every `fivebar` subcommand (README: exit status), named once."""
from __future__ import annotations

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
