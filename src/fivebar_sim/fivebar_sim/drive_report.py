"""What joint_sim_node says about the drives, as message content: the joint states and linkage
markers of a state, the diagnostics' level, message and values, the closing line of a run, and
what the first period still waits for. Plain functions of the drives' status record (the host's
status()) and the plant's outputs; the node publishes them."""
from __future__ import annotations

import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from visualization_msgs.msg import Marker

from fivebar_common import cdr
from fivebar_common.ros_interface import FRAME, JOINTS
from fivebar_dynamics.kinematics import joint_positions, mode_of

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
NEAR_TYPE2 = 0.05          # |kappa_2| below which the joints' markers turn red


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def joint_states(t_ns, q, w, o, applied) -> bytes:
    """sensor_msgs/JointState (CDR) of t: the encoders' readings q, w (motor 1, 2, link 1, 2),
    the passive joints psi - q from the outputs o, efforts: the applied motor torques and the
    spring torques (N m)."""
    return cdr.encode_joint_state(
        t_ns, JOINTS,
        (q[0], q[1], q[2], q[3], _wrap(o["psi1"] - o["q1"]), _wrap(o["psi2"] - o["q2"])),
        (w[0], w[1], w[2], w[3], o["psid1"] - o["qd1"], o["psid2"] - o["qd2"]),
        (applied[0], applied[1], o["spring1"], o["spring2"], 0.0, 0.0))


def linkage_markers(p, x, y, kappa2, t_ns) -> bytes:
    """The linkage as a visualization_msgs/MarkerArray (CDR): the bars A-B-C-D-E (line strip),
    the joints (spheres, red near a type 2 singularity) and the base A-E."""
    pts = np.zeros((5, 3))
    pts[:, :2] = joint_positions(p, float(x), float(y))
    near = abs(kappa2) < NEAR_TYPE2
    common = dict(stamp_ns=t_ns, frame_id=FRAME, ns="fivebar", action=Marker.ADD,
                  pose=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0))
    return cdr.encode_marker_array([
        dict(common, id=0, type=Marker.LINE_STRIP, scale=(0.012, 0.0, 0.0),
             color=(0.2, 0.4, 0.9, 1.0), points=pts),
        dict(common, id=1, type=Marker.SPHERE_LIST, scale=(0.025, 0.025, 0.025),
             color=(1.0, 0.3 if near else 0.8, 0.1, 1.0), points=pts),
        dict(common, id=2, type=Marker.LINE_LIST, scale=(0.006, 0.0, 0.0),
             color=(0.4, 0.4, 0.4, 1.0), points=pts[[0, 4]])])


def status(dr, stopped, lifecycle, mode, t_s, foreign) -> tuple:
    """(level, message) of the drives from their status record dr."""
    if stopped:
        return ERROR, stopped
    if dr["state"] == "fault":
        return ERROR, f"fault: {dr['fault']}; torque off, brakes on"
    if dr["state"] == "inactive":
        return WARN, f"inactive ({lifecycle}): torque off, brakes on, t = {t_s:.3f} s"
    if dr["stalled"]:
        return ERROR, dr["stalled"]
    msg = f"{mode}, t = {t_s:.3f} s"
    if foreign:
        return WARN, msg + f", {foreign}"
    if dr["conflicts"]:
        return WARN, msg + (f", {dr['conflicts']} conflicting command(s): two commands for the "
                            f"same period (a second source?)")
    if dr["underruns"]:
        return WARN, msg + f", {dr['underruns']} command underrun(s)"
    if dr["saturated"]:
        return WARN, msg + f", torque saturated in {dr['saturated']} periods"
    return OK, msg


