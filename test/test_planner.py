"""Planner core: laws from boundary conditions, crossings from the model, the paper's cases."""
import math

import numpy as np
import pytest

from fivebar_dynamics.kinematics import joint_positions, type2_measure
from fivebar_dynamics.params import RobotParams
from fivebar_planner.plan import PlanError, PlanSpec, build_plan, case_spec
from fivebar_planner.polylaw import LawError, PolyLaw


def test_case_A_is_the_classical_quintic(plans):
    t = np.linspace(0, 2, 101)
    tau = t / 2
    for case in ("A1", "A2"):
        assert plans[case].law.degree == 5
        assert np.allclose(plans[case].law(t), 10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5,
                           atol=1e-14)
    assert np.allclose(plans["A1"].law.monomial_seconds(), [0, 0, 0, 1.25, -0.9375, 0.1875],
                       atol=1e-13)


def test_case_C_is_the_ninth_order_law(plans):
    t = np.linspace(0, 2, 101)
    u = t / 2
    want = 126 * u ** 5 - 420 * u ** 6 + 540 * u ** 7 - 315 * u ** 8 + 70 * u ** 9
    assert plans["C"].law.degree == 9
    assert np.allclose(plans["C"].law(t), want, atol=1e-13)


def test_degrees_and_residuals(plans):
    assert {c: p.law.degree for c, p in plans.items()} == {"A1": 5, "A2": 5, "B": 8, "C": 9,
                                                           "D": 12}
    for p in plans.values():
        assert np.max(np.abs(p.law.residuals)) <= 1e-12
        for c in p.law.conditions:
            assert p.law.derivative(c.t, c.order) == pytest.approx(c.value, abs=1e-12)


def test_law_derivatives_against_the_monomial_form(plans):
    law = plans["D"].law
    c = np.polynomial.Polynomial(law.monomial_seconds())
    t = np.linspace(0, 2, 17)
    for k in range(7):
        assert np.allclose(law.derivative(t, k), c.deriv(k)(t), rtol=1e-9, atol=1e-9 * 10 ** k)


def test_a_batch_of_instants_gets_each_instants_own_bits(plans):
    """taylor and jet.shift on an array of instants run their recurrences for all orders at once;
    every value equals the one the scalar path computes for that instant alone."""
    from fivebar_dynamics import jet
    law = plans["D"].law
    t = np.concatenate([[0.0, law.T], np.random.default_rng(5).uniform(-0.2, law.T + 0.2, 60)])
    rows = law.taylor(t, law.degree + 2)
    for i, ti in enumerate(t):
        alone = law.taylor(float(ti), law.degree + 2)
        assert [float(r[i]) for r in rows] == [float(v) for v in alone]
    a = [float(v) for v in np.random.default_rng(6).normal(size=25)]
    h = np.random.default_rng(7).uniform(-0.05, 0.05, 40)
    batch = jet.shift(a, h, 6)
    assert len(batch) == 6
    for m, hm in enumerate(h):
        assert [float(r[m]) for r in batch] == jet.shift(a, float(hm))[:6]


def test_crossing_found_on_the_locus_not_at_the_rounded_point(paper, plans):
    cr = plans["D"].crossings[0]
    x, y = cr.point
    assert abs(type2_measure(paper, x, y)) < 1e-12
    assert (x, y) != (0.0, 0.245)
    # on the segment C0 -> Cf: x - 0.1 = y - 0.345
    assert x - 0.1 == pytest.approx(y - 0.345, abs=1e-15)
    assert abs(y - 0.1 * math.sqrt(6)) < 1e-4 and abs(x) < 1e-4
    assert plans["A1"].crossings == []
    assert len(plans["A2"].crossings) == 1 and not plans["A2"].crossings[0].imposed


def _wp_by_finite_differences(p, plan, t, h=2e-4):
    """W_p = m_C1 Gamma_B + m_C2 Gamma_C + m_C3 Gamma_D with accelerations from 4th-order FD."""
    def pos(tt):
        x, y = plan.point(plan.law(tt))
        _, B, C, D, _ = joint_positions(p, x, y)
        return np.array([B, C, D])
    w = [-1 / 12, 4 / 3, -5 / 2, 4 / 3, -1 / 12]
    acc = sum(wi * pos(t + (i - 2) * h) for i, wi in enumerate(w)) / h ** 2
    m = p.masses
    return m.m_C1 * acc[0] + m.m_C2 * acc[1] + m.m_C3 * acc[2], pos(t)


@pytest.mark.parametrize("case,met", [("B", True), ("D", True), ("A2", False), ("C", False)])
def test_crossing_condition_from_independent_accelerations(paper, plans, case, met):
    plan = plans[case]
    cr = plan.crossings[0]
    wp, P = _wp_by_finite_differences(paper, plan, cr.t_s)
    R = P[1] - P[0]
    ts = np.array([-R[1], R[0]]) / paper.L2
    rel = abs(ts @ wp) / np.linalg.norm(wp)
    assert cr.condition_met == met
    if met:
        assert rel < 1e-7
    else:
        assert rel > 0.5


