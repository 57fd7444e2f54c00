"""Harmonic-drive effects: the curve against its definition, the feedforward through it, the
plant's energy balance with every loss on, and the controllers on a plant unlike the model."""
import math

import numpy as np
import pytest

from fivebar_dynamics import harmonic_drive as hd
from fivebar_dynamics.feedforward import feedforward
from fivebar_dynamics.harmonic_drive import ARCMIN, DriveParams
from fivebar_dynamics.params import ParameterError, RobotParams
from fivebar_sim.plant import Plant
from fivebar_sim import plant_kernels as pk
from fivebar_sim.plant_kernels import _spring, pack
from fivebar_sim.simulate import GAINS, SimConfig, simulate

CAT = DriveParams.catalog()


def _curve(dp=CAT, k=250.0, i=0):
    return dp.curve(k, i)


def test_catalog_curve_keeps_the_catalog_shape_at_the_robot_level():
    """Mid-segment stiffness = K_i k / K3; breakpoints at the catalog's deflections
    (T1/K1 = 1.65 arcmin, shifted by half the lost motion); T odd; V' = T, T' = K."""
    k0, b, dk, w = c = _curve()
    s = 250.0 / 13e3
    d1 = 3.9 / 8.1e3
    lm = ARCMIN / 2
    assert b[1] == pytest.approx(lm + d1) and d1 / ARCMIN == pytest.approx(1.655, abs=1e-3)
    for e, K in ((0.5 * lm * 0.5, 0.25 * 8.1e3 * s), (lm + 0.5 * d1, 8.1e3 * s),
                 (b[2] + 1e-3, 13e3 * s)):
        assert hd.curve_torque(k0, b, dk, w, e)[2] == pytest.approx(K, rel=1e-12)
    e = np.linspace(-4e-3, 4e-3, 4001)
    T = np.array([hd.curve_torque(k0, b, dk, w, x)[0] for x in e])
    V = np.array([hd.curve_torque(k0, b, dk, w, x)[1] for x in e])
    K = np.array([hd.curve_torque(k0, b, dk, w, x)[2] for x in e])
    assert np.allclose(T, -T[::-1], atol=1e-15)
    de = e[1] - e[0]
    assert np.max(np.abs(np.gradient(V, de)[1:-1] - T[1:-1])) <= 1e-5 * np.max(np.abs(T))
    assert np.max(np.abs(np.gradient(T, de)[1:-1] - K[1:-1])) <= 1e-3 * K.max()
    d = hd.curve_derivatives(c, e)            # the numpy form used by the feedforward
    assert np.allclose(d[0], T, rtol=0, atol=1e-13) and np.allclose(d[1], K, atol=1e-10)
    for j in (1, 2):                           # derivatives consistent (T is C^4)
        num = np.gradient(d[j], de)
        assert np.max(np.abs(num[2:-2] - d[j + 1][2:-2])) <= 2e-2 * np.max(np.abs(d[j + 1]))


def test_inverse_curve_and_its_derivatives():
    """T(T^-1(W)) = W; the inverse's derivatives (what the feedforward's jets use) agree with
    central differences, on the curve the feedforward inverts (no lost motion)."""
    c = _curve(CAT.model_part())
    W = np.linspace(-0.6, 0.6, 1201)
    e = hd.inverse_curve(c, W)
    assert np.max(np.abs(hd.curve_derivatives(c, e)[0] - W)) <= 1e-15
    g = hd.inverse_derivatives(c, W)
    h = 1e-5
    for j in (1, 2):
        up, down = hd.inverse_derivatives(c, W + h), hd.inverse_derivatives(c, W - h)
        num = (up[j - 1] - down[j - 1]) / (2 * h)
        assert np.allclose(num, g[j], rtol=1e-4, atol=1e-6 * np.max(np.abs(g[j])))


def test_linear_curve_is_the_papers_spring_exactly():
    k0, b, dk, w = DriveParams().curve(250.0, 0)
    for e in (-3e-3, 1e-4, 2.5e-3):
        T, V, K = hd.curve_torque(k0, b, dk, w, e)
        assert T == 250.0 * e and V == pytest.approx(125.0 * e * e, rel=1e-15) and K == 250.0


