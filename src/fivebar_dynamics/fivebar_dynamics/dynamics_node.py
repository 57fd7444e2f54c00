"""dynamics_node: turns each setpoint into the motor torque command of its control period.

Its sim-time clock follows the stamps of the setpoints it serves (they are ticks of /clock), so
the node does not read /clock itself.

With the plan known (fivebar/plan, latched) the command of each period comes from the exact
feedforward along the plan: zero-order hold -> the mean torque over [t_k, t_k + 1/rate]
(3-point Gauss-Legendre), first-order hold -> the torque at the period's end; the whole plan is
evaluated in one batch when the plan arrives and each setpoint is checked against it. Without
a plan (or off its grid) the torque at the setpoint's instant is computed from the setpoint's
own jet of C. An optional PD term on the motor angles against q_a of eq. (24a) uses
joint_states of the same stamp (gains kp, kd default 0: pure feedforward).

Parameters: rate (Hz), hold (zoh|foh), model (plan|flexible|rigid), kp, kd (2 values each,
N m/rad and N m s/rad), require_plan (serve setpoints only once a plan has arrived; false
to drive the node with setpoints of another source), diagnostics_period (s of sim time),
publish_feedforward (fivebar/feedforward every tick), robot.*.
"""
from __future__ import annotations

import json
import math
import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from .params import ParameterError
from .feedforward import (KAPPA_WINDOW, FeedforwardEvaluator, feedforward, feedforward_jets,
                          period_commands, torque_along)
from .ros_interface import (MOTORS, MessageError, fill_command, read_setpoint, sec_to_ns,
                            set_stamp_ns, stamp_to_ns, trajectory_from_document)
from .ros_node import (QOS_LATCHED, QOS_STREAM, Rejects, choice, declare, declare_robot,
                       default_sim_time, guarded, main_for, number, own_clock_feed, pair)

MATCH_TOL = 1e-9


