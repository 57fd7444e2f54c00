"""Identification: the regressor against the inverse dynamics, exact recovery from the model's
own signals, an excitation that starts and ends at rest within its margins, the encoders'
quantisation, and a motion that cannot identify the links saying which parameters."""
import dataclasses
import functools
import math
from pathlib import Path

import numpy as np
import pytest

from fivebar_dynamics import identify as ident
from fivebar_dynamics import identify_model, identify_rows
from fivebar_dynamics.feedforward import feedforward
from fivebar_dynamics.harmonic_drive import DriveParams
from fivebar_dynamics.params import RobotParams
from fivebar_planner import excitation as exm

C0 = (0.1, 0.345)
READS = 64
HERE = Path(__file__).parent


@functools.lru_cache(maxsize=1)
def designed_excitation():
    """The design of today for case D's start (its defaults, seeded: the same every time), made
    once for the tests that identify a study plant from it."""
    from fivebar_planner.plan import case_spec
    return exm.design(RobotParams(), DriveParams.catalog(), case_spec("D").start)[0]


@pytest.fixture(scope="module")
def motion():
    p, dr = RobotParams(), DriveParams.catalog()
    ex, _ = exm.seeded(p, dr, C0, period=2.0, periods=2, seed=3)
    return p, dr, ex


def test_the_regressor_times_the_point_masses_is_the_link_torque(motion):
    """W = Y m from ident.link_regressor (vector form of eqs. 13-19 by closure) equals the
    feedforward's W (Taylor jets through fivebar_dynamics.dynamics), sample by sample."""
    p, dr, ex = motion
    t = np.linspace(0.0, ex.T, 401)
    ff = feedforward(p, ex, t)
    sig = ident.predicted_signals(p, ex, t)
    Y = ident.link_regressor(ident.chain(p, sig))
    m = p.masses
    W = Y @ np.array([m.m_B1, m.m_C1, m.m_C2, m.m_C3, m.m_D2])
    scale = np.max(np.abs(ff.W[0]))
    assert scale > 0.05
    assert np.max(np.abs(W - ff.W[0].T)) < 1e-12 * scale


def test_exact_signals_give_back_every_parameter(motion):
    """From the model's exact signals (catalog curve and friction, no noise) the fit returns
    the base parameters, I_a, the curve's segment stiffnesses and the friction to 1e-6."""
    p, dr, ex = motion
    model = dr.model_part()
    t = np.arange(0.0, ex.T, 2e-3)
    truth = RobotParams(m1=3.1, I1=0.023, m3=1.2, I_a=0.071)
    d_true = model.replace(stiffness_scale=(0.9, 1.15), coulomb=(0.06, 0.04),
                           stribeck=(0.09, 0.07), viscous=(0.003, 0.0015))
    sig = ident.predicted_signals(truth, ex, t, d_true)
    fit = ident.identify(p, model, sig, kinematic_error=False)
    want = ident.layout(truth, d_true, False).nominal
    assert fit.names == ident.layout(p, model, False).names
    rel = np.abs(fit.theta - want) / np.abs(want)
    assert np.max(rel) < 1e-6, dict(zip(fit.names, rel))
    assert fit.unidentifiable == []
    rp, d2 = ident.identified_model(fit)
    for name in ident.MASSES:
        assert getattr(rp.masses, name) == pytest.approx(getattr(truth.masses, name), rel=1e-6)
    assert rp.I_a == pytest.approx(0.071, rel=1e-6)
    assert d2.stiffness_scale == pytest.approx((0.9, 1.15), rel=1e-6)
    assert d2.coulomb == pytest.approx((0.06, 0.04), rel=1e-6)


