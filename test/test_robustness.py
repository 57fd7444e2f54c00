"""The robustness study: its runs are the plant's (offline and through the suite), its engines
agree, and the recommended controller meets the bar on 1000 plants with every drive effect on."""
import json
import os

import numpy as np
import pytest

from rosutil import fivebar

from fivebar_dynamics.harmonic_drive import DriveParams
from fivebar_sim import robustness as rb
from fivebar_sim.simulate import GAINS, SimConfig, simulate

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]
CAT = DriveParams.catalog()
CONTROLLERS = ["ff", "pd", "link"]


@pytest.fixture(scope="module")
def job(paper, plans):
    return rb.prepare(paper, plans["D"], CAT, CONTROLLERS, rb.DEFAULT_SPREAD)


def test_a_study_run_is_the_plants_run(paper, plans, job):
    """One compiled call over the whole plan = Plant.step period by period (simulate), bit for
    bit, for each controller, on a drawn plant."""
    names, rows = rb.draw(rb.DEFAULT_SPREAD, CAT, 3, 5)
    rp, dp = rb.plant_of(paper, CAT, names, rows[2])
    assert rp.m1 != paper.m1 and dp.stiffness_scale != CAT.stiffness_scale
    for c in CONTROLLERS:
        r = rb.run_one(job, rp, dp, GAINS[c])
        s = simulate(paper, plans["D"], SimConfig(gains=GAINS[c], drive=dp, model_drive=CAT),
                     plant=rp)
        assert r["final_C"] == s.y[-1, :2].tolist(), c
        assert r["error_max"] == s.summary["ee_error_max"], c


def test_engines_agree_and_the_study_is_seeded(job):
    """In this process, in local worker processes and on a local Dask cluster (as a Client, and
    by its scheduler's address on the command line): the same numbers; the same seed draws the
    same plants."""
    names, rows = rb.draw(rb.DEFAULT_SPREAD, CAT, 6, 11)
    assert np.array_equal(rows, rb.draw(rb.DEFAULT_SPREAD, CAT, 6, 11)[1])
    serial = rb.run_study(job, rows, workers=1, chunk=2)
    procs = rb.run_study(job, rows, workers=2, chunk=2)
    from dask.distributed import Client, LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        with Client(cluster) as client:
            dask = rb.run_study(job, rows, client=client, chunk=2)
        by_address = fivebar("robustness", "--samples", "4", "--seed", "3", "--dask",
                             cluster.scheduler_address, "--json")
    assert serial == procs == dask
    local = fivebar("robustness", "--samples", "4", "--seed", "3", "--workers", "1", "--json")
    assert by_address.returncode == 0 and local.returncode == 0, by_address.stderr[-2000:]
    a, b = json.loads(by_address.stdout), json.loads(local.stdout)
    assert a["engine"] == "dask" and a["controllers"] == b["controllers"]


def test_link_law_meets_the_bar_on_1000_plants(paper, plans, job):
    """+-10 % masses, inertias and I_a, +-20 % stiffness, catalog curve, lost motion,
    hysteresis, friction and kinematic error all on: the link law crosses as planned and reaches
    the goal within 0.1 mm on 1000 of 1000 plants, max tracking error <= 0.3 mm, median <= 0.1
    mm; the paper's feedforward on the first 200 of the same plants does not."""
    names, rows = rb.draw(rb.DEFAULT_SPREAD, CAT, 1000, 1)
    link = rb.prepare(paper, plans["D"], CAT, ["link"], rb.DEFAULT_SPREAD)
    s = rb.summary(rb.run_study(link, rows, workers=2), ["link"])["link"]
    assert s["samples"] == 1000 and s["stopped"] == 0
    assert s["crossed_as_planned"] == 1.0 and s["reached_goal"] == 1.0
    assert s["error_max_max"] <= 0.3e-3 and s["error_max_p50"] <= 0.1e-3
    ff = rb.prepare(paper, plans["D"], CAT, ["ff"], rb.DEFAULT_SPREAD)
    f = rb.summary(rb.run_study(ff, rows[:200], workers=2), ["ff"])["ff"]
    assert f["reached_goal"] < 0.1 and f["error_max_p50"] > 10 * s["error_max_max"]


def test_cli_study_json_plots_and_worst_sample(tmp_path):
    out = tmp_path / "plots"
    worst = tmp_path / "worst.yaml"
    r = fivebar("robustness", "--samples", "6", "--workers", "1", "--chunk", "3", "--json",
                "--plot", str(out), "--export-worst", str(worst))
    assert r.returncode == 0, r.stderr[-2000:]
    doc = json.loads(r.stdout)
    assert set(doc["controllers"]) == set(CONTROLLERS)
    for c in CONTROLLERS:
        s = doc["controllers"][c]
        # a fraction of the 6 plants; pd and link cross as planned on all of 1000 (README)
        assert s["samples"] == 6 and round(6 * s["crossed_as_planned"], 9) % 1 == 0
        if c in ("pd", "link"):
            assert s["crossed_as_planned"] == 1.0
        assert s["error_max_p50"] <= s["error_max_p95"] <= s["error_max_max"]
        assert {x["parameter"] for x in doc["sensitivity"][c]} >= {"m1", "I_a", "stiffness_1"}
    for name in ("error_distribution.png", "sensitivity.png"):
        assert os.path.getsize(out / name) > 10_000
    assert doc["worst"]["controller"] == "link" and "/**/joint_sim_node:" in worst.read_text()
    assert "6/6 samples" in r.stderr
    bad = fivebar("robustness", "--samples", "2", "--spread", "mass=1.5")
    assert bad.returncode == 2 and "spread mass = 1.5 is invalid" in bad.stderr