class DynamicsNode(Node):
    def __init__(self, **kw):
        super().__init__("dynamics_node", **kw)
        default_sim_time(self)
        self.rejects = Rejects(self)
        self.p = declare_robot(self)
        self.rate = number("rate", declare(self, "rate", 1000.0), lo=0.0, allow_zero=False)
        self.hold = choice("hold", declare(self, "hold", "zoh"), ("zoh", "foh"))
        self.model = choice("model", declare(self, "model", "plan"), ("plan", "flexible", "rigid"))
        if self.model == "flexible" and self.p.rigid:
            raise ParameterError("parameter 'model' = 'flexible' needs a finite robot.k")
        self.require_plan = declare(self, "require_plan", True)
        if not isinstance(self.require_plan, bool):
            raise ParameterError(f"parameter 'require_plan' = {self.require_plan!r} is invalid: must be true or false")
        self.kp = np.array(pair("kp", declare(self, "kp", [0.0, 0.0])))
        self.kd = np.array(pair("kd", declare(self, "kd", [0.0, 0.0])))
        self.diag_period_ns = sec_to_ns(number("diagnostics_period",
                                               declare(self, "diagnostics_period", 1.0), lo=0.0,
                                               allow_zero=False))
        self.period = 1.0 / self.rate
        self.period_ns = sec_to_ns(self.period)
        self.traj = None
        self.table = None
        self.evaluator = None
        self.last_ns = None
        self.last_cmd = None
        self.last_finite = [0.0, 0.0]
        self.peak = [0.0, 0.0]
        self.commands = 0
        self.nonfinite = 0
        self.pending = None
        self.states = {}
        self.served = {"plan": 0, "jet": 0}
        self.kappa2 = float("nan")
        self.next_diag = 0
        self.publish_ff = declare(self, "publish_feedforward", True)
        if not isinstance(self.publish_ff, bool):
            raise ParameterError(f"parameter 'publish_feedforward' = {self.publish_ff!r} is invalid: "
                                 "must be true or false")
        self._cmd = JointState()
        self._ff = JointState()
        self._ff.name = ["motor_1", "motor_2", "joint_a", "joint_e"]
        self.pub_cmd = self.create_publisher(JointState, "fivebar/joint_command", QOS_STREAM)
        self.pub_ff = self.create_publisher(JointState, "fivebar/feedforward", QOS_STREAM)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", QOS_STREAM)
        self.create_subscription(String, "fivebar/plan", guarded(self, self.rejects, self.on_plan), QOS_LATCHED)
        self.create_subscription(JointState, "fivebar/setpoint",
                                 guarded(self, self.rejects, self.on_setpoint), QOS_STREAM)
        self.feed_clock = own_clock_feed(self)
        self.use_pd = bool(np.any(self.kp) or np.any(self.kd))
        if self.use_pd:
            self.create_subscription(JointState, "joint_states",
                                     guarded(self, self.rejects, self.on_joint_states), QOS_STREAM)
        self.get_logger().info(f"dynamics: {self.hold} commands at {self.rate:g} Hz, model {self.model}, "
                               f"kp {self.kp.tolist()}, kd {self.kd.tolist()}")

    def _rigid(self, traj=None):
        if self.model == "plan":
            return traj.rigid if traj is not None else self.p.rigid
        return self.model == "rigid"

    def on_plan(self, msg):
        try:
            doc = json.loads(msg.data)
            traj, t_start, rate, plan_id = trajectory_from_document(doc, self.p)
        except (ValueError, MessageError) as e:
            self.rejects("plan", str(e))
            return
        if abs(rate - self.rate) > 1e-9 * self.rate:
            self.rejects("plan", f"plan rate {rate:g} Hz differs from this node's rate {self.rate:g} Hz")
            return
        rigid = self._rigid(traj)
        n = int(round(traj.T * self.rate))
        tk = np.arange(n + 1) * self.period
        cmd = period_commands(lambda t: torque_along(self.p, traj, t, rigid), tk, self.period, self.hold)
        ff = feedforward(self.p, traj, np.minimum(tk, traj.T), rigid=rigid)
        c = traj.c_jet(np.minimum(tk, traj.T), 0)
        self.traj = traj
        self.t_start_ns = sec_to_ns(t_start)
        self.table = dict(cmd=cmd.tolist(), qa=ff.qa[0].T.tolist(), qad=ff.qa[1].T.tolist(),
                          tau=ff.tau[0].T.tolist(), q=ff.q[0].T.tolist(), W=ff.W[0].T.tolist(),
                          kappa2=ff.kappa2.tolist(), C=np.column_stack([c[0][0], c[1][0]]).tolist(), n=n)
        self.evaluator = FeedforwardEvaluator(self.p, traj, rigid=rigid)
        self.plan_id = plan_id
        flags = "; torques unbounded near a crossing whose condition is not met" if ff.unbounded.any() else ""
        finite = cmd[np.isfinite(cmd).all(axis=1)]
        self.get_logger().info(f"following plan {plan_id}: {n} periods, peak |tau| "
                               f"{np.max(np.abs(finite), initial=0.0):.4g} N m{flags}")

    def on_joint_states(self, msg):
        t = stamp_to_ns(msg.header.stamp)
        names = list(msg.name)
        try:
            i1, i2 = names.index(MOTORS[0]), names.index(MOTORS[1])
            q = np.array([msg.position[i1], msg.position[i2]], dtype=float)
            v = np.array([msg.velocity[i1], msg.velocity[i2]], dtype=float)
        except (ValueError, IndexError):
            self.rejects("joint_states", f"joint_states without {list(MOTORS)} positions and velocities")
            return
        self.states[t] = (q, v)
        while len(self.states) > 64:
            self.states.pop(next(iter(self.states)))
        if self.pending is not None and self.pending[0] == t:
            pend, self.pending = self.pending, None
            self._serve(*pend)

    def on_setpoint(self, msg):
        try:
            t_ns, c = read_setpoint(msg)
        except MessageError as e:
            self.rejects("setpoint", str(e))
            return
        if self.feed_clock is not None and (self.last_ns is None or t_ns > self.last_ns):
            self.feed_clock(msg.header.stamp)
        if self.require_plan and self.table is None:
            self.get_logger().info("setpoints arrive before the plan: waiting for fivebar/plan "
                                   "(require_plan)", once=True)
            return
        if self.last_ns is not None and t_ns < self.last_ns:
            self.rejects("stale setpoint", f"stamp {t_ns * 1e-9:.6f} s is older than {self.last_ns * 1e-9:.6f} s")
            return
        if self.last_ns is not None and t_ns == self.last_ns and self.last_cmd is not None:
            self.pub_cmd.publish(self.last_cmd)   # a repeated tick: the command may have been lost
            return
        if self.use_pd and t_ns not in self.states:
            self.pending = (t_ns, c)
            return
        self._serve(t_ns, c)

    def _serve(self, t_ns, c):
        k = None
        tb = self.table
        if tb is not None:
            rel = t_ns - self.t_start_ns
            kk = (rel + self.period_ns // 2) // self.period_ns
            if abs(rel - kk * self.period_ns) <= 1 and kk >= 0:
                k = min(kk, tb["n"])
                cx, cy = tb["C"][k]
                if math.hypot(c[0][0] - cx, c[1][0] - cy) > MATCH_TOL:
                    self.rejects("setpoint off plan", f"setpoint at {t_ns * 1e-9:.6f} s is not on plan {self.plan_id}")
                    k = None
        if k is not None:
            tau = tb["cmd"][k]
            ff_qa, ff_qad, ff_tau, W, q = tb["qa"][k], tb["qad"][k], tb["tau"][k], tb["W"][k], tb["q"][k]
            self.kappa2 = tb["kappa2"][k]
            self.served["plan"] += 1
        else:
            if tb is not None and self._on_plan(t_ns, c):
                tau_plan = min(max((t_ns - self.t_start_ns) * 1e-9, 0.0), self.traj.T)
                qj, qaj, tauj, Wj, kappa2, _ = self.evaluator.jets(tau_plan)
            else:
                qj, qaj, tauj, Wj, kappa2, _ = feedforward_jets(self.p, c, self._rigid(None))
            ff_qa = [qaj[0][0], qaj[1][0]]
            ff_qad = [qaj[0][1], qaj[1][1]]
            ff_tau = [tauj[0][0], tauj[1][0]]
            W = [Wj[0][0], Wj[1][0]]
            q = [qj[0][0], qj[1][0]]
            tau = ff_tau
            self.kappa2 = float(kappa2)
            self.served["jet"] += 1
        if self.use_pd and t_ns in self.states:
            qm, vm = self.states.pop(t_ns)
            tau = [tau[i] + self.kp[i] * (ff_qa[i] - qm[i]) + self.kd[i] * (ff_qad[i] - vm[i]) for i in range(2)]
        if not (math.isfinite(tau[0]) and math.isfinite(tau[1])):
            self.nonfinite += 1
            self.get_logger().error(f"feedforward at {t_ns * 1e-9:.6f} s is not finite (a type 2 crossing "
                                    "whose condition is not met): the last finite command is repeated "
                                    f"[{self.nonfinite} so far]", throttle_duration_sec=1.0)
            tau = list(self.last_finite)
        self.last_finite = list(tau)
        self.peak = [max(self.peak[0], abs(tau[0])), max(self.peak[1], abs(tau[1]))]
        self.commands += 1
        cmd = fill_command(self._cmd, t_ns, tau)
        self.pub_cmd.publish(cmd)
        self.last_ns, self.last_cmd = t_ns, cmd
        if self.publish_ff and self.pub_ff.get_subscription_count():
            ff = self._ff
            set_stamp_ns(ff.header.stamp, t_ns)
            ff.position = [float(ff_qa[0]), float(ff_qa[1]), float(q[0]), float(q[1])]
            ff.velocity = [float(ff_qad[0]), float(ff_qad[1])]
            ff.effort = [float(ff_tau[0]), float(ff_tau[1]), float(W[0]), float(W[1])]
            self.pub_ff.publish(ff)
        if t_ns >= self.next_diag:
            self.next_diag = t_ns + self.diag_period_ns
            self._diagnostics(t_ns)

    def _on_plan(self, t_ns, c):
        tau = min(max((t_ns - self.t_start_ns) * 1e-9, 0.0), self.traj.T)
        cp = self.traj.c_jet(tau, 0)
        return math.hypot(c[0][0] - cp[0][0], c[1][0] - cp[1][0]) <= MATCH_TOL

    def _diagnostics(self, t_ns):
        arr = DiagnosticArray()
        set_stamp_ns(arr.header.stamp, t_ns)
        st = DiagnosticStatus()
        st.name = f"{self.get_fully_qualified_name()}: feedforward"
        st.hardware_id = "fivebar"
        near = abs(self.kappa2) < KAPPA_WINDOW
        st.level = DiagnosticStatus.OK
        st.message = "following the plan" if self.table is not None else "no plan: from setpoint jets"
        vals = {"kappa2": f"{self.kappa2:.6g}", "near_type2": str(near),
                "served_from_plan": str(self.served["plan"]), "served_from_jet": str(self.served["jet"]),
                "rejected": str(self.rejects.total), "non_finite_feedforward": str(self.nonfinite),
                "commands": str(self.commands), "peak_command_1": f"{self.peak[0]:.9g}",
                "peak_command_2": f"{self.peak[1]:.9g}"}
        if self.traj is not None:
            for i, cr in enumerate(self.traj.crossings, 1):
                vals[f"crossing_{i}_t_s"] = f"{cr.t_s:.9g}"
                vals[f"crossing_{i}_condition_met"] = str(cr.condition_met)
                if not cr.condition_met:
                    st.level = DiagnosticStatus.WARN
                    st.message = "a crossing of the plan does not meet t_s . W_p = 0: torques unbounded there"
        if self.nonfinite:
            st.level = DiagnosticStatus.ERROR
            st.message = f"{self.nonfinite} non-finite feedforward torque(s): last finite command repeated"
        if near and self.table is None:
            st.level = DiagnosticStatus.WARN
            st.message = "near a type 2 singularity without a plan: plain division, accuracy degraded"
        st.values = [KeyValue(key=k, value=v) for k, v in vals.items()]
        arr.status = [st]
        self.pub_diag.publish(arr)


def main(args=None):
    sys.exit(main_for([DynamicsNode], args))


if __name__ == "__main__":
    main()