def test_the_excitation_starts_and_ends_at_rest_within_its_margins(motion):
    p, dr, ex = motion
    for t in (0.0, ex.T):
        cx, cy = ex.c_jet(t, 5)
        assert (cx[0], cy[0]) == pytest.approx(C0, abs=1e-15)
        assert max(abs(v) for v in cx[1:] + cy[1:]) < 1e-9
    r = exm.assess(p, dr, ex)
    assert r["ok"] and r["one_mode"]
    assert r["kappa2_min"] >= exm.MARGIN and r["kappa1_min"] >= exm.MARGIN
    assert r["torque_peak"] <= exm.TORQUE_MAX and r["speed_peak"] <= exm.SPEED_MAX
    assert 1.0 < r["condition_number"] < 1e6
    back = exm.Excitation.from_dict(ex.to_dict())
    t = np.linspace(0, ex.T, 7)
    assert np.array_equal(back.c_jet(t, 2)[0][2], ex.c_jet(t, 2)[0][2])


def test_the_design_takes_the_best_of_its_starts():
    """design(starts=2) is the better (its objective: the condition number on 240 samples) of
    the two single-start designs from seeds 0 and 1, within the limits."""
    p, dr = RobotParams(), DriveParams.catalog()
    both, rep = exm.design(p, dr, C0, evaluations=40, starts=2)
    singles = [exm.design(p, dr, C0, evaluations=40, seed=s, starts=1)[0] for s in (0, 1)]
    cond = [exm.assess(p, dr, x, samples=240)["condition_number"] for x in singles]
    best = singles[int(np.argmin(cond))]
    assert np.array_equal(both.a, best.a) and np.array_equal(both.b, best.b)
    assert cond[0] != cond[1]
    assert rep["ok"] and rep["kappa2_min"] >= exm.MARGIN and rep["torque_peak"] <= exm.TORQUE_MAX


def test_encoders_quantise_and_add_noise_of_the_stated_counts():
    from fivebar_sim.sensors import Encoder, Sensors
    rng = np.random.default_rng(1)
    q = rng.uniform(-3.0, 3.0, 20000)
    e = Encoder(1 << 12)
    r = e.read(q, rng)
    step = 2 * math.pi / 4096
    assert np.allclose(r / step, np.round(r / step), atol=1e-9, rtol=0)
    assert np.max(np.abs(r - q)) <= 0.5 * step + 1e-15
    noisy = Encoder(1 << 20, 3.0).read(q, rng)
    assert np.std((noisy - q) / (2 * math.pi / (1 << 20))) == pytest.approx(3.0, rel=0.05)
    assert np.array_equal(Sensors().motor.read(q, rng), q)
    with pytest.raises(ValueError, match="counts"):
        Encoder(2.5)


def test_the_readings_noise_is_estimated_from_them():
    """reading_noise: on a 1 Hz motion read at 1 kHz through the bench's link encoder (2^20
    counts/rev, one count of noise: sqrt(1 + 1/12) counts in all, the quantisation dithered by
    the noise), the readings' noise within 3 %; exact readings give none above NOISE_FLOOR."""
    from fivebar_dynamics.motion_signals import NOISE_FLOOR, reading_noise
    from fivebar_sim.sensors import Encoder
    rng = np.random.default_rng(2)
    t = np.arange(0.0, 10.0, 1e-3)
    q = np.column_stack([0.5 * np.sin(2 * np.pi * t), 0.3 * np.cos(2 * np.pi * 0.7 * t)])
    step = 2 * math.pi / (1 << 20)
    sigma = reading_noise(Encoder(1 << 20, 1.0).read(q, rng))
    assert sigma == pytest.approx(np.full(2, step * math.sqrt(1 + 1 / 12)), rel=0.03)
    assert np.all(reading_noise(q) < NOISE_FLOOR)


