"""planner_node: publishes the plan (latched) and, on each tick of sim time, its setpoint.

Each /clock message is a tick (repeated ones too: lockstep re-publishes a stalled tick).

Parameters: case (A1, A2, B, C, D or 'custom'), start, goal, duration, model, impose_crossings,
crossing_times, crossing_speeds (custom plans; for a case they override its values when set),
rate (Hz: the setpoint grid), t_start (sim time at which s = 0), robot.*.
"""
from __future__ import annotations

import json
import sys

import numpy as np
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from fivebar_dynamics import jet as J
from fivebar_dynamics.kinematics import leg_jets
from fivebar_dynamics.params import ParameterError
from fivebar_dynamics.ros_interface import (SETPOINT_ORDER, fill_setpoint, plan_document, sec_to_ns,
                                            stamp_to_ns)
from fivebar_dynamics.ros_node import (QOS_CLOCK, QOS_LATCHED, QOS_STREAM, Rejects, choice, declare,
                                       declare_robot, default_sim_time, guarded, main_for, number,
                                       own_clock_feed, pair)

from .plan import CASES, PlanError, PlanSpec, build_plan, case_spec


def spec_from_parameters(node) -> PlanSpec:
    case = str(declare(node, "case", "D"))
    choice("case", case.upper() if case.lower() != "custom" else "custom", tuple(CASES) + ("custom",))
    over = {}
    start = declare(node, "start", None)
    goal = declare(node, "goal", None)
    if start is not None:
        over["start"] = pair("start", start)
    if goal is not None:
        over["goal"] = pair("goal", goal)
    duration = declare(node, "duration", None)
    if duration is not None:
        over["duration"] = number("duration", duration, lo=0.0, allow_zero=False)
    model = declare(node, "model", None)
    if model is not None:
        over["model"] = choice("model", model, ("rigid", "flexible"))
    impose = declare(node, "impose_crossings", True)
    if not isinstance(impose, bool):
        raise ParameterError(f"parameter 'impose_crossings' = {impose!r} is invalid: must be true or false")
    for name in ("crossing_times", "crossing_speeds"):
        v = declare(node, name, None)
        if v is not None:
            vals = list(v) if isinstance(v, (list, tuple)) else [v]
            over[name] = tuple(number(name, x) for x in vals)
    if case.lower() == "custom":
        kw = dict(case="custom", impose_crossings=impose)
        kw.update(over)
        return PlanSpec(**kw)
    if not impose:
        over["impose_crossings"] = False
    return case_spec(case, **over)


class PlannerNode(Node):
    def __init__(self, **kw):
        super().__init__("planner_node", **kw)
        default_sim_time(self)
        self.rejects = Rejects(self)
        p = declare_robot(self)
        spec = spec_from_parameters(self)
        self.rate = number("rate", declare(self, "rate", 1000.0), lo=0.0, allow_zero=False)
        self.t_start = number("t_start", declare(self, "t_start", 0.0), lo=0.0)
        try:
            self.plan = build_plan(spec, p)
        except PlanError as e:
            raise ParameterError(f"the plan parameters give no plan: {e}") from None
        self.p = p
        self.period_ns = sec_to_ns(1.0 / self.rate)
        self.t_start_ns = sec_to_ns(self.t_start)
        self.n_ticks = int(round(self.plan.T * self.rate))
        self.table = self._setpoint_table()
        doc = plan_document(self.plan, self.t_start, self.rate)
        self.plan_id = doc["plan_id"]
        self.pub_plan = self.create_publisher(String, "fivebar/plan", QOS_LATCHED)
        self.pub_plan.publish(String(data=json.dumps(doc)))
        self.pub_status = self.create_publisher(String, "fivebar/planner_status", QOS_LATCHED)
        self.pub_sp = self.create_publisher(JointState, "fivebar/setpoint", QOS_STREAM)
        self._sp = JointState()
        # every /clock message is a tick, repeated ones too (lockstep re-publishes a stalled tick);
        # the same subscription feeds the node's sim-time clock, so /clock is read once here
        self.clock_feeds = []
        self.share_clock_of(self)
        self.create_subscription(Clock, "/clock", guarded(self, self.rejects, self.on_clock), QOS_CLOCK)
        self.status = None
        self._set_status("waiting")
        cr = ", ".join(f"t_s = {c.t_s:.6g} s ({'condition met' if c.condition_met else 'condition NOT met'})"
                       for c in self.plan.crossings) or "no crossing"
        self.get_logger().info(
            f"plan {self.plan_id}: case {spec.case}, {spec.model}, degree {self.plan.law.degree}, "
            f"T = {self.plan.T:g} s from t = {self.t_start:g} s at {self.rate:g} Hz; {cr}")

    def _setpoint_table(self):
        """Channel values at every tick of the plan (batch), then held at the goal."""
        tau = np.arange(self.n_ticks + 1) / self.rate
        tau = np.minimum(tau, self.plan.T)
        c = self.plan.c_jet(tau, SETPOINT_ORDER)
        lj = leg_jets(self.p, c)
        s = self.plan.law.taylor(tau, SETPOINT_ORDER)
        cols = []
        for j in (c[0], c[1], lj.q1, lj.q2, s):
            cols += [np.broadcast_to(v, tau.shape) for v in J.to_derivatives(j)]
        return np.column_stack(cols).tolist()

    def _set_status(self, status):
        if status != self.status:
            self.status = status
            self.pub_status.publish(String(data=json.dumps({"status": status, "plan_id": self.plan_id,
                                                            "t_start": self.t_start,
                                                            "t_end": self.t_start + self.plan.T})))
            if status == "finished":
                self.get_logger().info(f"plan {self.plan_id} finished at t = {self.t_start + self.plan.T:g} s")

    def share_clock_of(self, node):
        """Feed node's sim-time clock from this node's /clock subscription instead of its own
        (the planner's process then reads /clock once)."""
        feed = own_clock_feed(node)
        if feed is not None:
            self.clock_feeds.append(feed)

    def on_clock(self, msg):
        for feed in self.clock_feeds:
            feed(msg.clock)
        self.tick(stamp_to_ns(msg.clock))

    def tick(self, t_ns):
        """Publish the setpoint of sim time t_ns if it lies on the plan's grid."""
        rel = t_ns - self.t_start_ns
        k = rel // self.period_ns if rel >= 0 else -1
        if rel >= 0 and rel != k * self.period_ns:
            return
        idx = 0 if k < 0 else min(k, self.n_ticks)
        self.pub_sp.publish(fill_setpoint(self._sp, t_ns, self.table[idx]))
        self._set_status("waiting" if k < 0 else ("running" if k < self.n_ticks else "finished"))


def main(args=None):
    sys.exit(main_for([PlannerNode], args))


if __name__ == "__main__":
    main()
