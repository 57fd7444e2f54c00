"""Law optimisation (fivebar_planner.optimize) against the model: every condition of the
optimised laws, the time-scaled baseline against its closed form, the optimum against a coarse
grid, and an optimised plan through the node suite (the shortest law under a torque limit:
test_optimize_time)."""
import json

import numpy as np
import pytest

from fivebar_dynamics.feedforward import torque_along
from fivebar_dynamics.params import RobotParams
from fivebar_dynamics.trajectory import condition_residual
from fivebar_planner import optimize as op
from fivebar_planner.plan import build_plan, case_spec

pytestmark = [pytest.mark.slow]      # one optimisation of 20-35 s for the module

P = RobotParams()
PAPER_PEAK = 7.445  # N m: case D, the paper's law (tested in test_planner)


@pytest.fixture(scope="module")
def optimum_file(tmp_path_factory):
    """`fivebar plan --case D --minimize peak-torque --write-plan F --json` (in-process): the
    report and the plan file; the one optimisation of this module."""
    from fivebar_bringup.cli import main
    f = tmp_path_factory.mktemp("opt") / "opt.yaml"
    import contextlib
    import io
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["plan", "--case", "D", "--minimize", "peak-torque", "--write-plan", str(f),
                     "--json"]) == 0
    return json.loads(out.getvalue()), f


@pytest.fixture(scope="module")
def peak_optimum(optimum_file):
    """The optimum as the plan file gives it back: the law solved again from the written
    conditions, its search-grid and checked peaks."""
    from types import SimpleNamespace

    import yaml
    rep, f = optimum_file
    doc = yaml.safe_load(f.read_text())
    spec = case_spec("D", **{k: (tuple(tuple(e) for e in v) if k == "crossing_derivatives"
                                 else tuple(v) if isinstance(v, list) else v)
                             for k, v in doc.items() if v is not None})
    plan = build_plan(spec, P)
    return SimpleNamespace(plan=plan, peak=op.peak_torque(plan, P),
                           checked_peak=rep["peak_torque"], report=rep)


def _fine_peak(plan, rate=20000.0):
    t = np.linspace(0.0, plan.T, int(plan.T * rate) + 1)
    return float(np.max(np.abs(torque_along(P, plan, t))))


def test_optimised_law_keeps_every_condition(peak_optimum):
    plan = peak_optimum.plan
    law, T = plan.law, plan.T
    assert law.degree == 14
    for k in range(5):
        assert abs(law.derivative(0.0, k)) <= 1e-9
        assert abs(law.derivative(T, k) - (1.0 if k == 0 else 0.0)) <= 1e-9
    (c,) = plan.crossings
    assert abs(law.derivative(c.t_s, 0) - c.s_star) <= 1e-12
    assert abs(law.derivative(c.t_s, 1) - c.speed) <= 1e-9 * abs(c.speed)
    # the crossing condition, evaluated again from the model: t_s . W_p = 0
    _, rel, _ = condition_residual(P, plan, c.t_s)
    assert abs(rel) <= 1e-9
    assert np.max(np.abs(law.relative_residuals)) <= 1e-9


def test_peak_torque_at_T_2s_is_15_percent_below_the_papers(peak_optimum):
    fine = _fine_peak(peak_optimum.plan)
    assert fine <= peak_optimum.checked_peak + 1e-9
    assert peak_optimum.checked_peak >= fine - 1e-6
    assert peak_optimum.checked_peak <= 0.85 * PAPER_PEAK
    paper = build_plan(case_spec("D"), P)
    assert _fine_peak(paper) == pytest.approx(PAPER_PEAK, abs=1e-3)


def test_optimum_is_no_worse_than_the_coarse_grid(peak_optimum):
    """Every point of the coarse grid over (t_s, s'(t_s)), and the paper's own (t_s = 1 s,
    s' = 1), solved and evaluated on their own: none beats the optimum."""
    base = case_spec("D")
    specs = list(op.grid_specs(base, P))
    assert len(specs) == 25
    ts = sorted({s.crossing_times[0] for s in specs})
    assert ts[0] == pytest.approx(2.0 * (0.500255156 - 0.1), abs=1e-6) and len(ts) == 5
    peaks = [_fine_peak(build_plan(s, P), rate=2000.0) for s in specs]
    peaks.append(_fine_peak(build_plan(base, P), rate=2000.0))
    assert peak_optimum.peak <= min(peaks) + 1e-12


def test_time_scaled_baseline_is_the_papers_law_scaled():
    """s_T(t) = s_2(2 t / T): the minimum-degree law with t_s = T / 2 and s'(t_s) = 2 / T is
    the paper's law (T = 2 s) time-scaled, and its crossing condition still holds; the
    baseline is the shortest such T within the torque limit."""
    s2 = build_plan(case_spec("D"), P).law
    for T in (1.5, 2.5, 3.7):
        pl = op.time_scaled(case_spec("D"), P, T)
        assert pl.crossings[0].t_s == pytest.approx(T / 2.0, abs=1e-12)
        t = np.linspace(0.0, T, 777)
        assert np.max(np.abs(pl.law(t) - s2(t * 2.0 / T))) <= 1e-12
        for k in (1, 2, 3, 4):
            assert np.max(np.abs(pl.law.derivative(t, k)
                                 - s2.derivative(t * 2.0 / T, k) * (2.0 / T) ** k)) <= 1e-9
        assert pl.crossings[0].condition_met
    T, plan, peak = op.baseline_time(case_spec("D"), P, 5.0)
    assert peak <= 5.0
    shorter = op.time_scaled(case_spec("D"), P, T * (1 - 1e-3))
    assert _fine_peak(shorter) > 5.0


@pytest.mark.ros
@pytest.mark.compute
def test_optimised_plan_file_runs_through_the_suite(optimum_file):
    """`fivebar plan --minimize peak-torque --write-plan` then `fivebar run --plan-file`: the
    suite follows the optimised law (lockstep), crosses as planned, tracks within 10 um and its
    commands peak at the optimum's torque."""
    from rosutil import fivebar
    rep, f = optimum_file
    assert rep["peak_torque"] <= 0.85 * PAPER_PEAK and rep["degree"] == 14
    r = fivebar("run", "--plan-file", str(f), "--json")
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads(r.stdout)
    assert s["degree"] == 14 and s["crossing_condition_met"] and s["reached_goal"]
    assert (s["assembly_before"], s["assembly_after"]) == ("left", "right")
    assert s["ee_error_max"] <= 10e-6
    assert max(s["peak_command"]) == pytest.approx(rep["peak_torque"], rel=1e-3)