def test_the_hysteresis_state_of_noisy_readings_is_extrapolated_to_the_exact_one():
    """A Dahl element is driven by every reversal of its deflection, and the encoder's noise
    adds reversals. A study plant's excitation (exact encoders) is read again READS times
    through the bench's encoders. The state identify computes from those readings, averaged
    over them, stands off the state of the exact readings (the independent fact) by more than
    twice the average's own spread (one reading's distance / sqrt(READS)): the noise's bias.
    With each reading's draws of that noise (Signals.link_noise, seeded anew per reading, so
    that the average shows the extrapolation's bias, not one set of draws' error) the average
    comes at least 40 % closer (measured: 49 % and 51 % of the distance remain, about the
    average's own spread)."""
    from fivebar_sim import robustness as rb
    from fivebar_sim.identification import run_excitation
    from fivebar_sim.sensors import Sensors
    from fivebar_sim.simulate import GAINS
    p, dr = RobotParams(), DriveParams.catalog()
    ex = exm.Excitation.read(HERE / "excitation_c37.json")
    names, rows = rb.draw(rb.DEFAULT_SPREAD, dr, 1, 1)
    p_true, d_true = rb.plant_of(p, dr, names, rows[0])
    rec = run_excitation(p, dr, ex, p_true, d_true, GAINS["pd"], Sensors())
    lay = ident.layout(p_true, d_true)
    bench = Sensors.bench()
    rng = np.random.default_rng(5)

    def states(q_a, q_d, seed=0):
        s = ident.signals_from_samples(p, rec.t, q_a, q_d, rec.tau, rec.c, drive=dr,
                                       noise_seed=seed)
        return s, np.array([identify_model.hysteresis_state(lay, s, lay.nominal, [0, len(s)], i)
                            for i in range(2)])

    s, exact = states(rec.q_a, rec.q_d)
    assert s.link_noise is None
    raw, fixed = [], []
    for k in range(READS):
        s, z = states(bench.motor.read(rec.q_a, rng), bench.link.read(rec.q_d, rng), seed=k)
        fixed.append(z)
        raw.append(_states_without_draws(lay, s))
    for i in range(2):
        before = np.sqrt(np.mean((np.mean(raw, axis=0)[i] - exact[i]) ** 2))
        after = np.sqrt(np.mean((np.mean(fixed, axis=0)[i] - exact[i]) ** 2))
        floor = np.sqrt(np.mean((np.array(raw)[:, i] - exact[i]) ** 2)) / math.sqrt(READS)
        assert before > 2.0 * floor and after < 0.6 * before, (i, before, after, floor)


def _states_without_draws(lay, s):
    s = dataclasses.replace(s, link_noise=None)
    return np.array([identify_model.hysteresis_state(lay, s, lay.nominal, [0, len(s)], i)
                     for i in range(2)])


def test_a_slow_straight_line_names_what_it_cannot_identify():
    """A slow straight line read through the bench's encoders: the fit refuses and names the
    link parameters (the motion barely accelerates the links)."""
    from fivebar_planner.plan import PlanSpec, build_plan
    from fivebar_sim.identification import run_excitation
    from fivebar_sim.sensors import Sensors
    from fivebar_sim.simulate import GAINS
    p, dr = RobotParams(), DriveParams()
    plan = build_plan(PlanSpec(start=C0, goal=(0.09, 0.335), duration=3.0), p)
    rec = run_excitation(p, dr, plan, p, dr, GAINS["pd"], Sensors.bench(0))
    with pytest.raises(ident.IdentificationError) as e:
        ident.identify(p, dr, rec.signals(p, dr))
    text = str(e.value)
    assert "cannot identify" in text and "m_C1" in text and "relative standard error" in text


def test_the_excitation_run_is_the_plants_period_by_period(motion):
    """run_excitation's one compiled call records bit for bit what Plant.step gives period by
    period (a plant with every drive effect and the motor PD)."""
    from fivebar_dynamics.feedforward import command_table
    from fivebar_sim.identification import run_excitation
    from fivebar_sim.plant import Plant
    from fivebar_sim.simulate import GAINS, table_refs
    p, dr, ex = motion
    plant_p = p.replace(m2=1.5, I_a=0.07)
    g = GAINS["pd"]
    rec = run_excitation(p, dr, ex, plant_p, dr, g)
    table = command_table(p, ex, 1e-3, "zoh", drive=dr.model_part())
    refs = table_refs(table)
    plant = Plant(plant_p, 1e-3, 10, "zoh", kp=g.kp, kd=g.kd, drive=dr, kp_link=g.kp_link,
                  kd_link=g.kd_link)
    plant.reset_at_rest(*ex.start)
    for k in range(table.n):
        plant.step(table.cmd[k], refs[k], refs[k + 1])
        o = plant.joint_outputs()
        assert np.array_equal(rec.q_a[k + 1], plant.y[4:6]), k
        assert np.array_equal(rec.q_d[k + 1], [o["q1"], o["q2"]]), k
        assert np.array_equal(rec.tau[k + 1], plant.applied), k
        assert np.array_equal(rec.c[k + 1], plant.y[0:2]), k


