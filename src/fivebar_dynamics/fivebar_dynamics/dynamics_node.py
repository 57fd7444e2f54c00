"""dynamics_node: turns each setpoint window into the command window of the same periods.

A pure transform: every fivebar/setpoint window (trajectory_msgs/JointTrajectory, one point per
control period, streamed ahead by the planner) gives one fivebar/joint_command window with the
same stamps: per motor the reference q_a, its rate (eq. 24a) and the feedforward torque of the
period. With the plan known (fivebar/plan, latched) the commands come from the exact feedforward
along the plan, evaluated in one batch when the plan arrives: zero-order hold -> the mean torque
over [t_k, t_k + 1/rate] (3-point Gauss-Legendre), first-order hold -> the torque at the
period's end; each setpoint is checked against the plan. Without a plan (require_plan false)
the torque at each setpoint's instant comes from the setpoint's own jet of C. Feedback is the
drive's (joint_sim_node kp, kd), not this node's: it acts without transport latency.
"""
from __future__ import annotations

import math
import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from fivebar_common.cdr import CdrError, decode_clock, encode_diagnostics, encode_window
from fivebar_common.clock_guard import ClockGuard
from fivebar_common.ros_interface import (COMMAND_JOINTS, FORWARD_TOPICS, FRAME,
                                          SETPOINT_CHANNELS, MessageError, sec_to_ns,
                                          setpoint_jet, window_points)
from fivebar_common.ros_node import (QOS_CLOCK, QOS_LATCHED_READER, QOS_STREAM, Params, Rejects,
                                     Sources, guarded, main_for, sweep_of)

from .drive_history import import_solvers
from .feedforward import KAPPA_WINDOW, command_table, feedforward_jets, has_history
from .kinematics import KinematicsError
from .params import ParameterError
from .plan_document import parse_document, trajectory_from_document
from .robot_parameters import declare_drive, declare_robot
from .settings import DYNAMICS

MATCH_TOL = 1e-9
FF_JOINTS = ("motor_1", "motor_2", "joint_a", "joint_e")
MAX_WINDOW = 100_000
MAX_CANDIDATES = 4          # valid plans kept until the setpoints show which one is followed
SERVED_CACHE = 256          # windows whose commands are kept to answer a repeated window at once


