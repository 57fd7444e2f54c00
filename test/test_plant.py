"""The harmonic-drive plant: energy, work, convergence, crossing, rigid mode, bad input."""
import math

import numpy as np
import pytest

from fivebar_dynamics.feedforward import feedforward
from fivebar_dynamics.kinematics import KinematicsError, leg_jets
from fivebar_sim.plant import Plant, PlantError
from fivebar_sim.plant_kernels import N_INPUT, N_STATE, integrate, pack, rhs
from fivebar_sim.simulate import SimConfig, simulate


def _coasting(p, x, y, vx, vy, substeps=10):
    """C moving, motors turning with it (q_a = -n q_d, qd_a = -n qd_d): springs unloaded."""
    lj = leg_jets(p, ([x, vx], [y, vy]))
    pl = Plant(p, substeps=substeps)
    pl.set_state([x, y, vx, vy, -p.n * lj.q1[0], -p.n * lj.q2[0], -p.n * lj.q1[1],
                  -p.n * lj.q2[1]])
    return pl


@pytest.mark.parametrize("kind", ["links only", "coasting through type 2"])
def test_free_motion_conserves_energy(paper, kind):
    if kind == "links only":
        pl = Plant(paper)
        pl.reset_at_rest(0.1, 0.345)
        pl.y[2:4] = (0.3, -0.2)
    else:
        pl = _coasting(paper, 0.0, 0.27, 0.0, -0.1)
    E0 = pl.energy()
    k2 = []
    for _ in range(10_000):                  # 10 s at 1 ms, default substeps
        pl.step((0.0, 0.0))
        k2.append(pl.joint_outputs()["kappa2"])
    assert abs(pl.energy() - E0) <= 1e-9 * E0
    crossings = int(np.sum(np.diff(np.sign(k2)) != 0))
    if kind != "links only":
        assert crossings >= 5                # it really goes through type 2 singularities


def test_energy_change_equals_work_of_torques(paper):
    pl = Plant(paper)
    pl.reset_at_rest(0.05, 0.3)
    E0 = pl.energy()
    for k in range(1500):
        t = k * 1e-3
        pl.step((3.0 * math.sin(7 * t), -2.0 * math.cos(5 * t) + 2.0))
    work = pl.y[8]
    assert abs(work) > 1.0
    assert abs(pl.energy() - E0 - work) <= 1e-8 * abs(work)


def test_friction_dissipates_what_is_accounted(paper):
    pl = Plant(paper, c_motor=0.01, c_link=0.5)
    pl.reset_at_rest(0.05, 0.3)
    pl.y[2:4] = (0.2, 0.1)
    pl.y[6:8] = (3.0, -2.0)
    E0 = pl.energy()
    for _ in range(2000):
        pl.step((0.0, 0.0))
    assert pl.y[9] > 0.01 * E0
    assert abs(pl.energy() - E0 + pl.y[9]) <= 1e-9 * E0


def test_rk4_convergence_order(paper):
    """Halving the substep divides the error by ~16 (order 4)."""
    def final(sub):
        pl = Plant(paper, period=4e-3, substeps=sub)
        pl.reset_at_rest(0.05, 0.3)
        pl.y[2:4] = (0.3, -0.2)
        for k in range(100):
            pl.step((2.0 * math.sin(3 * k * 4e-3), 1.0))
        return pl.y[:8].copy()
    ref = final(64)
    errs = [np.max(np.abs(final(s) - ref)) for s in (1, 2, 4)]
    assert 12 < errs[0] / errs[1] < 20 and 12 < errs[1] / errs[2] < 20


def test_the_plant_and_the_kinematics_share_one_ik(paper, rng):
    """The kernels' elbows (vectors A->B, E->D of the plant's state) are kinematics.leg_point's,
    bit for bit, over the workspace; out of reach, the kernel says which leg, and leg_point
    raises."""
    from fivebar_dynamics.kinematics import base_points, leg_point
    from fivebar_sim.plant_kernels import _links
    prm = pack(paper)
    (ax, _), (ex, _) = base_points(paper)
    n = 0
    for x, y in rng.uniform([-0.3, 0.05], [0.3, 0.5], size=(2000, 2)):
        st, px, py, rx, ry, qx, qy, sx, sy = _links(prm, x, y)
        try:
            (bx, by), (dx, dy) = leg_point(paper, 1, x, y), leg_point(paper, 2, x, y)
        except KinematicsError:
            assert st in (3, 4)
            continue
        n += 1
        assert st == 0 and (px, py, rx, ry) == (bx - ax, by, x - bx, y - by)
        assert (qx, qy, sx, sy) == (dx - ex, dy, x - dx, y - dy)
    assert n > 1000


def test_closure_exact_along_a_run(paper, plans):
    res = simulate(paper, plans["D"], SimConfig())
    from fivebar_dynamics.kinematics import joint_positions
    A, B, C, D, E = joint_positions(paper, res.y[:, 0], res.y[:, 1])
    for (u, v, L) in ((A, B, paper.L1), (B, C, paper.L2), (D, C, paper.L3), (E, D, paper.L4)):
        assert np.max(np.abs(np.hypot(v[0] - u[0], v[1] - u[1]) - L)) <= 1e-14


