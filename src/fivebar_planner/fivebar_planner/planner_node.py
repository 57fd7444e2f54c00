"""planner_node: publishes the plan (latched) and streams its setpoints ahead of sim time.

On each /clock tick t_k the node makes sure that setpoints up to t_k + horizon have been sent,
as fivebar/setpoint windows (trajectory_msgs/JointTrajectory) of `window` periods each. A tick
that repeats (the drives wait for commands) re-sends from t_k: lost messages cannot stall a run.
Before t_start the setpoints hold the start, after the plan the goal.

Goals at run time: a geometry_msgs/PointStamped on fivebar/goal (frame `base`, z ignored), taken
when the plan has finished (the robot at rest at its goal) and refused while a plan waits, runs
or is being planned (not queued). The motion (fivebar_planner.goals) is planned off the
executor's thread; it becomes the plan, published on fivebar/plan, starting goal_lead after the
last setpoint already sent, so that the setpoints go on without a step. fivebar/planner_status
says what became of each goal.
"""
from __future__ import annotations

import json
import math
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from geometry_msgs.msg import PointStamped
from trajectory_msgs.msg import JointTrajectory

from fivebar_common.cdr import CdrError, decode_clock, encode_diagnostics, encode_window
from fivebar_common.clock_guard import ClockGuard
from fivebar_common.limits import MAX_PERIODS
from fivebar_common.ros_interface import FRAME, SETPOINT_CHANNELS, SETPOINT_ORDER, sec_to_ns
from fivebar_common.ros_node import (QOS_CLOCK, QOS_GOAL, QOS_LATCHED, QOS_STREAM, Params,
                                     Rejects, Sources, guarded, main_for, sweep_of)
from fivebar_dynamics import jet
from fivebar_dynamics.kinematics import leg_jets
from fivebar_dynamics.params import ParameterError
from fivebar_dynamics.plan_document import plan_document
from fivebar_dynamics.robot_parameters import declare_robot

from .goals import plan_to_goal
from .plan import PlanError, PlanSpec, build_plan, case_spec
from .settings import GOAL, PLAN, STREAM

# a repeated /clock tick sends the horizon again at most this often (s of wall time)
RESEND_MIN_S = 0.2


def spec_from_parameters(pr: Params) -> PlanSpec:
    """The plan spec from the planner's plan parameters (fivebar_planner.settings.PLAN)."""
    v = pr.declare_all(PLAN)
    case, impose = v.pop("case"), v.pop("impose_crossings")
    over = {k: x for k, x in v.items() if x not in (None, ())}
    wps = over.get("waypoints")
    if wps is not None:
        if len(wps) % 2:
            raise ParameterError(f"parameter 'waypoints' = {list(wps)} is invalid: must be pairs "
                                 f"x, y (an even number of values)")
        over["waypoints"] = tuple((wps[i], wps[i + 1]) for i in range(0, len(wps), 2))
    if case == "custom":
        kw = dict(case="custom", impose_crossings=impose)
        kw.update(over)
        return PlanSpec(**kw)
    if not impose:
        over["impose_crossings"] = False
    return case_spec(case, **over)