def test_a_study_that_identifies_each_plant_crosses_with_what_it_identified(paper, plans):
    """`fivebar robustness --identify` on 4 plants: each identified from its excitation (a
    design of condition 36.8, in a file: --excitation) read through the bench's encoders; the plan
    solved with the identified masses meets the true plant's crossing condition better than the
    nominal plan does (the true plant's relative t_s . W_p, computed here independently, on the
    nominal plan), and the feedforward alone then crosses as planned on every plant. The
    identification's figures come with it, and the excitation's assessment."""
    from fivebar_dynamics.trajectory import condition_residual
    from fivebar_planner import excitation as exm
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "excitation_c37.json")
    r = fivebar("robustness", "--identify", "--excitation", path, "--samples", "4",
                "--workers", "2", "--chunk", "2", "--json")
    assert r.returncode == 0, r.stderr[-2000:]
    doc = json.loads(r.stdout)
    ex = exm.Excitation.read(path)
    assert doc["excitation"] == {"source": path, **exm.assess(paper, CAT, ex)}
    ident = doc["identification"]
    assert ident["samples"] == 4 and ident["identified"] == 4
    names, rows = rb.draw(rb.DEFAULT_SPREAD, CAT, 4, 1)
    plan = plans["D"]
    nominal = [abs(condition_residual(rb.plant_of(paper, CAT, names, row)[0], plan,
                                      plan.crossings[0].t_s)[1]) for row in rows]
    assert ident["condition_p50"] < np.median(nominal)
    assert doc["controllers"]["ff"]["crossed_as_planned"] == 1.0
    # the identified kinematic error fed forward, and the hysteresis followed: the motor PD
    # alone reaches every goal within the 0.3 mm (the nominal model's pd reaches a
    # third of them, 0.9 mm p50: docs/robustness.md)
    pd = doc["controllers"]["pd"]
    assert pd["reached_goal"] == 1.0 and pd["error_max_max"] < 0.3e-3
    assert ident["feedforward_error_invertible_within_2_percent"] == 1.0
    masses = {x["name"]: x for x in ident["parameters"] if x["name"].startswith("m_")}
    # measured over 40 plants (docs/identification.md): p95 6-8 %, m_C3 16 %
    assert len(masses) == 5 and all(x["relative_error_p95"] < 0.2 for x in masses.values())
    assert all(x["within_3_se"] >= 0.75 for x in masses.values())


@pytest.mark.ros
def test_suite_run_of_an_extreme_sample_equals_the_offline_plant(tmp_path, paper, plans):
    """The study's worst plant for the link law, through the node suite (fivebar run with its
    parameter file: drive effects, plant and gains in joint_sim_node, link references in the
    commands): the end effector agrees with the offline run to 1e-9 m."""
    worst = tmp_path / "worst.yaml"
    r = fivebar("robustness", "--samples", "40", "--controller", "link", "--json",
                "--export-worst", str(worst))
    assert r.returncode == 0, r.stderr[-2000:]
    w = json.loads(r.stdout)["worst"]
    run = fivebar("run", "--case", "D", "--params-file", str(worst), "--json")
    assert run.returncode == 0, run.stderr[-3000:]
    s = json.loads(run.stdout)
    assert np.hypot(*(np.array(s["final_C"]) - w["final_C"])) <= 1e-9
    assert abs(s["ee_error_max"] - w["error_max"]) <= 1e-9
    assert s["reached_goal"] and s["assembly_after"] == "right"


def test_a_law_planned_for_the_identified_model_lowers_its_peak_and_keeps_the_crossing(paper):
    """`--optimize-law`: IdentifyJob.law_for = optimize.planned_law, the law of each plant
    optimised for its identified model, drive and all (here 20 evaluations, from the case D law
    solved with the nominal model). On a study plant, against the same study with the case D
    law solved again: the motor PD's peak torque comes down by more than 5 % (measured: 10.17 ->
    8.23 N m), it still crosses as planned and reaches the goal within 0.3 mm, and the
    identified feedforward stays within 2 % of the true plant's on that same law."""
    import functools

    from fivebar_planner import excitation as exm
    from fivebar_planner.optimize import planned_law
    from fivebar_planner.plan import build_plan, case_spec
    here = os.path.dirname(os.path.abspath(__file__))
    ex = exm.Excitation.read(os.path.join(here, "excitation_c37.json"))
    names, rows = rb.draw(rb.DEFAULT_SPREAD, CAT, 2, 1)
    out = {}
    for key, law_for in (("resolved", None),
                         ("planned", functools.partial(planned_law, evaluations=20, start=paper))):
        job = rb.IdentifyJob(p=paper, drive=CAT, controllers=["pd"], spread=rb.DEFAULT_SPREAD,
                             excitation=ex, spec=case_spec("D"), plan_for=build_plan,
                             gains={"pd": GAINS["pd"]}, law_for=law_for)
        out[key] = rb.run_identified(job, 1, rows[1])
    before, after = out["resolved"]["pd"], out["planned"]["pd"]
    assert after["peak_torque"] < 0.95 * before["peak_torque"]
    assert after["crossed"] and after["reached"] and after["error_max"] < 0.3e-3
    assert out["planned"]["identification"]["feedforward_error"] < 0.02
