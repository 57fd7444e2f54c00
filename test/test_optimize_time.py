"""The shortest law under a torque limit (fivebar_planner.optimize.minimize_time): the limit
held on a fine grid, every condition kept, and the plan through the node suite. Apart from
test_optimize so that two workers can run the two optimisations at once (this one in the first
phase of scripts/test.sh, test_optimize's in the idle lane, which already ends within seconds of
the realtime lane beside it)."""
import json

import numpy as np
import pytest

from fivebar_planner import optimize as op
from fivebar_planner.plan import case_spec
from test_optimize import P, _fine_peak


@pytest.mark.ros
@pytest.mark.slow
def test_minimize_time_under_a_torque_limit(tmp_path):
    """The shortest T under 5 N m: 10 % shorter than the time-scaled paper's law, the limit
    held on a 20 kHz grid, every condition kept; through the suite (lockstep) it crosses as
    planned and tracks within 10 um."""
    import yaml
    from rosutil import fivebar
    T, opt, (Tb, _, peak_b) = op.minimize_time(case_spec("D"), P, 5.0, extra=2, rel=1e-2)
    assert peak_b <= 5.0 and T <= 0.9 * Tb
    assert opt.plan.T == T and opt.checked_peak <= 5.0
    assert _fine_peak(opt.plan) <= 5.0
    assert opt.plan.crossings[0].condition_met
    assert np.max(np.abs(opt.plan.law.relative_residuals)) <= 1e-9
    sp = opt.spec
    f = tmp_path / "fast.yaml"
    f.write_text(yaml.safe_dump({
        "start": list(sp.start), "goal": list(sp.goal), "duration": float(sp.duration),
        "model": sp.model, "crossing_times": list(sp.crossing_times),
        "crossing_speeds": list(sp.crossing_speeds),
        "crossing_derivatives": [list(e) for e in sp.crossing_derivatives]}))
    r = fivebar("run", "--plan-file", str(f), "--json")
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads(r.stdout)
    assert s["duration"] == pytest.approx(T, abs=1e-12) and s["crossing_condition_met"]
    assert (s["assembly_before"], s["assembly_after"]) == ("left", "right")
    assert s["ee_error_max"] <= 10e-6 and s["reached_goal"]
    assert max(s["peak_command"]) <= 5.0 + 1e-6