def test_rhs_inverts_the_core_inverse_dynamics(paper, plans):
    """The plant's accelerations for the feedforward state and torque are the plan's."""
    plan = plans["D"]
    prm = pack(paper)
    dy = np.empty(N_STATE)
    for t in (0.3, 0.9, 1.0, 1.0005, 1.4):
        ff = feedforward(paper, plan, [t])
        c = plan.c_jet(t, 2)
        y = np.zeros(N_STATE)
        y[:8] = [c[0][0], c[1][0], c[0][1], c[1][1], *ff.qa[0, :, 0], *ff.qa[1, :, 0]]
        u = np.zeros(N_INPUT)
        u[:2] = ff.tau[0, :, 0]
        assert rhs(prm, y, u, dy, np.empty(3)) == 0
        assert dy[2:4] == pytest.approx([2 * c[0][2], 2 * c[1][2]], rel=1e-9, abs=1e-9)
        assert dy[6:8] == pytest.approx(ff.qa[2, :, 0], rel=1e-9, abs=1e-9)


def test_case_D_follows_the_plan_through_the_crossing(paper, plans):
    res = simulate(paper, plans["D"], SimConfig(exact=True))
    s = res.summary
    assert s["ee_error_max"] <= 1e-6
    assert s["assembly_before"] == "left" and s["assembly_after"] == "right"
    for hold in ("zoh", "foh"):
        s = simulate(paper, plans["D"], SimConfig(hold=hold)).summary
        assert s["ee_error_max"] <= 1e-6 and s["assembly_after"] == "right", hold


def test_case_C_with_limited_torques_misses_the_goal(paper, plans):
    s = simulate(paper, plans["C"], SimConfig(torque_limit=50.0)).summary
    assert s["saturated_periods"] > 0
    assert not s["reached_goal"] and s["goal_distance"] > 0.01


def test_rigid_plant_against_the_rigid_model(paper, plans):
    rigid = paper.replace(k=math.inf)
    s = simulate(rigid, plans["B"], SimConfig(exact=True)).summary
    assert s["ee_error_max"] <= 1e-9 and s["assembly_after"] == "right"
    prm = pack(rigid)
    dy = np.empty(N_STATE)
    plan = plans["B"]
    for t in (0.4, 1.0, 1.3):
        ff = feedforward(rigid, plan, [t])
        c = plan.c_jet(t, 2)
        y = np.zeros(N_STATE)
        y[:4] = [c[0][0], c[1][0], c[0][1], c[1][1]]
        u = np.zeros(N_INPUT)
        u[:2] = ff.tau[0, :, 0]
        assert rhs(prm, y, u, dy, np.empty(3)) == 0
        assert dy[2:4] == pytest.approx([2 * c[0][2], 2 * c[1][2]], rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("bad", [(float("nan"), 0.0), (0.0, float("inf")), (1.0,)])
def test_bad_torque_rejected_state_kept(paper, bad):
    pl = Plant(paper)
    pl.reset_at_rest(0.05, 0.3)
    pl.step((1.0, 1.0))
    before = pl.y.copy(), pl.t
    with pytest.raises(ValueError, match="rejected"):
        pl.step(bad)
    assert np.array_equal(pl.y, before[0]) and pl.t == before[1]
    pl.step((1.0, 1.0))
    assert np.isfinite(pl.y).all()


def test_unreachable_initial_point(paper):
    pl = Plant(paper)
    with pytest.raises(KinematicsError, match="out of reach"):
        pl.reset_at_rest(0.4, 0.45)


def test_type1_approach_stops_with_time_and_state(paper):
    pl = Plant(paper)
    pl.reset_at_rest(-0.05, 0.4)
    with pytest.raises(PlantError, match=r"stopped at t = .* type 1 .* state"):
        for _ in range(5000):
            pl.step((-30.0, -30.0))


@pytest.mark.parametrize("kw,needle", [
    (dict(period=0.0), "period"), (dict(substeps=0), "substeps"), (dict(hold="poly"), "hold"),
    (dict(torque_limit=-1.0), "torque_limit"), (dict(c_motor=-0.1), "c_motor"),
])
def test_bad_plant_parameters(paper, kw, needle):
    with pytest.raises(ValueError, match=needle):
        Plant(paper, **kw)


def test_integrate_reports_status_and_keeps_last_good_state(paper):
    prm = pack(paper)
    y = np.zeros(N_STATE)
    y[:2] = (0.0, 0.6)                 # out of reach
    st, i = integrate(prm, y, 1e-4, 3, np.zeros((7, N_INPUT)), np.empty(4))
    assert st == 3 and i == 0 and y[1] == 0.6


def test_initial_state_from_joints_in_an_assembly_mode(paper):
    from fivebar_dynamics.kinematics import ik
    q1, q2 = ik(paper, 0.05, 0.3)
    for mode in ("left", "right"):
        pl = Plant(paper)
        pl.reset_from_joints(q1, q2, mode)
        o = pl.joint_outputs()
        assert pl.assembly_mode() == mode
        assert (o["q1"], o["q2"]) == pytest.approx((q1, q2), abs=1e-12)
        assert pl.y[4:6] == pytest.approx((-paper.n * q1, -paper.n * q2), rel=1e-14)
