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
    assert not g.offer(0) and g.offer(0)                    # the first tick, once confirmed
    assert g.offer(10_000_000) and g.offer(10_000_000)                     # forward and repeated
    # one tick 5 s ahead: held
    assert not g.offer(5 * S)
    # not confirmed: dropped
    assert g.offer(20_000_000) and g.now == 20_000_000 and g.rejected == 1
    assert not g.offer(0)                                                  # back in time: held
    assert g.offer(0) and g.now == 0 and g.restarts == 1                   # confirmed: a restart
    # a real jump, one tick late
    assert not g.offer(100 * S) and g.offer(100 * S + 10_000_000)
    assert g.now == 100 * S + 10_000_000 and g.rejected == 1


def test_a_foreign_first_tick_cannot_set_the_time():
    """A node that starts beside a hostile /clock publisher (5 s ahead, then 1 ms ahead, every
    50 ms) while the drives tick from 0: their time is taken, the foreign ticks never (before:
    the first tick was taken as it came, 5 s ahead, for good)."""
    g = ClockGuard(S)
    taken = []
    for k in range(20):
        for t in (5 * S + k * 50_000_000, 1_000_000 + k * 50_000_000):    # foreign
            if g.offer(t):
                taken.append(t)
        for t in (k * 50_000_000, k * 50_000_000 + 10_000_000):            # the drives'
            if g.offer(t):
                taken.append(t)
    # within one step of the drives' time at every instant (1 ms ahead is within it), the 5 s
    # jumps never
    assert taken and max(taken) < 5 * S
    assert g.now == 19 * 50_000_000 + 10_000_000 and g.rejected >= 20


def test_a_tick_just_ahead_is_taken_and_cannot_hold_time():
    g = ClockGuard(S)
    g.offer(S)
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
    (("plan_id",), 7, "plan_id 7 is invalid: must be 1..64 of 0-9 A-Z a-z . _ -"),
    (("plan_id",), "ab\0cd", "plan_id 'ab\\x00cd' is invalid"),
    (("plan_id",), "x" * 65, "is invalid: must be 1..64"),
    # the whole motion is checked: a law that ends at rest on the type 2 locus, a crossing the
    # document does not declare, C on the base joint A, start = goal
    (("spec", "goal"), [-5.10312146e-05, 0.244948968785], "ends at rest"),
    (("crossings",), [], "crosses a type 2 singularity at t = 1 s"),
    (("spec", "goal"), [-0.2, 0.0], "on the base joint of leg 1"),
    (("spec", "goal"), [0.1, 0.345], "start and goal are the same point"),
    (("crossings",), [{"t_s": 5.0, "imposed": True}], "crossing t_s = 5.0 is out of range"),
    (("format",), "other", "is not fivebar.plan/1"),
])
def test_a_bad_plan_is_refused_with_its_reason(doc, path, value, needle):
    with pytest.raises(MessageError) as e:
        trajectory_from_document(_with(doc, path, value), RobotParams())
    assert needle in str(e.value)


@pytest.mark.parametrize("text,needle", [
    ("x" * 5_000_000, "plan message of 5000000 characters: a plan document (JSON, format "
     "fivebar.plan/1) has at most 1000000"),
    ("not json", "plan message is not JSON (Expecting value: line 1 column 1 (char 0); it starts "
     "'not json'): expected a plan document, format fivebar.plan/1"),
    ("[1, 2]", "plan message is JSON but not an object")])
def test_a_plan_message_that_is_no_document_says_what_was_expected(text, needle):
    from fivebar_dynamics.plan_document import parse_document
    with pytest.raises(MessageError) as e:
        parse_document(text)
    assert needle in str(e.value)


def test_a_clock_drop_says_how_the_tick_differed():
    """10 ms back is 'back in time', not 'further than clock_jump_max'."""
    from fivebar_common.clock_guard import ClockGuard
    g = ClockGuard(1_000_000_000)
    assert not g.offer(20_000_000) and g.offer(20_000_000)
    assert not g.offer(10_000_000) and g.offer(30_000_000)
    assert g.rejected == 1 and g.dropped_why == "0.01 s back in time"
    assert not g.offer(5_030_000_000) and g.offer(40_000_000)
    assert g.dropped_why == "5 s ahead, more than the 1 s allowed"


@pytest.mark.parametrize("bad", [[], "plan", None, {"format": "fivebar.plan/1"}])
def test_a_document_that_is_not_a_plan_is_refused(bad):
    with pytest.raises(MessageError):
        trajectory_from_document(bad, RobotParams())