def values(dr, mode, rate, t_s, real_time_factor, stopped, y, o, rejected, lifecycle, resets,
           swept) -> dict:
    """The diagnostics' key-value pairs (strings) of the drives' status record dr."""
    out = {
        "mode": mode, "rate": f"{rate:g}", "sim_time": f"{t_s:.6f}",
        "real_time_factor": f"{real_time_factor:.5f}",
        "state": "stopped" if stopped else dr["state"], "kappa2": f"{o['kappa2']:.6g}",
        "c_x": f"{y[0]:.9f}", "c_y": f"{y[1]:.9f}", "assembly_mode": mode_of(o["kappa2"]),
        "kappa1_min": f"{min(abs(o['kappa11']), abs(o['kappa12'])):.6g}",
        "saturated_periods": str(dr["saturated"]), "underruns": str(dr["underruns"]),
        "late_commands": str(dr["late"]), "duplicate_commands": str(dr["duplicates"]),
        "faults": str(dr["faults"]), "buffered_periods": str(dr["buffered"]),
        "rejected": str(rejected), "conflicting_commands": str(dr["conflicts"]),
        "lifecycle": lifecycle, "resets": str(resets), "swept_messages": str(swept)}
    if dr["fault_time"] is not None:
        out["fault_time"] = f"{dr['fault_time']:.6f}"
    if dr["lateness"] is not None and dr["lateness"].count:
        out.update({f"period_lateness_{k}": f"{v:.6g}"
                    for k, v in dr["lateness"].summary().items()})
    return out


def configured_line(c, mode, rate, linear, pid) -> str:
    """The log line of a configure: mode, rate, integration, gains, drives, start."""
    limit = c["torque_limit"]
    return (f"harmonic drives: {mode} at {rate:g} Hz, {c['substeps']} RK4 substeps, "
            f"{c['hold']}, servo kp {list(c['kp'])} kd {list(c['kd'])} kp_link "
            f"{list(c['kp_link'])} kd_link {list(c['kd_link'])} ({c['servo_update']}), "
            f"drives {'linear springs' if linear else 'with effects'}, "
            f"torque limit {limit if limit > 0 else 'none'}, "
            f"C0 = ({c['initial_position'][0]}, {c['initial_position'][1]}) m"
            + (f", servo loop in process {pid}" if pid else ""))


def reset_refusal(lifecycle, stopped, state, fqn) -> str | None:
    """Why ~/reset cannot clear a fault now (None: it can): the drives must be active, the plant
    able to go on, and a fault latched."""
    if lifecycle != "active":
        return (f"the drives are {lifecycle}: nothing to reset (activate them: ros2 lifecycle "
                f"set {fqn} activate)")
    if stopped:
        return f"{stopped}: the plant cannot go on; cleanup and configure start it again"
    if state != "fault":
        return f"no fault to clear: the drives are {state}"
    return None


def run_line(k, host) -> str | None:
    """The closing log line of a run: periods, wall time, real-time factor, underruns and the
    periods' lateness (None before the first period)."""
    if host.wall_first is None or host.wall_last is None:
        return None
    dr = host.status()
    lat = dr["lateness"].summary() if dr["lateness"] and dr["lateness"].count else None
    extra = (f"; period lateness p50 {lat['p50_us']:.0f} us, p99 {lat['p99_us']:.0f} us, max "
             f"{lat['max_us']:.0f} us, {lat['overruns']} overrun(s)" if lat else "")
    return (f"{k} periods in {host.wall_last - host.wall_first:.3f} s of wall time "
            f"({host.real_time_factor():.4f}x real time), {dr['underruns']} underrun(s){extra}")


class StartGate:
    """The first period waits for activation, for `need` observers of the states, then for
    `settle` s of wall time (the tick repeated meanwhile, so the command streams, re-sent, reach
    observers whose readers the publishers have only just matched)."""

    def __init__(self, need: int, settle: float):
        self.need, self.settle = need, settle
        self.matched = None         # monotonic time the observers were first all matched
        self.open = False

    def update(self, active: bool, observers: int) -> tuple:
        """(open, matched now, opened now) after checking the conditions once more."""
        if self.open:
            return True, False, False
        if not active:
            return False, False, False
        matched_now = self.matched is None and observers >= self.need
        if matched_now:
            self.matched = time.monotonic()
        if self.matched is not None and (not self.need or time.monotonic() - self.matched
                                         >= self.settle):
            self.open = True
            return True, matched_now, True
        return False, matched_now, False

    def waiting_for(self, lifecycle: str, observers: int, buffered: int, start_need: int) -> str:
        """What the first period still waits for (so that a run that never starts says why)."""
        if lifecycle != "active":
            return f"activation (the drives are {lifecycle})"
        if self.matched is None:
            return f"observers: {observers} of {self.need} matched on fivebar/end_effector"
        if not self.open:
            return "the start_settle after the observers matched"
        return f"commands: {buffered} of {start_need} period(s) buffered"