def test_uneven_samples_are_refused_with_the_reason():
    p = RobotParams()
    t = np.r_[np.arange(0, 1, 1e-3), 1.5 + np.arange(0, 1, 1e-3)]
    z = np.zeros((len(t), 2))
    with pytest.raises(ident.IdentificationError, match="not evenly spaced"):
        ident.signals_from_samples(p, t, z, z, z, z + (0.1, 0.3))


@pytest.fixture(scope="module")
def bench_bag(tmp_path_factory, motion):
    """A bench-like bag (another writer, joint_states alone, wall-clock stamps) of the plant
    (the catalog curve and friction) following the excitation under its motor PD."""
    from hardware_bag import write_joint_states
    from fivebar_sim.identification import run_excitation
    from fivebar_sim.sensors import Sensors
    from fivebar_sim.simulate import GAINS
    p, dr, ex = motion
    rec = run_excitation(p, dr.model_part(), ex, p, dr.model_part(), GAINS["pd"], Sensors())
    d = tmp_path_factory.mktemp("bench")
    write_joint_states(d / "excitation", rec.t, rec.q_a, rec.q_d, rec.tau)
    write_joint_states(d / "no_effort", rec.t, rec.q_a, rec.q_d, rec.tau, effort=False)
    return d, rec


def test_fivebar_identify_writes_a_file_that_robot_takes(bench_bag, tmp_path, capsys):
    """`fivebar identify BAG --robot D --write F --json` on the bag: every parameter with its
    standard error; the link side's ratios (to the reference the report names) within 3 of
    theirs, I_a and the friction within 0.5 % and 2 %; F written, and `fivebar feedforward
    --robot F` takes it. (The link side's scale is weakly determined: the springs reach the
    motor torques as T/n, 0.1 % of them; docs/identification.md.)"""
    import json
    from fivebar_bringup import cli
    d, _ = bench_bag
    robot = tmp_path / "drive.yaml"
    robot.write_text("/**:\n  ros__parameters:\n    drive.stiffness_curve: catalog\n"
                     "    drive.coulomb: [0.05, 0.05]\n    drive.stribeck: [0.08, 0.08]\n"
                     "    drive.viscous: [0.002, 0.002]\n")
    out = tmp_path / "identified.yaml"
    code = cli.main(["identify", str(d / "excitation"), "--robot", str(robot), "--write",
                     str(out), "--json", "--plot", str(tmp_path / "res.png")])
    rep = json.loads(capsys.readouterr().out)
    assert code == 0, rep["error"]
    names = {r["name"]: r for r in rep["parameters"]}
    assert set(ident.ESSENTIAL) <= set(names) and rep["ratios_to"] in names
    for r in rep["parameters"]:
        assert r["se"] > 0, r
        if r["ratio_relative_se"] is not None:
            ratio = r["value"] / rep["link_scale"]
            assert abs(ratio / r["nominal"] - 1.0) <= 3 * r["ratio_relative_se"], r
    assert names["I_a"]["value"] == pytest.approx(0.067, rel=5e-3)
    for n in ("coulomb_1", "coulomb_2", "stribeck_1", "stribeck_2"):
        assert names[n]["value"] == pytest.approx(names[n]["nominal"], rel=2e-2), n
    assert (tmp_path / "res.png").stat().st_size > 10000
    assert cli.main(["feedforward", "--case", "D", "--robot", str(out), "--json"]) == 0
    ff = json.loads(capsys.readouterr().out)
    assert ff