def test_feedforward_with_a_linear_shaped_curve_equals_the_papers(paper, plans):
    """The general path (inverse curve through the jets), given a curve whose segments all have
    the robot's stiffness, equals the paper's feedforward to 1e-12."""
    plan = plans["D"]
    t = np.linspace(0.0, plan.T, 2001)
    flat = DriveParams(stiffness_curve="catalog", curve_stiffness=(1e4, 1e4, 1e4))
    a, b = feedforward(paper, plan, t), feedforward(paper, plan, t, drive=flat)
    assert np.max(np.abs(a.tau - b.tau)) <= 1e-12
    assert np.max(np.abs(a.qa[:2] - b.qa[:2])) <= 1e-12 * np.max(np.abs(a.qa[:2]))


def test_feedforward_through_the_nonlinear_curve_stays_finite_at_the_crossing(paper, plans):
    """Catalog curve + friction: q_a derivatives agree with finite differences of q_a, and the
    torque is finite and continuous across t_s (the crossing condition is link-side)."""
    plan = plans["D"]
    t = np.linspace(0.0, plan.T, 40001)
    ff = feedforward(paper, plan, t, drive=CAT)
    dt = t[1] - t[0]
    for j in (0, 1):
        num = np.gradient(ff.qa[j], dt, axis=1)[:, 5:-5]
        assert np.max(np.abs(num - ff.qa[j + 1][:, 5:-5])) <= 1e-5 * np.max(np.abs(ff.qa[j + 1]))
    ts = plan.crossings[0].t_s
    near = np.abs(t - ts) < 0.01
    assert np.isfinite(ff.tau).all() and np.max(np.abs(ff.tau[0])) < 10.0
    assert np.max(np.abs(np.diff(ff.tau[0][:, near], axis=1))) < 0.01
    lin = feedforward(paper, plan, t)
    assert np.max(np.abs(ff.tau[0] - lin.tau[0])) > 0.1       # the curve and friction matter


def test_hysteresis_loop_width_is_the_parameter():
    """Cycling the deflection quasi-statically through the Dahl element: at zero transmission
    torque the loop is `hysteresis` wide (rad); the element only dissipates."""
    h = ARCMIN
    dp = DriveParams(stiffness_curve="catalog", hysteresis=(h, h))
    prm = pack(RobotParams(), 0.0, 0.0, dp)
    n = 50.0
    e = np.concatenate([np.linspace(0, 2e-3, 4000), np.linspace(2e-3, -2e-3, 8000),
                        np.linspace(-2e-3, 2e-3, 8000)])
    z, loss, zero = 0.0, 0.0, []
    prev = None
    for i in range(1, len(e)):
        de = e[i] - e[i - 1]
        q = e[i]                        # q_a = 0: the deflection is the link angle
        s, _, zd, l, _ = _spring(prm, 0, q, de, 0.0, 0.0, z, n)
        z += zd
        loss += l
        if prev is not None and np.sign(s) != np.sign(prev) and i > 4000:
            zero.append(q)
        prev = s
    assert loss > 0
    width = max(zero) - min(zero)
    assert width == pytest.approx(h, rel=0.1)


@pytest.mark.parametrize("effects", ["all", "friction+hysteresis"])
def test_energy_balance_with_losses(paper, plans, effects):
    """E - E0 = W_motors - D, where D integrates friction and hysteresis losses (each >= 0), with
    the drives' effects on and the link law acting."""
    dp = CAT if effects == "all" else DriveParams(hysteresis=(ARCMIN, ARCMIN),
                                                  coulomb=(0.05, 0.05), stribeck=(0.08, 0.08),
                                                  viscous=(0.002, 0.002))
    res = simulate(paper, plans["D"], SimConfig(gains=GAINS["link"], drive=dp, model_drive=dp))
    assert res.summary["energy_balance_rel"] <= 1e-6
    D = res.y[:, 9]
    assert np.all(np.diff(D) >= -1e-15) and D[-1] > 1e-3


def test_drive_parameters_are_checked():
    with pytest.raises(ParameterError, match="drive.stribeck"):
        DriveParams(coulomb=(0.1, 0.1), stribeck=(0.05, 0.05))
    with pytest.raises(ParameterError, match="drive.stiffness_curve"):
        DriveParams(stiffness_curve="cubic")
    with pytest.raises(ParameterError, match="drive.curve_stiffness"):
        DriveParams(curve_stiffness=(3.0, 2.0, 1.0))
    with pytest.raises(ParameterError, match="drive.lost_motion"):
        DriveParams(lost_motion=(-1e-4, 0.0))
    for bad in (0.0, 0.2, math.nan):
        with pytest.raises(ParameterError, match=r"drive.hysteresis_smoothing.*in \(0, 0.1\] s"):
            DriveParams(hysteresis_smoothing=bad)