def test_custom_geometry_point_and_speed():
    """Any geometry, any crossing point, any speed: the condition holds where imposed."""
    p = RobotParams(L1=0.24, L2=0.28, L3=0.26, L4=0.25, a=0.18, r2=0.6, r3=0.35, m2=1.3, I2=0.009)
    spec = PlanSpec(start=(0.08, 0.36), goal=(-0.07, 0.16), duration=1.7, model="flexible",
                    crossing_times=(0.8,), crossing_speeds=(1.3,))
    plan = build_plan(spec, p)
    assert plan.law.degree == 12
    cr = plan.crossings[0]
    assert cr.t_s == 0.8 and plan.law.derivative(0.8, 1) == pytest.approx(1.3, abs=1e-12)
    assert abs(type2_measure(p, *cr.point)) < 1e-12
    wp, P = _wp_by_finite_differences(p, plan, cr.t_s, h=1e-4)
    R = P[1] - P[0]
    assert abs(np.array([-R[1], R[0]]) @ wp) / np.linalg.norm(wp) < 1e-6


def test_rigid_custom_has_degree_eight():
    plan = build_plan(PlanSpec(model="rigid", duration=3.0, crossing_times=(1.4,),
                               crossing_speeds=(0.7,)))
    assert plan.law.degree == 8 and plan.crossings[0].condition_met


@pytest.mark.parametrize("spec,needle", [
    (PlanSpec(goal=(0.1, 0.345)), "same point"),
    (PlanSpec(duration=0.0), "duration"),
    (PlanSpec(model="stiff"), "model"),
    (PlanSpec(start=(0.0, 0.6)), "out of reach"),
    (PlanSpec(start=(-0.2 + 0.5 * math.cos(1.0), 0.5 * math.sin(1.0)), goal=(0.0, 0.3)),
     "type 1 singularity of leg 1"),
    (PlanSpec(crossing_times=(1.0, 1.5)), "1 type 2"),
    (PlanSpec(crossing_times=(2.5,)), "0 < t_s"),
    (PlanSpec(start=(float("nan"), 0.3)), "start"),
])
def test_bad_plans_are_explained(spec, needle):
    with pytest.raises(PlanError, match=needle):
        build_plan(spec)


def test_unknown_case():
    with pytest.raises(PlanError, match="valid cases A1, A2, B, C, D"):
        case_spec("E")


def test_polylaw_errors_and_conditioning():
    with pytest.raises(LawError, match="unique"):
        PolyLaw(1.0, [(0.0, 0, 0.0), (0.0, 0, 1.0)])
    with pytest.raises(LawError, match="T ="):
        PolyLaw(-1.0, [(0.0, 0, 0.0)])
    # a degree-16 law stays solvable with small residuals in the scaled Chebyshev basis
    conds = [(0.0, k, 0.0) for k in range(8)] + [(2.0, k,
                                                  1.0 if k == 0 else 0.0) for k in range(8)]
    law = PolyLaw(2.0, conds + [(0.7, 0, 0.2)])
    assert law.degree == 16
    grid = np.linspace(0.0, 2.0, 401)
    for c, r in zip(law.conditions, law.residuals):
        scale = max(1.0, np.max(np.abs(law.derivative(grid, c.order))))
        assert abs(r) <= 1e-12 * scale


def test_a_goal_is_planned_from_the_last_goal_with_its_crossings(paper, plans):
    """A goal's motion starts where the current plan ends (its goal), at rest to the flexible
    model's order, and meets the condition at every type 2 crossing of the new segment: none
    on D's far side, one back across. With a torque limit it is the shortest that keeps |tau|
    within it: at the limit (checked peak) and no longer than needed (5 % shorter exceeds)."""
    from fivebar_planner.goals import plan_to_goal
    from fivebar_planner.optimize import checked_peak, time_scaled
    d = plans["D"].spec
    same = plan_to_goal(d, (-0.05, 0.2), paper, 2.0)
    back = plan_to_goal(d, (0.1, 0.345), paper, 2.0)
    assert same.spec.start == d.goal and same.spec.goal == (-0.05, 0.2)
    assert not same.crossings
    assert len(back.crossings) == 1 and back.crossings[0].condition_met
    k2 = [type2_measure(paper, *c) for c in (back.spec.start, back.spec.goal)]
    assert np.sign(k2[0]) != np.sign(k2[1])
    for pl in (same, back):
        for k in range(1, 5):
            assert np.max(np.abs(pl.law.derivative(np.array([0.0, pl.T]), k))) < 1e-9
    fast = plan_to_goal(d, (0.1, 0.345), paper, 2.0, torque_limit=10.0)
    peak = checked_peak(fast, paper)[0]
    assert 9.99 < peak <= 10.0 and fast.crossings[0].condition_met
    assert checked_peak(time_scaled(fast.spec, paper, 0.95 * fast.T), paper)[0] > 10.0
    with pytest.raises(PlanError):
        plan_to_goal(d, (1.0, 1.0), paper, 2.0)
    with pytest.raises(PlanError):
        plan_to_goal(d, (math.nan, 0.2), paper, 2.0)
