"""Feedforward: power balance, exact derivatives, the crossing limit and its absence."""
import math

import numpy as np
import pytest

from fivebar_dynamics.dynamics import link_kinetic_energy
from fivebar_dynamics.feedforward import FeedforwardEvaluator, feedforward, feedforward_jets
from fivebar_dynamics.kinematics import leg_jets


def _energy(p, plan, t, rigid):
    """Links + motors + springs at instants t, from positions and velocities only."""
    ff = feedforward(p, plan, t, order=4, rigid=rigid)
    c = plan.c_jet(np.asarray(t, float), 1)
    lj = leg_jets(p, c)
    VB = (lj.P[0][1], lj.P[1][1])
    VD = (lj.Q[0][1], lj.Q[1][1])
    VC = (c[0][1], c[1][1])
    E = link_kinetic_energy(p, VB, VC, VD) + 0.5 * p.I_a * (ff.qa[1] ** 2).sum(axis=0)
    if not rigid:
        E = E + 0.5 * p.k * ((ff.q[0] + ff.qa[0] / p.n) ** 2).sum(axis=0)
    return E, ff


@pytest.mark.parametrize("case", ["D", "B", "A1"])
def test_power_balance(paper, plans, case):
    """sum tau_i qdot_a,i = dE/dt (dE/dt by a 5-point stencil), also through the crossing."""
    plan = plans[case]
    rigid = plan.rigid
    t = np.concatenate([np.linspace(0.05, 1.95, 39), [1.0, 1.0 + 3e-6, 1.0 - 4e-4, 1.0 + 2e-3,
                                                      0.99, 1.01]])
    h = 1e-3
    stencil = {-2: 1 / 12, -1: -2 / 3, 1: 2 / 3, 2: -1 / 12}
    dE = sum(w * _energy(paper, plan, t + k * h, rigid)[0] for k, w in stencil.items()) / h
    _, ff = _energy(paper, plan, t, rigid)
    power = (ff.tau[0] * ff.qa[1]).sum(axis=0)
    scale = np.max(np.abs(power))
    assert scale > 1.0
    assert np.max(np.abs(power - dE)) <= 1e-8 * scale


def test_motor_equation_with_exact_derivatives(paper, plans):
    """tau = I_a qdd_a + (k/n)(q_d + q_a/n); qdd_a against finite differences of q_a."""
    plan = plans["D"]
    t = np.array([0.3, 0.8, 1.0, 1.2, 1.7])
    ff = feedforward(paper, plan, t)
    h = 1e-3
    qa = [feedforward(paper, plan, t + k * h).qa[0] for k in (-2, -1, 0, 1, 2)]
    qdd = (-qa[0] + 16 * qa[1] - 30 * qa[2] + 16 * qa[3] - qa[4]) / (12 * h * h)
    assert np.allclose(ff.qa[2], qdd, rtol=1e-6, atol=1e-6)
    rhs = paper.I_a * ff.qa[2] + paper.k / paper.n * (ff.q[0] + ff.qa[0] / paper.n)
    assert np.allclose(ff.tau[0], rhs, rtol=1e-12, atol=1e-12)
    assert np.allclose(ff.qa[0], -paper.n / paper.k * ff.W[0] - paper.n * ff.q[0], rtol=1e-14)


def test_case_D_finite_and_smooth_through_the_crossing(paper, plans):
    plan = plans["D"]
    ts = plan.crossings[0].t_s
    hh = 1e-4
    t = ts + hh * np.arange(-400, 401)
    a = feedforward(paper, plan, t, kappa_window=0.02)
    b = feedforward(paper, plan, t, kappa_window=0.05)
    assert np.isfinite(a.tau).all() and not a.unbounded.any()
    scale = np.max(np.abs(a.tau[0]))
    # series and plain division agree wherever one window uses one and the other the other
    assert np.max(np.abs(a.tau[0] - b.tau[0])) <= 1e-9 * scale
    # smooth: second differences near the crossing are like those away from it
    d2 = np.abs(np.diff(a.tau[0], 2, axis=1)) / hh ** 2
    far = feedforward(paper, plan, 0.6 + hh * np.arange(801))
    d2_far = np.abs(np.diff(far.tau[0], 2, axis=1)) / hh ** 2
    assert d2.max() < 3 * max(d2_far.max(), 1.0)
    assert abs(a.kappa2[400]) < 1e-12


