"""What joint_sim_node says about its drives (fivebar_sim.drive_report), offline: the
diagnostics' level follows the most serious condition, ~/reset refuses with the reason, the first
period waits for activation, the observers and the settle time, in that order."""
import time

from fivebar_sim import drive_report as report
from fivebar_sim.drive import LatenessStats

RUNNING = {"state": "running", "fault": None, "fault_time": None, "stalled": None,
           "conflicts": 0, "underruns": 0, "saturated": 0, "late": 0, "duplicates": 0,
           "faults": 0, "buffered": 10, "lateness": None}


def test_the_level_is_the_most_serious_condition():
    assert report.status(RUNNING, None, "active", "lockstep", 1.5, "") == (
        report.OK, "lockstep, t = 1.500 s")
    under = dict(RUNNING, underruns=3, saturated=5)
    assert report.status(under, None, "active", "realtime", 2.0, "")[0] == report.WARN
    assert "3 command underrun(s)" in report.status(under, None, "active", "realtime", 2, "")[1]
    fault = dict(under, state="fault", fault="command underrun")
    assert report.status(fault, None, "active", "realtime", 2.0, "") == (
        report.ERROR, "fault: command underrun; torque off, brakes on")
    assert report.status(fault, "plant stopped: out of reach", "active", "realtime", 2.0,
                         "") == (report.ERROR, "plant stopped: out of reach")
    assert report.status(dict(RUNNING, state="inactive"), None, "inactive", "lockstep", 0.25,
                         "")[0] == report.WARN


def test_the_values_carry_the_counts_and_the_lateness():
    lat = LatenessStats()
    for ns in (1000, 2000, 30000):
        lat.add(ns, 1_000_000)
    o = {"kappa2": -0.2, "kappa11": 0.3, "kappa12": -0.1}
    v = report.values(dict(RUNNING, underruns=2, lateness=lat), "realtime", 1000.0, 1.25, 0.9999,
                      None, [0.1, 0.2], o, 4, "active", 1, 0)
    assert v["underruns"] == "2" and v["rejected"] == "4" and v["resets"] == "1"
    assert v["assembly_mode"] == "right" and v["kappa1_min"] == "0.1"
    assert float(v["period_lateness_max_us"]) == 30.0 and "fault_time" not in v
    v = report.values(dict(RUNNING, state="fault", fault="command underrun", fault_time=2.345),
                      "lockstep", 1000.0, 2.5, 1.0, None, [0.1, 0.2], o, 0, "active", 0, 0)
    assert v["fault_time"] == "2.345000" and v["state"] == "fault"


def test_a_reset_is_refused_with_the_reason():
    assert "activate" in report.reset_refusal("inactive", None, "inactive", "/joint_sim_node")
    assert "cannot go on" in report.reset_refusal("active", "plant stopped", "fault", "/j")
    assert report.reset_refusal("active", None, "running", "/j") == (
        "no fault to clear: the drives are running")
    assert report.reset_refusal("active", None, "fault", "/j") is None


def test_the_first_period_waits_for_activation_observers_and_the_settle():
    gate = report.StartGate(need=1, settle=0.05)
    assert gate.update(False, 5) == (False, False, False)
    assert gate.waiting_for("inactive", 5, 0, 10).startswith("activation")
    assert gate.update(True, 0) == (False, False, False)
    assert gate.waiting_for("active", 0, 0, 10) == (
        "observers: 0 of 1 matched on fivebar/end_effector")
    assert gate.update(True, 1) == (False, True, False)
    time.sleep(0.06)
    assert gate.update(True, 1) == (True, False, True)
    assert gate.update(True, 0) == (True, False, False)
    assert gate.waiting_for("active", 1, 3, 10) == "commands: 3 of 10 period(s) buffered"
    assert report.StartGate(need=0, settle=1.0).update(True, 0) == (True, True, True)