def test_rigid_joints_refuse_drive_effects(paper):
    with pytest.raises(ValueError, match="flexible joints"):
        Plant(paper.replace(k=math.inf), drive=CAT)


def test_controllers_on_the_issues_plant(paper, plans):
    """The issue's measurement (plant m2 = m3 = 1.48 kg, k = 225, I_a = 0.070; model the paper's):
    feedforward alone misses the goal by ~11 mm; the motor PD and the link law reach it."""
    plant = paper.replace(m2=1.48, m3=1.48, k=225.0, I_a=0.070)
    ff = simulate(paper, plans["D"], SimConfig(), plant=plant).summary
    assert ff["ee_error_max"] == pytest.approx(33.8e-3, abs=0.1e-3)
    assert ff["goal_distance"] == pytest.approx(11.0e-3, abs=0.1e-3) and not ff["reached_goal"]
    for c in ("pd", "link"):
        s = simulate(paper, plans["D"], SimConfig(gains=GAINS[c]), plant=plant).summary
        assert s["reached_goal"] and s["ee_error_max"] <= 0.3e-3, c


KE_ONLY = DriveParams.catalog(lost_motion=(0.0, 0.0), hysteresis=(0.0, 0.0))


def test_a_known_kinematic_error_is_fed_forward(paper, plans):
    """The catalog drive without its history effects (curve, friction, 1 arcmin of kinematic
    error): fed forward with the kinematic error known, the independent plant follows case D as
    closely as the paper's springs do (2.5e-7 m); without it, by about 1 mm."""
    err = {}
    for known in (False, True):
        model = KE_ONLY.replace(kinematic_error_known=known).model_part()
        s = simulate(paper, plans["D"], SimConfig(drive=KE_ONLY, model_drive=model)).summary
        err[known] = s["ee_error_max"]
    assert err[True] < 1e-6 < 1e-4 < err[False]


def _at_rest(p, dp):
    """A plant with drives dp reset at rest at C = (0.03, 0.27) m, and the largest deflection
    q_d + q_a/n - A sin(2 q_a + phi) of its joints there (rad)."""
    plant = Plant(p, drive=dp)
    plant.reset_at_rest(0.03, 0.27)
    qa, _, q, _ = plant._drive_state()
    return plant, max(abs(q[i] + qa[i] / p.n - dp.kinematic_error[i]
                          * math.sin(2 * qa[i] + dp.kinematic_error_phase[i])) for i in range(2))


def test_a_plant_with_a_kinematic_error_rests_with_its_springs_unloaded(paper):
    """At rest the deflection q_d + q_a/n - A sin(2 q_a + phi) is 0: no spring torque, and with no
    torque the plant stays where it is."""
    plant, deflection = _at_rest(paper, KE_ONLY)
    assert deflection < 1e-15
    qa, _, q, _ = plant._drive_state()
    for i in range(2):                                              # not the rest without it
        assert abs(qa[i] + paper.n * q[i]) > 0.1 * paper.n * KE_ONLY.kinematic_error[i]
    assert np.abs(plant.spring_torques()).max() < 1e-9
    y0 = plant.y.copy()
    for _ in range(100):
        plant.step((0.0, 0.0))
    assert np.abs(plant.y[:2] - y0[:2]).max() < 1e-12


def test_the_drives_start_from_where_they_stand(paper, plans):
    """A model that does not know the kinematic error believes the motor at rest at -n q_d: the
    drive re-bases its reference at the first period by the motor's offset n A sin(2 q_a + phi)
    (homing), so the motor PD starts at 0 instead of kp n A (about 150 N m here); without a
    kinematic error nothing is offset."""
    from fivebar_sim.simulate import command_table, table_refs
    for dp, offset in ((KE_ONLY, True), (KE_ONLY.replace(kinematic_error=(0.0, 0.0)), False)):
        plant = Plant(paper, drive=dp, kp=GAINS["pd"].kp, kd=GAINS["pd"].kd)
        plant.reset_at_rest(*plans["D"].spec.start)
        table = command_table(paper, plans["D"], plant.period, "zoh", drive=dp.model_part())
        refs = table_refs(table)
        qa = plant.y[4:6].copy()
        plant.step(table.cmd[0], refs[0], refs[1])
        off = plant.prm[[pk.D0_ + pk.DQO_, pk.D0_ + pk.NJ + pk.DQO_]]
        want = [paper.n * dp.kinematic_error[i]
                * math.sin(2 * qa[i] + dp.kinematic_error_phase[i]) for i in range(2)]
        assert off == pytest.approx(want, abs=1e-12)
        assert (np.abs(off).min() > 1e-3) == offset
        assert np.abs(plant.applied - table.cmd[0]).max() < 0.05


