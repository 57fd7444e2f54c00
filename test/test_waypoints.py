"""Paths through waypoints: the curve's jets against polynomial composition, a path that crosses
the type 2 locus twice (left -> right -> left) with both conditions met and finite torques, the
plan document round trip, and the run through the node suite."""
import json
import math

import numpy as np
import pytest
from numpy.polynomial import polynomial as P

from fivebar_dynamics.feedforward import torque_along
from fivebar_dynamics.kinematics import mode_of, type2_measure
from fivebar_dynamics.params import RobotParams
from fivebar_dynamics.plan_document import plan_document, trajectory_from_document
from fivebar_dynamics.trajectory import ChebLaw, PathTrajectory, WaypointPath
from fivebar_planner.plan import PlanSpec, build_plan

PR = RobotParams()
SPEC = PlanSpec(start=(0.1, 0.345), waypoints=((-0.08, 0.22),), goal=(0.08, 0.32), duration=4.0)


def _sum(polys):
    out = np.zeros(1)
    for q in polys:
        out = P.polyadd(out, q)
    return out


def test_curve_passes_its_points_and_its_jets_compose_exactly():
    pts = [(0.1, 0.345), (-0.02, 0.3), (-0.08, 0.22), (0.08, 0.32)]
    path = WaypointPath(pts)
    for (x, y), s in zip(pts, path.knots):
        assert np.allclose(path.point(s), (x, y), atol=1e-14)
    # a law that is a polynomial in t: C(t) = path(s(t)) is the composed polynomial
    law = ChebLaw(3.0, [0.5, 0.45, 0.0, -0.05, 0.01])
    traj = PathTrajectory(path, law, rigid=False)
    t0 = 1.3
    s_mono = np.polynomial.chebyshev.cheb2poly(law.cheb)
    # s(t) in t: substitute u = 2 t / T - 1
    s_t = _sum(c * P.polypow([-1.0, 2.0 / 3.0], j) for j, c in enumerate(s_mono))
    for i, coef in enumerate(path.coef):
        c_t = _sum(a * P.polypow(s_t, j) for j, a in enumerate(coef))
        # Taylor coefficients at t0: derivatives / k!
        want = [P.polyval(t0, P.polyder(c_t, k)) / math.factorial(k) if k else
                P.polyval(t0, c_t) for k in range(8)]
        got = traj.c_jet(t0, 7)[i]
        assert np.allclose(got, want, rtol=1e-11, atol=1e-13)


@pytest.fixture(scope="module")
def plan():
    return build_plan(SPEC, PR)


def test_two_crossings_left_right_left(plan):
    assert len(plan.crossings) == 2
    k_start = type2_measure(PR, *plan.point(0.0))
    k_mid = type2_measure(PR, *plan.point(0.5))
    k_end = type2_measure(PR, *plan.point(1.0))
    assert (mode_of(k_start), mode_of(k_mid), mode_of(k_end)) == ("left", "right", "left")
    for c in plan.crossings:
        assert abs(type2_measure(PR, *c.point)) <= 1e-12
        assert abs(plan.law(c.t_s) - c.s_star) <= 1e-12
        assert c.condition_met and abs(c.residual_rel) <= 1e-9
    assert np.max(np.abs(plan.law.relative_residuals)) <= 1e-9


def test_torques_stay_finite_and_continuous_through_both_crossings(plan):
    t = np.linspace(0.0, plan.T, 40001)
    tau = torque_along(PR, plan, t)
    assert np.all(np.isfinite(tau)) and np.max(np.abs(tau)) < 20.0
    for c in plan.crossings:
        near = torque_along(PR, plan, np.array([c.t_s - 1e-6, c.t_s, c.t_s + 1e-6]))
        assert np.all(np.isfinite(near))
        assert np.max(np.abs(np.diff(near, axis=0))) < 1e-3


def test_plan_document_round_trip_keeps_the_path(plan):
    doc = json.loads(json.dumps(plan_document(plan, 0.0, 1000.0)))
    assert doc["spec"]["waypoints"] == [[-0.08, 0.22]]
    traj, _, _, _ = trajectory_from_document(doc, PR)
    assert [c.condition_met for c in traj.crossings] == [True, True]
    for t in (0.3, 1.305, 2.97, 3.9):
        a, b = traj.c_jet(t, 4), plan.c_jet(t, 4)
        assert np.allclose(a, b, rtol=1e-12, atol=1e-15)


@pytest.mark.ros
def test_waypoint_plan_runs_through_the_suite(tmp_path):
    """`fivebar run --plan-file` of the waypoint path: both crossings as planned, tracking and
    goal within 10 um."""
    from rosutil import fivebar
    f = tmp_path / "waypoints.yaml"
    f.write_text("start: [0.1, 0.345]\nwaypoints: [[-0.08, 0.22]]\ngoal: [0.08, 0.32]\n"
                 "duration: 4.0\nmodel: flexible\n")
    r = fivebar("run", "--plan-file", str(f), "--json")
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads(r.stdout)
    assert s["type2_crossings"] == 2 and s["crossing_condition_met"]
    assert (s["assembly_before"], s["assembly_after"]) == ("left", "left")
    assert len(s["crossings"]) == 2
    assert s["ee_error_max"] <= 10e-6 and s["goal_distance"] <= 10e-6 and s["reached_goal"]
