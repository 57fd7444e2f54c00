"""`fivebar simulate` as a user runs it."""
import json

import numpy as np

from rosutil import fivebar_in_process


def fivebar(*args):
    return fivebar_in_process(*args)


def test_simulate_case_D_json_and_files(tmp_path):
    png, csv = tmp_path / "sim.png", tmp_path / "sim.csv"
    r = fivebar("simulate", "--case", "D", "--hold", "foh", "--json", "--plot", str(png), "--csv",
                str(csv))
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert (s["ee_error_max"] < 1e-6 and s["assembly_before"] == "left" and s["assembly_after"]
            == "right")
    assert s["energy_balance_rel"] < 1e-8 and png.stat().st_size > 20_000
    data = np.genfromtxt(csv, delimiter=",", names=True)
    assert len(data) == 2001 and abs(data["x"][-1] + 0.1) < 1e-6


def test_simulate_torque_csv_drives_the_plant(tmp_path):
    """`fivebar feedforward`'s output drives the plant like --control feedforward."""
    ff = tmp_path / "ff.csv"
    assert fivebar("feedforward", "--case", "D", "--rate", "4000", "--csv",
                   str(ff)).returncode == 0
    r = fivebar("simulate", "--case", "D", "--torque-csv", str(ff), "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["duration"] == 2.0 and s["ee_error_max"] < 1e-5 and s["assembly_after"] == "right"
    r = fivebar("simulate", "--case", "D", "--control", "none", "--json")
    assert r.returncode == 3
    s = json.loads(r.stdout)
    assert s["ee_error_max"] > 0.1 and s["final_C"] == [0.1, 0.345]


def test_simulate_case_C_limited_text_report():
    r = fivebar("simulate", "--case", "C", "--torque-limit", "50")
    assert r.returncode == 3, r.stderr                     # 3: the goal was not reached
    assert "goal NOT reached" in r.stdout and "saturated in" in r.stdout


def test_simulate_bad_input(tmp_path):
    r = fivebar("simulate", "--case", "D", "--substeps", "0")
    assert r.returncode == 2 and "substeps" in r.stderr and "Traceback" not in r.stderr
    bad = tmp_path / "bad.csv"
    bad.write_text("t,tau1\n0,1\n1,2\n")
    r = fivebar("simulate", "--torque-csv", str(bad))
    assert r.returncode == 2 and "columns t, tau1, tau2" in r.stderr


def test_simulate_plant_apart_from_the_model(tmp_path):
    """--plant-robot: the issue's plant (m2 = m3 = 1.48 kg, k = 225, I_a = 0.070) under the
    paper's model: feedforward alone misses the goal by 11 mm (exit 3), the link law reaches it;
    with --drive-effects on the report carries the drives and the controller's gains."""
    plant = tmp_path / "plant.yaml"
    plant.write_text("joint_sim_node:\n  ros__parameters:\n    robot:\n      m2: 1.48\n"
                     "      m3: 1.48\n      k: 225.0\n      I_a: 0.070\n")
    r = fivebar("simulate", "--case", "D", "--plant-robot", str(plant), "--json")
    assert r.returncode == 3, r.stderr
    s = json.loads(r.stdout)
    assert abs(s["goal_distance"] - 11.0e-3) < 0.1e-3 and not s["plant_is_model"]
    r = fivebar("simulate", "--case", "D", "--plant-robot", str(plant), "--drive-effects", "on",
                "--controller", "link", "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["reached_goal"] and s["ee_error_max"] < 0.3e-3
    assert s["drive"]["stiffness_curve"] == "catalog" and s["gains"]["kp_link"][0] > 0
    assert s["energy_balance_rel"] < 1e-6
    bad = fivebar("simulate", "--case", "D", "--controller", "ff", "--kp", "1", "1")
    assert bad.returncode == 2 and "--controller pd or link" in bad.stderr