def test_a_bag_without_motor_efforts_names_them(bench_bag, capsys):
    from fivebar_bringup import cli
    d, _ = bench_bag
    assert cli.main(["identify", str(d / "no_effort")]) == 2
    err = capsys.readouterr().err
    assert "no effort of motor_1, motor_2" in err


def test_analyze_takes_the_drives_description_for_the_springs_and_the_motor(paper, plans,
                                                                            tmp_path, capsys):
    """A bench bag of joint_states alone (motor and link angles, rates, efforts) from a run on
    the catalog curve, fed forward exactly: with the drives' description as --robot, analyze
    finds the motor on its feedforward angle and the energy balanced with the curve's closed-form
    energy (the plant's own balance is 1e-14; sampled, the trapezoid's error); read with the
    paper's linear springs, the motor is off by the curve's deflection and the energy balance
    is not closed."""
    import json
    import hardware_bag
    from fivebar_bringup import cli
    from fivebar_dynamics.plan_document import plan_document
    from fivebar_sim.simulate import SimConfig, simulate
    curve = DriveParams(stiffness_curve="catalog")
    r = simulate(paper, plans["D"], SimConfig(drive=curve, model_drive=curve))
    q_a, rate_a = r.y[:, 4:6], r.y[:, 6:8]
    q_d = np.column_stack([r.column("q1"), r.column("q2")])
    rate_d = np.column_stack([r.column("qd1"), r.column("qd2")])
    tau = np.vstack([np.zeros((1, 2)), r.motor_torque])    # the period that ends at t_k
    bag = tmp_path / "bench"
    hardware_bag.write_joint_states(bag, r.t, q_a, q_d, tau, rates=np.hstack([rate_a, rate_d]))
    doc = tmp_path / "plan.json"
    doc.write_text(json.dumps(plan_document(plans["D"], 0.0, 1000.0)))
    robot = tmp_path / "drive.yaml"
    robot.write_text("/**:\n  ros__parameters:\n    drive.stiffness_curve: catalog\n")
    t0 = hardware_bag.WALL_OFFSET_NS
    base = ["analyze", str(bag), "--plan", str(doc), "--t-start",
            f"{t0 // 10**9}.{t0 % 10**9:09d}", "--json"]
    out = {}
    for key, extra in (("curve", ["--robot", str(robot)]), ("linear", [])):
        assert cli.main(base + extra) == 0
        out[key] = json.loads(capsys.readouterr().out)
    assert out["curve"]["sources"]["drives"] == "the drive.* of --robot"
    assert out["curve"]["motor_error_max"] < 2e-5 < 1e-3 < out["linear"]["motor_error_max"]
    # measured: 1.9e-9 against 1.2e-6, and the motor 9.3e-6 rad (the 2.4e-7 m of case D at
    # the zero-order hold) against 1.5e-2 rad off
    assert abs(out["curve"]["energy_balance_rel"]) < 2e-8
    assert abs(out["linear"]["energy_balance_rel"]) > 100 * abs(out["curve"]["energy_balance_rel"])
    assert out["curve"]["ee_error_max"] == out["linear"]["ee_error_max"] < 1e-6