class PlannerNode(Node):
    def __init__(self, **kw):
        super().__init__("planner_node", **kw)
        self.rejects = Rejects(self)
        pr = self.params = Params(self, self._apply)
        self.p = declare_robot(pr)
        spec = spec_from_parameters(pr)
        st = pr.declare_all(STREAM)
        self.goal_cfg = pr.declare_all(GOAL)
        self.rate, t_start, horizon = st["rate"], st["t_start"], st["horizon"]
        jump, self.window = st["clock_jump_max"], st["window"]
        self.diag_period_ns = sec_to_ns(st["diagnostics_period"])
        if abs(t_start * self.rate - round(t_start * self.rate)) > 1e-6:
            raise ParameterError(f"parameter 't_start' = {t_start!r} is invalid: must be a "
                                 f"multiple of the period 1/rate = {1.0 / self.rate:g} s")
        self.period_ns = sec_to_ns(1.0 / self.rate)
        self.horizon = max(self.window, int(round(horizon * self.rate)))
        self.pub_plan = self.create_publisher(String, "fivebar/plan", QOS_LATCHED)
        self.pub_status = self.create_publisher(String, "fivebar/planner_status", QOS_LATCHED)
        self.pub_sp = self.create_publisher(JointTrajectory, "fivebar/setpoint", QOS_STREAM)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", QOS_STREAM)
        self.plan = None
        try:
            self._adopt(build_plan(spec, self.p), sec_to_ns(t_start))
        except PlanError as e:
            raise ParameterError(f"the plan parameters give no plan: {e}") from None
        self.sent = 0
        self.last_tick = None
        self.last_resend = -math.inf
        self.clock = ClockGuard(sec_to_ns(jump))
        self.goals = {"taken": 0, "refused": 0, "failed": 0}
        self.last_goal = None           # what became of the last goal: for planner_status
        self.pending = None             # (goal, future) of the goal being planned
        self.worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="goal")
        self.create_subscription(Clock, "/clock", guarded(self, self.rejects, self.on_clock),
                                 QOS_CLOCK, raw=True)
        self.create_subscription(PointStamped, "fivebar/goal",
                                 guarded(self, self.rejects, self.on_goal), QOS_GOAL)
        self.sources = Sources(self)
        self.sources.watch("/clock")
        self.next_diag = 0
        self.status = None
        self._set_status("waiting")
        pr.arm()

    def _apply(self, name, value):
        if name == "diagnostics_period":
            self.diag_period_ns = sec_to_ns(value)
        elif name in self.goal_cfg:
            self.goal_cfg[name] = value

    def _adopt(self, plan, t_start_ns):
        """Make `plan` the plan, from sim time t_start_ns (on the grid), and publish it."""
        n_ticks = int(round(plan.T * self.rate))
        if n_ticks > MAX_PERIODS:
            raise PlanError(f"the plan's duration {plan.T:g} s at rate {self.rate:g} Hz "
                            f"gives {n_ticks} periods: at most {MAX_PERIODS}")
        self.plan, self.n_ticks = plan, n_ticks
        self.t_start_ns, self.t_start = t_start_ns, t_start_ns * 1e-9
        self.table = self._setpoint_table()
        doc = plan_document(plan, self.t_start, self.rate)
        self.plan_id = doc["plan_id"]
        self.pub_plan.publish(String(data=json.dumps(doc)))
        spec = plan.spec
        cr = ", ".join(f"t_s = {c.t_s:.6g} s "
                       f"({'condition met' if c.condition_met else 'condition NOT met'})"
                       for c in plan.crossings) or "no crossing"
        self.get_logger().info(
            f"plan {self.plan_id}: case {spec.case}, ({spec.start[0]:g}, {spec.start[1]:g}) -> "
            f"({spec.goal[0]:g}, {spec.goal[1]:g}) m, {spec.model}, degree {plan.law.degree}, "
            f"T = {plan.T:g} s from t = {self.t_start:g} s at {self.rate:g} Hz; {cr}; "
            f"setpoints {self.horizon} periods ahead in windows of {self.window}")

    def on_goal(self, msg):
        """A goal: planned off the executor's thread when the robot is at rest, else refused."""
        goal = (msg.point.x, msg.point.y)
        if msg.header.frame_id != FRAME:
            why = f"its frame is {msg.header.frame_id!r}: must be {FRAME!r}"
        elif not all(math.isfinite(v) for v in goal):
            why = "its x, y must be finite numbers, m"
        elif self.pending is not None:
            why = f"the goal {self.pending[0]} is being planned"
        elif self.status != "finished":
            why = (f"the robot is moving: plan {self.plan_id} {self.status} until t = "
                   f"{self.t_start + self.plan.T:g} s (goals are refused, not queued)")
        else:
            cfg = self.goal_cfg
            self.pending = (goal, self.worker.submit(plan_to_goal, self.plan.spec, goal, self.p,
                                                     cfg["goal_duration"],
                                                     cfg["goal_torque_limit"]))
            self.get_logger().info(f"goal ({goal[0]:g}, {goal[1]:g}) m: planning")
            self._set_status("planning")
            return
        self.goals["refused"] += 1
        self.rejects("goal refused", f"goal ({goal[0]:g}, {goal[1]:g}): {why}")
        self._set_status(self.status, {"goal": list(goal), "result": "refused", "why": why})

    def _take_goal(self, k_now):
        """The planned goal's motion becomes the plan, goal_lead after what was already sent."""
        goal, fut = self.pending
        self.pending = None
        try:
            plan = fut.result()
            k0 = max(self.sent, k_now) + max(1, int(math.ceil(self.goal_cfg["goal_lead"]
                                                              * self.rate - 1e-9)))
            self._adopt(plan, k0 * self.period_ns)
        except (PlanError, ArithmeticError, ValueError) as e:
            self.goals["failed"] += 1
            self.rejects("goal failed", f"goal ({goal[0]:g}, {goal[1]:g}): no motion: {e}")
            self.last_goal = {"goal": list(goal), "result": "failed", "why": str(e)}
            return
        self.goals["taken"] += 1
        self.last_goal = {"goal": list(goal), "result": "taken", "plan_id": self.plan_id}

    def _setpoint_table(self):
        """Channel values at every tick of the plan (batch); rows beyond hold the goal."""
        t_plan = self.plan.plan_time(np.arange(self.n_ticks + 1) / self.rate)
        c = self.plan.c_jet(t_plan, SETPOINT_ORDER)
        lj = leg_jets(self.p, c)
        s = self.plan.law.taylor(t_plan, SETPOINT_ORDER)
        cols = []
        for j in (c[0], c[1], lj.q1, lj.q2, s):
            cols += [np.broadcast_to(v, t_plan.shape) for v in jet.to_derivatives(j)]
        return np.column_stack(cols)

    def _set_status(self, status, goal=None):
        """Publish fivebar/planner_status when the status changes, or with news of a goal."""
        if goal is not None:
            self.last_goal = goal
        if status != self.status or goal is not None:
            self.status = status
            spec = self.plan.spec
            self.pub_status.publish(String(data=json.dumps(
                {"status": status, "plan_id": self.plan_id, "t_start": self.t_start,
                 "t_end": self.t_start + self.plan.T, "start": list(spec.start),
                 "goal": list(spec.goal), "goals": dict(self.goals),
                 "last_goal": self.last_goal})))
            if status == "finished":
                self.get_logger().info(f"plan {self.plan_id} finished at t = "
                                       f"{self.t_start + self.plan.T:g} s")

    def on_clock(self, data):
        try:
            t_ns = decode_clock(data)
        except CdrError as e:
            self.rejects("clock", str(e))
            return
        dropped = self.clock.rejected
        restarts = self.clock.restarts
        taken = self.clock.offer(t_ns)
        if self.clock.rejected > dropped:
            self.rejects("clock jump",
                         f"a /clock tick {self.clock.dropped_why} from the time taken was not "
                         f"confirmed by the next tick: dropped")
        if self.clock.restarts > restarts:
            self.get_logger().warning(f"/clock went back to t = {t_ns * 1e-9:.6f} s (the drives "
                                      f"restarted): setpoints are sent again from there")
        if taken:
            self.tick(t_ns)
            if t_ns >= self.next_diag or t_ns < self.next_diag - self.diag_period_ns:
                self.next_diag = t_ns + self.diag_period_ns
                self._diagnostics(t_ns)

    def close(self):
        """The final counts, for whoever watches the run; a goal being planned is dropped."""
        self.worker.shutdown(wait=False, cancel_futures=True)
        if self.clock.now is not None:
            self._diagnostics(self.clock.now)

    def _diagnostics(self, t_ns):
        vals = {"plan_id": self.plan_id, "status": self.status,
                "sent_until": f"{self.sent * self.period_ns * 1e-9:.6f}",
                "clock_ticks_dropped": str(self.clock.rejected),
                "clock_restarts": str(self.clock.restarts), "rejected": str(self.rejects.total),
                **{f"goals_{k}": str(v) for k, v in self.goals.items()},
                "swept_messages": str(sweep_of(self).count)}
        foreign = self.sources.report(vals)
        st = DiagnosticStatus(name=f"{self.get_fully_qualified_name()}: planner",
                              hardware_id="fivebar",
                              level=DiagnosticStatus.WARN if foreign else DiagnosticStatus.OK,
                              message=foreign or f"plan {self.plan_id} {self.status}")
        self.pub_diag.publish(encode_diagnostics(t_ns, [(st.level, st.name, st.message,
                                                         st.hardware_id, vals)]))

    def tick(self, t_ns):
        """Send the setpoints up to t_ns + horizon that are not sent yet; from t_ns again when the
        tick goes back (the drives restarted) or repeats (the drives wait, something may have been
        lost; at most every RESEND_MIN_S of wall time, so that a long wait is no flood)."""
        k_now = -(-t_ns // self.period_ns)
        resend = (self.last_tick is not None and t_ns == self.last_tick
                  and time.monotonic() - self.last_resend >= RESEND_MIN_S)
        if resend:
            self.last_resend = time.monotonic()
        if self.last_tick is None or t_ns < self.last_tick or resend or self.sent < k_now:
            self.sent = k_now
        self.last_tick = t_ns
        if self.pending is not None and self.pending[1].done():
            self._take_goal(k_now)
        while self.sent < k_now + self.horizon:
            self._send(self.sent, self.window)
            self.sent += self.window
        rel = t_ns - self.t_start_ns
        self._set_status("planning" if self.pending is not None else "waiting" if rel < 0 else (
            "running" if rel < self.n_ticks * self.period_ns else "finished"))

    def _send(self, k0, count):
        base = k0 - self.t_start_ns // self.period_ns
        idx = np.clip(np.arange(base, base + count), 0, self.n_ticks)
        self.pub_sp.publish(encode_window(k0 * self.period_ns, FRAME, SETPOINT_CHANNELS,
                                          self.period_ns, self.table[idx]))


def main(args=None):
    sys.exit(main_for([PlannerNode], args))


if __name__ == "__main__":
    main()