def test_a_kinematic_error_that_makes_the_transmission_fold_back_is_refused(paper, plans):
    """q_a/n - A sin(2 q_a + phi) is monotonic only for 2 n A < 1 (n = 50: A < 0.01 rad); the
    plant and the feedforward name the parameter and the bound."""
    bad = KE_ONLY.replace(kinematic_error=(0.011, 0.0), kinematic_error_known=True)
    with pytest.raises(ParameterError, match=r"drive.kinematic_error.*< 1 / \(2 robot.n\) = 0.01"):
        Plant(paper, drive=bad)
    with pytest.raises(ParameterError, match="drive.kinematic_error"):
        feedforward(paper, plans["D"], np.array([0.5]), drive=bad)
    Plant(paper, drive=bad.replace(kinematic_error=(0.0099, 0.0)))


def test_the_unloaded_rest_and_the_feedforward_converge_near_the_kinematic_errors_bound(paper):
    """2 n A = 0.9 (A = 0.009 rad, n = 50): the fixed points contract slowly; the rest still
    leaves the springs unloaded and the feedforward's motor angle meets its deflection (60 and
    40 steps, the former counts, left errors of about 1e-4 rad)."""
    dp = DriveParams(kinematic_error=(0.009, 0.009), kinematic_error_phase=(0.4, -1.1),
                     kinematic_error_known=True)
    assert _at_rest(paper, dp)[1] < 1e-14
    from fivebar_planner.plan import build_plan, case_spec
    plan = build_plan(case_spec("D"), paper)
    ff = feedforward(paper, plan, np.array([0.3, 1.4]), drive=dp)
    lin = feedforward(paper, plan, np.array([0.3, 1.4]))
    for i in range(2):      # the linear spring's deflection is the drive's: e = q + q_a/n - eps
        eps = 0.009 * np.sin(2 * ff.qa[0][i] + dp.kinematic_error_phase[i])
        e = ff.q[0][i] + ff.qa[0][i] / paper.n - eps
        e_lin = lin.q[0][i] + lin.qa[0][i] / paper.n
        assert np.abs(e - e_lin).max() < 1e-13


def test_the_hysteresis_branches_are_the_dahl_elements_path():
    """Along a link torque with several reversals, the closed-form branches (drive_history)
    give the deflection and hysteresis torque that an ODE solver integrating the Dahl element
    (dz/dt = sigma de/dt (1 - sgn(de/dt) z / T_h), T(e) + z = -W) gives."""
    from scipy.integrate import solve_ivp
    from fivebar_dynamics import drive_history as dh
    dp = CAT.replace(hysteresis_known=True)
    k, i = 250.0, 0
    T_h, sig = dp.hysteresis_terms(k, i)
    curve = dp.curve(k, i)

    def W_of_t(t):
        t = np.asarray(t, dtype=float)
        w = 2 * math.pi
        return (0.3 * np.sin(w * t) + 0.1 * np.sin(3.3 * w * t),
                0.3 * w * np.cos(w * t) + 0.33 * w * np.cos(3.3 * w * t))

    br = dh.branches(dp, k, i, W_of_t, 2.0)
    assert len(br.t0) >= 6                      # the torque reverses that often

    def rhs(t, z):
        W, Wd = W_of_t(t)
        e = hd.inverse_curve(curve, np.array([-W - z[0]]))[0]
        K = hd.curve_derivatives(curve, e)[1]
        s = -np.sign(Wd)
        g = sig * (1 - s * z[0] / T_h)
        return [-Wd * g / (K + g)]

    t = np.linspace(0.0, 2.0, 401)
    ref = solve_ivp(rhs, (0.0, 2.0), [0.0], t_eval=t, rtol=1e-11, atol=1e-14, max_step=1e-3)
    s, e_r, z_r = br.at(t)
    e = dh.solve_deflection(br, s, e_r, z_r, W_of_t(t)[0])
    z = dh._z(br, s, e_r, z_r, e)[0]
    assert np.max(np.abs(z - ref.y[0])) < 1e-6 * T_h
    assert np.max(np.abs(hd.curve_derivatives(curve, e)[0] + z + W_of_t(t)[0])) < 1e-12