@pytest.mark.slow
def test_a_study_plant_with_every_drive_effect_is_identified():
    """The first of 4 plants of the robustness study (seed 1: masses, inertias, I_a +-10 %,
    stiffness +-20 %, lost motion, hysteresis, friction, a kinematic error of random phase),
    read through the bench's encoders (2^17 / 2^20 counts/rev, one count of noise), the
    designed excitation under the motor PD. Measured before this fit took its phase search,
    its homogeneous link stage and its band: refused (m_C3), every ratio tens of % off.
    Now the kinematic error is found, the masses come back within 8 % (measured 1.7-6.3 %,
    with the plant at rest with its springs unloaded; 1.3-4.3 % when it started preloaded by
    the kinematic error) and within 3 standard errors, I_a within 1e-4."""
    from fivebar_sim import robustness as rb
    from fivebar_sim.identification import run_excitation
    from fivebar_sim.sensors import Sensors
    from fivebar_sim.simulate import GAINS
    p, dr = RobotParams(), DriveParams.catalog()
    ex = designed_excitation()
    names, rows = rb.draw(rb.DEFAULT_SPREAD, dr, 4, 1)
    p_true, d_true = rb.plant_of(p, dr, names, rows[0])
    rec = run_excitation(p, dr, ex, p_true, d_true, GAINS["pd"], Sensors.bench(0))
    fit = ident.identify(p, dr, rec.signals(p, dr))
    want = dict(zip(fit.names, ident.layout(p_true, d_true, True).nominal))
    for i in (1, 2):
        a, b = (fit.value(f"kinematic_error_{x}_{i}") for x in ("cos", "sin"))
        wa, wb = want[f"kinematic_error_cos_{i}"], want[f"kinematic_error_sin_{i}"]
        assert math.hypot(a - wa, b - wb) < 0.01 * math.hypot(wa, wb)
    assert fit.value("I_a") == pytest.approx(want["I_a"], rel=1e-4)
    for n in ident.MASSES:
        assert fit.value(n) == pytest.approx(want[n], rel=0.08), n
        assert abs(fit.value(n) - want[n]) <= 3.0 * fit.error(n), n


def test_the_fits_filtering_is_scipys_zero_phase_filter(motion):
    """The fit filters its rows hundreds of times, with the filter's state computed once and only
    the theta-dependent Jacobian entries filtered again: the same rows as scipy's sosfiltfilt of
    the whole Jacobian, at another theta too."""
    from scipy.signal import sosfiltfilt
    p, dr, ex = motion
    t = np.arange(0.0, ex.T, 1e-3)
    sig = dataclasses.replace(ident.predicted_signals(p, ex, t, dr.model_part()), band=8.0)
    lay = ident.layout(p, dr, True)
    prob = identify_rows.problem(lay, [sig])
    assert prob.sos is not None
    for scale in (1.0, 1.03):
        th = lay.nominal * scale
        _, J = identify_model.predict(lay, prob.s, prob.Y, th,
                                      identify_model.hysteresis_states(lay, prob.s, th,
                                                                       prob.bounds))
        a, b = prob.runs[0]
        ref = sosfiltfilt(prob.sos, J[a:b], axis=0)
        assert np.allclose(identify_rows.zero_phase(prob.sos, prob.zi, J[a:b]), ref, rtol=0,
                           atol=1e-12 * np.abs(ref).max())
        assert np.array_equal(prob.jacobian_rows(J), prob.rows(J))


def test_the_phase_scans_rows_are_the_fits_at_each_kinematic_error(motion):
    """The phase scan forms only the link-side columns of the link rows and keeps each joint's
    block for its kinematic error: at every step of a sequence that moves joint 1's error, then
    joint 2's, then both back, and on a subset (the jackknife's), they are exactly those of the
    whole evaluation."""
    p, dr, ex = motion
    t = np.arange(0.0, ex.T, 1e-3)
    sig = dataclasses.replace(ident.predicted_signals(p, ex, t, dr.model_part()), band=8.0)
    lay = ident.layout(p, dr, True)
    prob = identify_rows.problem(lay, [sig])
    L = ident._groups(lay)[0]
    th = lay.nominal.copy()
    steps = [th.copy()]
    for name, v in (("kinematic_error_cos_1", 2e-4), ("kinematic_error_sin_2", -3e-4)):
        th[lay.index(name)] = v
        steps.append(th.copy())
    steps.append(lay.nominal.copy())
    for prb in (prob, prob.subset(np.arange(len(prob.t)) % 3 > 0)):
        for th in steps:
            want = prb.evaluate(th, "link")[1]
            got = prb.link_side_rows(th)
            assert np.array_equal(got[:, :, L], want[:, :, L])
            assert not np.any(np.delete(got, L, axis=2))
    # the pairs scan's costs (Gram blocks) are the direct cost of each pair
    idx = [(lay.index(f"kinematic_error_cos_{i}"), lay.index(f"kinematic_error_sin_{i}"))
           for i in (1, 2)]
    phases = (0.3, 2.0, 4.1)
    blocks = []
    for i in range(2):
        blocks.append([])
        for ph in phases:
            th = lay.nominal.copy()
            th[list(idx[i])] = 3e-4 * math.cos(ph), 3e-4 * math.sin(ph)
            blocks[i].append(th)
    costs = ident._pair_costs(prob, lay.nominal, blocks)
    for j, k in ((0, 0), (1, 2), (2, 1)):
        th = lay.nominal.copy()
        th[list(idx[0])] = blocks[0][j][list(idx[0])]
        th[list(idx[1])] = blocks[1][k][list(idx[1])]
        assert costs[j, k] == pytest.approx(ident._solved_link_cost(prob, th), rel=1e-9)
    assert len(set(np.round(costs.ravel(), 12))) == costs.size


