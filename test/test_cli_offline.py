"""The fivebar command line, offline subcommands, through cli.main as a user gives them (the
installed command itself: test_cli_input's smoke tests)."""
import json

import numpy as np
import pytest

from fivebar_planner.plan import PAPER_COEFFICIENTS

from rosutil import fivebar_in_process


def fivebar(*args, check=True):
    r = fivebar_in_process(*args)
    if check:
        assert r.returncode == 0, r.stderr
    return r


def test_plan_json_case_D():
    out = json.loads(fivebar("plan", "--case", "D", "--json").stdout)
    assert out["degree"] == 12 and len(out["coefficients"]) == 13
    assert out["max_residual"] <= 1e-12
    assert out["paper_coefficients"] == PAPER_COEFFICIENTS["D"]
    cr = out["crossings"][0]
    assert cr["t_s"] == 1.0 and cr["condition_met"] and abs(cr["residual_rel"]) < 1e-12
    # the printed coefficients agree with the paper's to its rounding, up to its rounded C_s
    assert np.allclose(out["coefficients"][5:], PAPER_COEFFICIENTS["D"][5:], atol=0.15)


def test_plan_text_shows_paper_beside_ours():
    out = fivebar("plan", "--case", "B").stdout
    assert "degree 8" in out and "-0.25851" in out and "condition met" in out


def test_feedforward_json_shape_and_values():
    out = json.loads(fivebar("feedforward", "--case", "D", "--t", "0.5", "1.0", "1.5",
                             "--json").stdout)
    assert out["t"] == [0.5, 1.0, 1.5]
    for key in ("q", "qa", "tau"):
        assert np.array(out[key]).shape == (3, 2)
    q, qa = np.array(out["q"]), np.array(out["qa"])
    assert np.all(np.abs(qa + 50 * q) < 0.2)   # q_a ~ -n q_d plus the spring deflection


def test_feedforward_csv_and_plot(tmp_path):
    csv, png = tmp_path / "ff.csv", tmp_path / "ff.png"
    fivebar("feedforward", "--case", "C", "--rate", "200", "--csv", str(csv), "--plot", str(png))
    rows = csv.read_text().splitlines()
    assert rows[0].startswith("t,q1,q2,qa1,qa2,tau1,tau2") and len(rows) == 402
    assert png.stat().st_size > 10_000


def test_custom_plan_from_yaml(tmp_path):
    f = tmp_path / "plan.yaml"
    f.write_text("start: [0.08, 0.36]\ngoal: [-0.07, 0.16]\nduration: 1.7\nmodel: rigid\n"
                 "crossing_times: [0.8]\ncrossing_speeds: [1.3]\n")
    out = json.loads(fivebar("plan", "--plan-file", str(f), "--json").stdout)
    assert out["case"] == "custom" and out["degree"] == 8 and out["crossings"][0]["condition_met"]


@pytest.mark.parametrize("args,needle", [
    (("plan", "--case", "E"), "valid cases"),
    (("plan", "--start", "0", "0.6", "--goal", "0", "0.2"), "out of reach"),
    (("feedforward", "--case", "D", "--t", "3.0"), "outside the plan"),
    (("plan", "--duration", "-1"), "duration"),
    (("plan", "--robot", "/nonexistent.yaml"), "cannot read"),
    (("feedforward", "--rate", "0"), "--rate"),
])
def test_bad_input_exits_nonzero_without_traceback(args, needle):
    r = fivebar(*args, check=False)
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr


def test_bad_robot_file_names_the_parameter(tmp_path):
    f = tmp_path / "robot.yaml"
    f.write_text("/**:\n  ros__parameters:\n    robot:\n      k: -3.0\n")
    r = fivebar("plan", "--robot", str(f), check=False)
    assert r.returncode == 2 and "'k'" in r.stderr and "Traceback" not in r.stderr


def test_fivebar_drive_shows_the_description_it_is_given(tmp_path, capsys):
    """`fivebar drive --robot F --csv C --json`: a linear spring is T = k e with K = k; the
    catalog curve's top segment has the robot's k times the joint's scale; at 5 rad/s the
    friction is Coulomb plus viscous (the Stribeck peak gone: exp(-100))."""
    import json
    import numpy as np
    from fivebar_bringup import cli
    f = tmp_path / "d.yaml"
    f.write_text("/**:\n  ros__parameters:\n    robot.k: 400.0\n    drive.stiffness_curve: "
                 "catalog\n    drive.stiffness_scale: [1.0, 1.2]\n    drive.coulomb: [0.05, "
                 "0.04]\n    drive.stribeck: [0.08, 0.0]\n    drive.viscous: [0.002, 0.003]\n")
    csv = tmp_path / "c.csv"
    assert cli.main(["drive", "--robot", str(f), "--csv", str(csv), "--torque-max", "20",
                     "--json", "--plot", str(tmp_path / "d.png")]) == 0
    rep = json.loads(capsys.readouterr().out)
    data = np.genfromtxt(csv, delimiter=",", names=True)
    assert data["K1"].max() == pytest.approx(400.0, rel=1e-12)
    assert data["K2"].max() == pytest.approx(480.0, rel=1e-12)
    top = rep["joints"][1]["at_torque"]["20"]
    assert top["stiffness"] == pytest.approx(480.0, rel=1e-12)
    assert data["tau_f1"][-1] == pytest.approx(0.05 + 5 * 0.002, rel=1e-9)
    assert data["tau_f2"][0] == pytest.approx(-(0.04 + 5 * 0.003), rel=1e-9)
    assert (tmp_path / "d.png").stat().st_size > 10000
    g = tmp_path / "lin.yaml"
    g.write_text("/**:\n  ros__parameters:\n    robot.k: 300.0\n")
    assert cli.main(["drive", "--robot", str(g), "--csv", str(csv)]) == 0
    lin = np.genfromtxt(csv, delimiter=",", names=True)
    assert np.max(np.abs(lin["T1"] - 300.0 * lin["e"])) < 1e-11 * 10   # 12 digits in the CSV
    assert np.all(lin["K2"] == 300.0)
