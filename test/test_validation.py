"""Offline checks of what the nodes take from the wire: /clock ticks and plan documents."""
import json
import math

import pytest

from fivebar_common.clock_guard import ClockGuard
from fivebar_dynamics.params import RobotParams
from fivebar_common.ros_interface import MessageError
from fivebar_dynamics.plan_document import plan_document, trajectory_from_document
from fivebar_planner.plan import build_plan, case_spec

S = 1_000_000_000


def test_a_single_jump_is_dropped_a_confirmed_one_taken():
    g = ClockGuard(S)
    assert g.offer(0) and g.offer(10_000_000) and g.offer(10_000_000)      # forward and repeated
    # one tick 5 s ahead: held
    assert not g.offer(5 * S)
    # not confirmed: dropped
    assert g.offer(20_000_000) and g.now == 20_000_000 and g.rejected == 1
    assert not g.offer(0)                                                  # back in time: held
    assert g.offer(0) and g.now == 0 and g.restarts == 1                   # confirmed: a restart
    # a real jump, one tick late
    assert not g.offer(100 * S) and g.offer(100 * S + 10_000_000)
    assert g.now == 100 * S + 10_000_000 and g.rejected == 1


def test_a_tick_just_ahead_is_taken_and_cannot_hold_time():
    g = ClockGuard(S)
    g.offer(S)
    assert g.offer(S + 1_000_000)                      # within the step: taken
    assert not g.offer(S + 500_000)                    # the next real tick is behind it: held ...
    assert g.offer(S + 10_000_000)                     # ... and the one after is taken
    with pytest.raises(ValueError):
        ClockGuard(0)


@pytest.fixture(scope="module")
def doc():
    return plan_document(build_plan(case_spec("D"), RobotParams()), 0.0, 1000.0)


def _with(doc, path, value):
    d = json.loads(json.dumps(doc))
    node = d
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return d


def test_the_published_plan_is_taken(doc):
    traj, t_start, rate, plan_id = trajectory_from_document(doc, RobotParams())
    assert traj.T == 2.0 and t_start == 0.0 and rate == 1000.0 and plan_id == doc["plan_id"]
    assert [c.condition_met for c in traj.crossings] == [True]


@pytest.mark.parametrize("path,value,needle", [
    (("spec", "duration"), -1, "spec.duration = -1 is out of range: must be > 0"),
    (("spec", "duration"), math.nan, "spec.duration = nan is not a finite number"),
    (("spec", "duration"), 1e9,
     "spec.duration = 1000000000.0 is out of range: must be > 0 and <= 10000"),
    (("rate",), 0.0, "rate = 0.0 is out of range"),
    (("t_start",), 0.0005, "not on the grid"),
    (("spec", "start"), [0.1], "spec.start = [0.1] is not a point"),
    (("spec", "goal"), [0.1, "x"], "spec.goal = 'x' is not a finite number"),
    (("spec", "model"), "soft", "spec.model = 'soft'"),
    (("chebyshev",), [], "chebyshev is not a list of 1..201"),
    (("chebyshev",), [0.5, 0.5, 0.1], "does not go from s = 0 to 1"),
    (("robot", "k"), 100.0, "other robot parameters (k)"),
    (("plan_id",), 7, "plan_id is not a string"),
    (("crossings",), [{"t_s": 5.0, "imposed": True}], "crossing t_s = 5.0 is out of range"),
    (("format",), "other", "is not fivebar.plan/1"),
])
def test_a_bad_plan_is_refused_with_its_reason(doc, path, value, needle):
    with pytest.raises(MessageError) as e:
        trajectory_from_document(_with(doc, path, value), RobotParams())
    assert needle in str(e.value)


@pytest.mark.parametrize("bad", [[], "plan", None, {"format": "fivebar.plan/1"}])
def test_a_document_that_is_not_a_plan_is_refused(bad):
    with pytest.raises(MessageError):
        trajectory_from_document(bad, RobotParams())