def test_case_C_grows_without_bound(paper, plans):
    plan = plans["C"]
    ts = plan.crossings[0].t_s
    hs = np.array([1e-2, 1e-3, 1e-4])
    ff = feedforward(paper, plan, ts - hs)
    mag = np.abs(ff.tau[0]).max(axis=0)
    # tau ~ nu'' ~ 1/h^3 near a crossing where t_s . W_p != 0
    assert mag[1] / mag[0] == pytest.approx(1e3, rel=0.2)
    assert mag[2] / mag[1] == pytest.approx(1e3, rel=0.05)
    assert ff.unbounded[1:].all()
    A2 = plans["A2"]
    ff = feedforward(paper, A2, A2.crossings[0].t_s - np.array([1e-5, 1e-6]))
    mag = np.abs(ff.W[0]).max(axis=0)
    assert mag[1] / mag[0] == pytest.approx(10, rel=0.01)   # rigid: W ~ nu ~ 1/h
    assert np.abs(ff.tau[0]).max() > 100 and ff.unbounded.all()


def test_a_plan_fed_forward_with_other_masses_is_unbounded_at_the_crossing(paper, plans):
    """Case D meets t_s . W_p = 0 for the masses it was solved with only. With link 2 10 %
    heavier the condition fails, the 0/0 at t_s is not removable, and the feedforward (batch and
    single-instant alike) grows like 1/h^3 there and flags it, instead of taking the plan's
    limit series."""
    plan = plans["D"]
    ts = plan.crossings[0].t_s
    heavy = paper.replace(m2=1.1 * paper.m2)
    hs = np.array([1e-3, 1e-4])
    ff = feedforward(heavy, plan, ts + hs)
    mag = np.abs(ff.tau[0]).max(axis=0)
    assert mag[1] / mag[0] == pytest.approx(1e3, rel=0.05)
    assert ff.unbounded.all()
    ev = FeedforwardEvaluator(heavy, plan)
    assert ev(ts + 1e-4)[2] == pytest.approx(tuple(ff.tau[0][:, 1]), rel=1e-9)
    own = feedforward(paper, plan, ts + hs)
    assert not own.unbounded.any() and np.abs(own.tau[0]).max() < 10.0


def test_single_instant_equals_batch(paper, plans):
    plan = plans["D"]
    ev = FeedforwardEvaluator(paper, plan)
    t = np.array([0.0, 0.37, 0.999, 1.0, 1.0004, 1.6, 2.0])
    ff = feedforward(paper, plan, t)
    for i, ti in enumerate(t):
        qa, qad, tau = ev(ti)
        assert qa == pytest.approx(tuple(ff.qa[0, :, i]), rel=1e-13)
        assert qad == pytest.approx(tuple(ff.qa[1, :, i]), rel=1e-12, abs=1e-12)
        assert tau == pytest.approx(tuple(ff.tau[0, :, i]), rel=1e-10, abs=1e-10)


def test_stiff_flexible_tends_to_rigid(paper, plans):
    plan = plans["B"]
    t = np.linspace(0.1, 1.9, 13)
    rigid = feedforward(paper, plan, t, rigid=True)
    stiff = feedforward(paper.replace(k=1e8), plan, t, rigid=False)
    assert np.allclose(stiff.tau[0], rigid.tau[0], rtol=1e-5, atol=1e-5)
    assert np.allclose(rigid.qa[0], -paper.n * rigid.q[0], rtol=1e-15)
    r_inf = feedforward(paper.replace(k=math.inf), plan, t)
    assert r_inf.rigid and np.allclose(r_inf.tau[0], rigid.tau[0], rtol=1e-14)


def test_jet_core_at_rest(paper):
    """At rest the springs are unloaded: q_a = -n q_d, tau = 0."""
    c = ([0.05, 0, 0, 0, 0], [0.3, 0, 0, 0, 0])
    q, qa, tau, W, kappa2, _ = feedforward_jets(paper, c, rigid=False)
    assert qa[0][0] == pytest.approx(-paper.n * q[0][0], rel=1e-15) and tau[0][0] == 0.0


@pytest.mark.parametrize("hold", ["zoh", "foh"])
def test_periods_before_the_plan_command_the_rest_torque(paper, plans, hold):
    """Before t_start the robot waits at the start: its command is the static torque (zero for
    this planar robot at rest), not the plan's first period, which already moves (its mean
    torque is the integral of tau over that period, checked by quadrature)."""
    from scipy.integrate import quad

    from fivebar_dynamics.feedforward import command_table, torque_along
    dt = 1e-3
    tb = command_table(paper, plans["D"], dt, hold)
    assert np.max(np.abs(tb.cmd_before)) < 1e-12
    first = [quad(lambda t, i=i: torque_along(paper, plans["D"], np.array([t]))[0, i], 0.0, dt,
                  epsabs=1e-16)[0] / dt for i in range(2)]
    if hold == "zoh":
        np.testing.assert_allclose(tb.cmd[0], first, rtol=1e-6)
        assert np.max(np.abs(tb.cmd[0])) > 1e-4
    else:
        np.testing.assert_allclose(tb.cmd[0], torque_along(paper, plans["D"], np.array([dt]))[0],
                                   rtol=1e-12)