@pytest.mark.slow
@pytest.mark.parametrize("samples, plant, excitation", [
    (100, 42, None), (1000, 453, None), (1000, 16, "excitation_c37.json"),
    (1000, 51, "excitation_c37.json")])
def test_the_study_plants_the_fit_once_lost_are_identified(samples, plant, excitation):
    """Plants of the study (seed 1; the draw depends on its size: plant 42 of 100, 453 of
    1000) that the fit once lost, not the data: on 42, the
    residual of one leg's link rows was small at the start, and weighting the rows by it left
    the other leg's spring columns under the excitation threshold (every mass about -1 times
    the truth, m_D2 -0.94 kg for 1.47 kg); on 453, joint 1's phase scan, with joint 2's error
    left out, picked 1.3 rad off and the whole link side was refused; on 16 and 51, with an
    excitation of condition 36.8 (excitation_c37.json: the design's from seed 1 on
    2026-12-24), each joint scanned with the other's phase in place still picked one joint's
    2.2-2.7 rad off, and 77 of the 1000 were refused. Weighted by the link torque, both phases
    scanned together, the masses and the kinematic error's phase come back within 3 standard
    errors (the phase's is 0.003-0.007 rad here; on plant 453 it was 0.011 rad off on one host's
    floating point, 1.7 standard errors). The others run on the design of today (excitation
    None)."""
    from fivebar_sim import robustness as rb
    from fivebar_sim.identification import run_excitation
    from fivebar_sim.sensors import Sensors
    from fivebar_sim.simulate import GAINS
    p, dr = RobotParams(), DriveParams.catalog()
    if excitation is None:
        ex = designed_excitation()
    else:
        ex = exm.Excitation.read(HERE / excitation)
    names, rows = rb.draw(rb.DEFAULT_SPREAD, dr, samples, 1)
    p_true, d_true = rb.plant_of(p, dr, names, rows[plant])
    rec = run_excitation(p, dr, ex, p_true, d_true, GAINS["pd"], Sensors.bench(100003 + plant))
    fit = ident.identify(p, dr, rec.signals(p, dr))
    want = dict(zip(fit.names, ident.layout(p_true, d_true, True).nominal))
    for n in ident.MASSES:
        assert abs(fit.value(n) - want[n]) <= 3.0 * fit.error(n), n
        assert fit.value(n) == pytest.approx(want[n], rel=0.15), n
    for i in (1, 2):
        a, b = (fit.value(f"kinematic_error_{x}_{i}") for x in ("cos", "sin"))
        sa, sb = (fit.error(f"kinematic_error_{x}_{i}") for x in ("cos", "sin"))
        wa, wb = want[f"kinematic_error_cos_{i}"], want[f"kinematic_error_sin_{i}"]
        miss = abs(math.remainder(math.atan2(b, a) - math.atan2(wb, wa), 2 * math.pi))
        # the phase's standard error, from those of its cos and sin coefficients
        assert miss <= 3.0 * math.hypot(a * sb, b * sa) / (a * a + b * b) and miss < 0.03