class DynamicsNode(Node):
    def __init__(self, **kw):
        super().__init__("dynamics_node", **kw)
        self.rejects = Rejects(self)
        pr = self.params = Params(self, self._apply)
        self.p = declare_robot(pr)
        self.drive_params = declare_drive(pr)
        c = pr.declare_all(DYNAMICS)
        self.rate, self.hold, self.model = c["rate"], c["hold"], c["model"]
        if self.model == "flexible" and self.p.rigid:
            raise ParameterError("parameter 'model' = 'flexible' needs a finite robot.k")
        if self.model == "flexible" and has_history(self.drive_params):
            import_solvers()
        self.require_plan = c["require_plan"]
        self.diag_period_ns = sec_to_ns(c["diagnostics_period"])
        self.publish_ff = c["publish_feedforward"]
        self.lead_max_ns = sec_to_ns(c["setpoint_lead_max"])
        self.clock = ClockGuard(sec_to_ns(c["clock_jump_max"]))
        self.period = 1.0 / self.rate
        self.period_ns = sec_to_ns(self.period)
        self.form = c["command_form"]
        lag = c["forward_latency"] * self.rate
        if abs(lag - round(lag)) > 1e-6:
            raise ParameterError(f"parameter 'forward_latency' = {c['forward_latency']!r} is "
                                 f"invalid: must be a whole number of periods (a multiple of "
                                 f"1/rate = {self.period:g} s), in [0, 1] s")
        self.lag = int(round(lag))
        self.fwd = {}               # forward form: period index -> (q_a1, q_a2, qd_a1, qd_a2, tau)
        self.fwd_low = 0            # periods below are sent or past
        self.fwd_high = -1          # the last period stored
        self.fwd_sent = 0
        self.fwd_missing = 0
        self.traj = None
        self.table = None
        self.plan_id = None
        self.t_start_ns = 0
        self.last_finite = np.zeros(2)
        self.last_ref = np.zeros(8)
        self.peak = np.zeros(2)
        self.commands = 0
        self.nonfinite = 0
        self.served = {"plan": 0, "jet": 0}
        self.plans_refused = 0
        self.candidates = {}
        self.last_served = None
        self.plan_span = None       # first and last instant served from the current plan's table
        self.kappa2 = float("nan")
        self.next_diag = 0
        self._served = {}
        self.pub_cmd = self.create_publisher(JointTrajectory, "fivebar/joint_command", QOS_STREAM)
        self.pub_ff = self.create_publisher(JointTrajectory, "fivebar/feedforward", QOS_STREAM)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", QOS_STREAM)
        self.pub_fwd = ([self.create_publisher(Float64MultiArray, t, QOS_STREAM)
                         for t in FORWARD_TOPICS] if self.form == "forward" else [])
        self.create_subscription(String, "fivebar/plan", guarded(self, self.rejects, self.on_plan),
                                 QOS_LATCHED_READER)
        self.create_subscription(JointTrajectory, "fivebar/setpoint",
                                 guarded(self, self.rejects, self.on_setpoints), QOS_STREAM,
                                 raw=True)
        self.create_subscription(Clock, "/clock", guarded(self, self.rejects, self.on_clock),
                                 QOS_CLOCK, raw=True)
        self.sources = Sources(self)
        for topic in ("fivebar/setpoint", "fivebar/plan", "/clock"):
            self.sources.watch(topic)
        pr.arm()
        self.get_logger().info(f"dynamics: {self.hold} commands at "
                               f"{self.rate:g} Hz, model {self.model}"
                               + (f", forward form on {', '.join(FORWARD_TOPICS)} "
                                  f"({self.lag} period(s) of added latency)"
                                  if self.pub_fwd else ""))

    def _apply(self, name, value):
        if name == "diagnostics_period":
            self.diag_period_ns = sec_to_ns(value)
        elif name == "setpoint_lead_max":
            self.lead_max_ns = sec_to_ns(value)
        elif name == "publish_feedforward":
            self.publish_ff = value

    def _rigid(self, traj=None):
        if self.model == "plan":
            return traj.rigid if traj is not None else self.p.rigid
        return self.model == "rigid"

    def on_plan(self, msg):
        """One plan at a time. A valid plan is taken at once when there is none (or the current one
        is done and it starts after the last command sent); otherwise it is kept as a candidate,
        taken only when the setpoints follow it and not the current plan, and both plans agree at
        every instant served so far (the commands sent are then the candidate's too). A plan that
        arrives while another is served is reported (a second source). The same plan again is
        ignored."""
        try:
            doc = parse_document(msg.data)
            traj, t_start, rate, plan_id = trajectory_from_document(doc, self.p)
        except (ValueError, MessageError) as e:
            self.rejects("plan", str(e))
            return
        if plan_id == self.plan_id:
            return
        if plan_id in self.candidates:
            if not (self.served["plan"] and self._finished()):
                return
            # the current plan is done: judged again as a new plan
            del self.candidates[plan_id]
        if abs(rate - self.rate) > 1e-9 * self.rate:
            self.rejects("plan",
                         f"plan rate {rate:g} Hz differs from this node's rate {self.rate:g} Hz")
            return
        if self.traj is not None and self.served["plan"] and not self._finished():
            self.rejects("second plan",
                         f"plan {plan_id} arrived while plan {self.plan_id} is running "
                         f"(until t = {self.t_start_ns * 1e-9 + self.traj.T:g} s): not taken, "
                         f"unless the setpoints follow it and it agrees with all that was served")
            self.plans_refused += 1
        elif self.last_served is not None and sec_to_ns(t_start) <= self.last_served:
            self.rejects("late plan",
                         f"plan {plan_id} starts at t = {t_start:g} s, not after the "
                         f"commands already sent (to t = {self.last_served * 1e-9:.6f} "
                         f"s): ignored (set the planner's t_start)")
            self.plans_refused += 1
            return
        self.candidates[plan_id] = (traj, t_start)
        while len(self.candidates) > MAX_CANDIDATES:
            self.candidates.pop(next(iter(self.candidates)))
        if self.traj is None or (self.served["plan"] and self._finished()):
            self._take(plan_id)

    def _take(self, plan_id):
        traj, t_start = self.candidates.pop(plan_id)
        try:
            self._take_plan(traj, t_start, plan_id)
        except (KinematicsError, ArithmeticError, ValueError) as e:
            self.rejects("plan", f"plan {plan_id} cannot be followed: {e}")

    def _agrees_so_far(self, plan_id, samples=2000):
        """The candidate's path equals the current plan's over every instant served from the
        current plan's table (sampled), so that the commands already sent are the candidate's too
        (e.g. both hold the same start; what was off the plan came from the setpoints' own
        jets)."""
        if self.plan_span is None:
            return True
        k = np.unique(np.linspace(*self.plan_span, samples) // self.period_ns).astype(np.int64)
        ours = self.table.C[np.clip(k - self.t_start_ns // self.period_ns, 0, self.table.n)]
        x, y = self._candidate_path(plan_id, k * self.period_ns)
        return bool(np.max(np.hypot(ours[:, 0] - x, ours[:, 1] - y)) <= MATCH_TOL)

    def _candidate_path(self, plan_id, stamps_ns):
        """C (x, y arrays) of a candidate plan at stamps_ns (held before and after it)."""
        traj, t_start = self.candidates[plan_id]
        c = traj.c_jet(traj.plan_time((np.asarray(stamps_ns,
                                                  dtype=np.int64) - sec_to_ns(t_start)) * 1e-9), 0)
        return c[0][0], c[1][0]

    def _candidate_for(self, stamp_ns, values):
        """A candidate plan on which the setpoint (its C) lies, else None."""
        n = len(SETPOINT_CHANNELS) // 5
        for plan_id in self.candidates:
            x, y = self._candidate_path(plan_id, [stamp_ns])
            if math.hypot(values[0] - x[0], values[n] - y[0]) <= MATCH_TOL:
                return plan_id
        return None

    def _finished(self):
        """Commands for the whole of the current plan have been sent."""
        return (self.last_served is not None and self.last_served >= self.t_start_ns
                + sec_to_ns(self.traj.T))

    def _take_plan(self, traj, t_start, plan_id):
        rigid = self._rigid(traj)
        drive = None if rigid else self.drive_params
        # a plan starts at rest where the one before ended: its hysteresis state carries over
        z0 = self.table.z_end if self.table is not None else (0.0, 0.0)
        self.table = tb = command_table(self.p, traj, self.period, self.hold, rigid, drive, z0)
        cmd, n = tb.cmd, tb.n
        self.traj = traj
        self.t_start_ns = sec_to_ns(t_start)
        self.plan_id = plan_id
        self.served["plan"] = 0
        self.plan_span = None
        self._served.clear()
        flags = ("; torques unbounded near a crossing whose condition is not met"
                 if tb.unbounded.any() else "")
        finite = cmd[np.isfinite(cmd).all(axis=1)]
        self.get_logger().info(f"following plan {plan_id}: {n} periods, peak |tau| "
                               f"{np.max(np.abs(finite), initial=0.0):.4g} N m{flags}")

    def on_setpoints(self, data):
        key = bytes(data) if self.table is not None else None
        # a window sent again (the drives waited): the same commands (the forward form has them)
        if key in self._served:
            if not self.pub_fwd:
                self.pub_cmd.publish(self._served[key])
            return
        try:
            stamps, v = window_points(data, SETPOINT_CHANNELS, ("positions",), MAX_WINDOW)
        except MessageError as e:
            self.rejects("setpoint", str(e))
            return
        if self.require_plan and self.table is None:
            self.get_logger().info("setpoints arrive before the plan: "
                                   "waiting for fivebar/plan (require_plan)",
                                   once=True)
            return
        t0 = int(stamps[0])
        if np.any(stamps - t0 != np.arange(len(stamps)) * self.period_ns):
            self.rejects("setpoint", "window points are not one control period apart")
            return
        if self.candidates and self.table is not None:
            if self._plan_rows(stamps[:1], v["positions"][:1], quiet=True)[0] < 0:
                match = self._candidate_for(t0, v["positions"][0])
                if match is not None and self._agrees_so_far(match):
                    self.get_logger().info(f"the setpoints follow plan {match}, not "
                                           f"{self.plan_id}, and both agree "
                                           "on all that was served: switching")
                    self._take(match)
        now = self.clock.now
        if now is None:         # no time yet to judge the window by: the planner sends it again
            self.rejects("setpoint before /clock", f"window at {t0 * 1e-9:.6f} s: no /clock "
                         f"tick confirmed yet")
            return
        if t0 > now + self.lead_max_ns:
            self.rejects("setpoint from the future",
                         f"window at {t0 * 1e-9:.6f} s, /clock {now * 1e-9:.6f} s, "
                         f"setpoint_lead_max {self.lead_max_ns * 1e-9:g} s")
            return
        ref, tau, ff = self._serve(stamps, v["positions"])
        cmd = None
        if self.pub_fwd:
            ks = (stamps // self.period_ns).tolist()
            self.fwd.update((k, r) for k, r in zip(ks, np.hstack([ref[:, :4], tau]).tolist())
                            if k >= self.fwd_low)
            self.fwd_high = max(self.fwd_high, ks[-1])
        else:
            cmd = encode_window(t0, FRAME, COMMAND_JOINTS, self.period_ns,
                                np.hstack([ref[:, :2], ref[:, 4:6]]),
                                np.hstack([ref[:, 2:4], ref[:, 6:]]),
                                np.hstack([tau, ff[2][:, 2:]]))
            self.pub_cmd.publish(cmd)
        if key is not None:
            self._served[key] = cmd
            while len(self._served) > SERVED_CACHE:
                self._served.pop(next(iter(self._served)))
        if self.publish_ff and self.pub_ff.get_subscription_count():
            self.pub_ff.publish(encode_window(t0, FRAME, FF_JOINTS, self.period_ns, *ff))
        t_last = int(stamps[-1])
        self.last_served = t_last if self.last_served is None else max(self.last_served, t_last)
        if t_last >= self.next_diag:
            self.next_diag = t_last + self.diag_period_ns
            self._diagnostics(t_last)

    def on_clock(self, data):
        try:
            taken = self.clock.offer(decode_clock(data))
        except CdrError as e:
            self.rejects("clock", str(e))
            return
        if taken and self.pub_fwd:
            # before period 0 (the first ticks, delayed): the command at the plan's start
            self._send_forward(max(0, self.clock.now // self.period_ns + 1 - self.lag))

    def _send_forward(self, k):
        """Forward form, on the tick of period k - 1 + lag: the command of period k, one message
        per motor (the drives apply it from the period after it arrives)."""
        for old in range(self.fwd_low, k):
            self.fwd.pop(old, None)
        self.fwd_low = max(self.fwd_low, k)
        row = self.fwd.get(k)
        if row is None:
            if 0 <= k <= self.fwd_high:
                self.fwd_missing += 1
            return
        for i, pub in enumerate(self.pub_fwd):
            pub.publish(Float64MultiArray(data=[row[i], row[2 + i], row[4 + i]]))
        self.fwd_sent += 1

    def _plan_rows(self, stamps, values, quiet=False):
        """Plan table rows of the setpoints (-1 where a setpoint is not on the plan)."""
        tb = self.table
        if tb is None:
            return np.full(len(stamps), -1)
        rel = stamps - self.t_start_ns
        k = np.clip(rel // self.period_ns, 0, tb.n)
        n = len(SETPOINT_CHANNELS) // 5
        off_path = np.hypot(values[:, 0] - tb.C[k, 0], values[:, n] - tb.C[k, 1])
        on = (rel % self.period_ns == 0) & (off_path <= MATCH_TOL)
        if not on.all() and not quiet:
            bad = int(stamps[np.argmin(on)])
            self.rejects("setpoint off plan",
                         f"setpoint at {bad * 1e-9:.6f} s is not on plan {self.plan_id}")
        return np.where(on, k, -1)

    def _serve(self, stamps, values):
        """Per setpoint: the drive reference [q_a1, q_a2, qd_a1, qd_a2, q_d1, q_d2, qd_d1, qd_d2],
        the period's torque command, and the feedforward columns (positions, velocities, effort
        of FF_JOINTS)."""
        rows = self._plan_rows(stamps, values)
        m = len(stamps)
        ref = np.empty((m, 8))
        tau = np.empty((m, 2))
        ffp, ffv, ffe = np.empty((m, 4)), np.empty((m, 4)), np.empty((m, 4))
        tb = self.table
        on = rows >= 0
        if on.any():
            k = rows[on]
            first, last = int(stamps[on][0]), int(stamps[on][-1])
            if self.plan_span is None:
                self.plan_span = (first, last)
            else:
                self.plan_span = (min(self.plan_span[0], first), max(self.plan_span[1], last))
            ref[on] = np.hstack([tb.qa[k], tb.qad[k], tb.q[k], tb.qd[k]])
            # before the plan the robot waits at rest: row 0 is the plan's first, moving, period
            tau[on] = np.where((stamps[on] < self.t_start_ns)[:, None], tb.cmd_before, tb.cmd[k])
            ffp[on] = np.hstack([tb.qa[k], tb.q[k]])
            ffv[on] = np.hstack([tb.qad[k], tb.qd[k]])
            ffe[on] = np.hstack([tb.tau[k], tb.W[k]])
            self.kappa2 = float(tb.kappa2[k[-1]])
            self.served["plan"] += int(on.sum())
        for i in np.flatnonzero(~on):
            rigid = self._rigid(None)
            qj, qaj, tauj, Wj, kappa2, _ = feedforward_jets(self.p, setpoint_jet(values[i]),
                                                            rigid, None,
                                                            None if rigid else self.drive_params)
            ref[i] = (qaj[0][0], qaj[1][0], qaj[0][1], qaj[1][1], qj[0][0], qj[1][0], qj[0][1],
                      qj[1][1])
            tau[i] = (tauj[0][0], tauj[1][0])
            ffp[i] = (qaj[0][0], qaj[1][0], qj[0][0], qj[1][0])
            ffv[i] = (qaj[0][1], qaj[1][1], qj[0][1], qj[1][1])
            ffe[i] = (tauj[0][0], tauj[1][0], Wj[0][0], Wj[1][0])
            self.kappa2 = float(kappa2)
            self.served["jet"] += 1
        for i in range(m):          # a crossing whose condition is not met: unbounded, not finite
            if not np.isfinite(tau[i]).all():
                self.nonfinite += 1
                self.get_logger().error(f"feedforward at {stamps[i] * 1e-9:.6f} s is "
                                        f"not finite (a type 2 crossing whose condition "
                                        f"is not met): the last finite command is "
                                        f"repeated [{self.nonfinite} so far]",
                                        throttle_duration_sec=1.0)
                tau[i] = self.last_finite
            if not np.isfinite(ref[i]).all():
                ref[i] = self.last_ref
            self.last_finite, self.last_ref = tau[i].copy(), ref[i].copy()
        self.peak = np.maximum(self.peak, np.abs(tau).max(axis=0))
        self.commands += m
        for a in (ffp, ffv, ffe):
            a[~np.isfinite(a)] = 0.0
        return ref, tau, (ffp, ffv, ffe)

    def close(self):
        """The final counts, for whoever watches the run."""
        if self.last_served is not None:
            self._diagnostics(self.last_served)

    def _diagnostics(self, t_ns):
        st = DiagnosticStatus()
        st.name = f"{self.get_fully_qualified_name()}: feedforward"
        st.hardware_id = "fivebar"
        near = abs(self.kappa2) < KAPPA_WINDOW
        st.level = DiagnosticStatus.OK
        st.message = ("following the plan" if self.table is not None
                      else "no plan: from setpoint jets")
        vals = {"kappa2": f"{self.kappa2:.6g}", "near_type2": str(near),
                "plan_id": str(self.plan_id),
                "served_from_plan": str(self.served["plan"]),
                "served_from_jet": str(self.served["jet"]),
                "rejected": str(self.rejects.total),
                "clock_ticks_dropped": str(self.clock.rejected),
                "plans_refused": str(self.plans_refused),
                "non_finite_feedforward": str(self.nonfinite),
                "commands": str(self.commands), "swept_messages": str(sweep_of(self).count),
                "command_form": self.form, "forward_sent": str(self.fwd_sent),
                "forward_missing": str(self.fwd_missing),
                "peak_command_1": f"{self.peak[0]:.9g}",
                "peak_command_2": f"{self.peak[1]:.9g}"}
        if self.traj is not None:
            for i, cr in enumerate(self.traj.crossings, 1):
                vals[f"crossing_{i}_t_s"] = f"{cr.t_s:.9g}"
                vals[f"crossing_{i}_condition_met"] = str(cr.condition_met)
                if not cr.condition_met:
                    st.level = DiagnosticStatus.WARN
                    st.message = ("a crossing of the plan does not meet "
                                  "t_s . W_p = 0: torques unbounded there")
        foreign = self.sources.report(vals)
        if foreign and st.level == DiagnosticStatus.OK:
            st.level, st.message = DiagnosticStatus.WARN, foreign
        if self.nonfinite:
            st.level = DiagnosticStatus.ERROR
            st.message = (f"{self.nonfinite} non-finite feedforward "
                          f"torque(s): last finite command repeated")
        if near and self.table is None:
            st.level = DiagnosticStatus.WARN
            st.message = ("near a type 2 singularity without a "
                          "plan: plain division, accuracy degraded")
        self.pub_diag.publish(encode_diagnostics(t_ns, [(st.level, st.name, st.message,
                                                         st.hardware_id, vals)]))


def main(args=None):
    sys.exit(main_for([DynamicsNode], args))


if __name__ == "__main__":
    main()