def test_the_hysteresis_smoothing_spreads_the_lost_motion_step_as_a_gaussian():
    """Where the link torque crosses zero within a fraction of a millisecond, the exact
    correction steps by the lost motion's width; smoothed by a Gaussian of sigma, its rate and
    acceleration peak at step / (sigma sqrt(2 pi)) and step e^-1/2 / (sigma^2 sqrt(2 pi)), so the
    motor's torque there falls as 1 / sigma^2, while the correction at rest is kept."""
    from types import SimpleNamespace
    from fivebar_dynamics import drive_history as dh
    p = RobotParams()
    dp = CAT.replace(hysteresis=(0.0, 0.0), hysteresis_known=True)
    lm = dp.lost_motion[0]
    rate = 200.0                                      # N m/s through zero at t = 1 s

    def W_of_t(t):
        t = np.asarray(t, dtype=float)
        W = 2.0 * np.tanh(rate * (t - 1.0) / 2.0)
        return (np.stack([W, W]), np.stack([rate / np.cosh(rate * (t - 1.0) / 2.0) ** 2] * 2))

    W_end = np.array([W_of_t(0.5)[0][0], W_of_t(1.5)[0][0]])
    d_end = (hd.inverse_curve(dp.invertible_part().curve(p.k, 0), -W_end)
             - hd.inverse_curve(dp.model_part().curve(p.k, 0), -W_end))
    exact = d_end[1] - d_end[0]
    assert 0.8 * lm < exact < lm          # most of the width (the soft zone carries the rest)
    t = np.linspace(0.5, 1.5, 20001)
    for sigma in (5e-3, 20e-3):
        hc = dh.HysteresisCorrection(p, SimpleNamespace(T=2.0),
                                     dp.replace(hysteresis_smoothing=sigma), W_of_t)
        d, d1, d2 = hc.jets(t, 2)[0]
        step = d[-1] - d[0]
        assert step == pytest.approx(exact, rel=1e-9)
        g = step / (sigma * math.sqrt(2 * math.pi))
        assert np.abs(d1).max() == pytest.approx(g, rel=0.02)
        assert np.abs(d2).max() == pytest.approx(g * math.exp(-0.5) / sigma, rel=0.03)
        assert d[np.argmin(np.abs(t - 1.0))] == pytest.approx(d[0] + 0.5 * step, abs=0.02 * lm)
    assert DriveParams(hysteresis_smoothing=0.02).linear      # no hysteresis to smooth


def test_a_known_hysteresis_is_followed_and_the_motor_pd_reaches_the_goal(paper, plans):
    """The whole catalog drive on the plant and, known, in the model: with its lost motion and
    hysteresis followed along the plan from the homed start, the motor PD (no link encoder)
    keeps case D within a few micrometres and ends on the goal; left to feedback, the rest's
    hysteresis deflection leaves it about 0.1 mm off (what the study measures)."""
    known = CAT.replace(kinematic_error_known=True)
    out = {}
    for hk in (False, True):
        model = known.replace(hysteresis_known=hk).model_part()
        out[hk] = simulate(paper, plans["D"], SimConfig(gains=GAINS["pd"], drive=CAT,
                                                        model_drive=model)).summary
    assert out[True]["ee_error_max"] < 5e-6 and out[True]["goal_distance"] < 2e-6
    assert out[False]["goal_distance"] > 5e-5


def test_a_plan_starts_from_the_hysteresis_the_one_before_left(paper, plans):
    """The table's z_end is the hysteresis torque at rest at its goal; a plan back from that
    goal, started from it, begins with the motor reference the first ended with (within the
    2e-6 rad that the smoothing's reach into the motion leaves at either end: 4e-8 rad at the
    link), where a start from an unloaded drive would jump by the hysteresis deflection."""
    from fivebar_dynamics.feedforward import command_table
    from fivebar_planner.plan import build_plan, case_spec
    import dataclasses
    model = CAT.replace(kinematic_error_known=True, hysteresis_known=True)
    go = plans["D"]
    spec = case_spec("D")
    back = build_plan(dataclasses.replace(spec, start=spec.goal, goal=spec.start), paper)
    first = command_table(paper, go, 1e-3, "zoh", drive=model)
    assert all(0 < abs(z) <= model.hysteresis_terms(paper.k, i)[0]
               for i, z in enumerate(first.z_end))
    then = command_table(paper, back, 1e-3, "zoh", drive=model, z0=first.z_end)
    fresh = command_table(paper, back, 1e-3, "zoh", drive=model)
    jump = np.abs(then.qa[0] - first.qa[-1])
    assert np.max(jump) < 1e-5 < 1e-3 < np.max(np.abs(fresh.qa[0] - first.qa[-1]))
