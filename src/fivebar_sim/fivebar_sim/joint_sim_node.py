"""joint_sim_node: the simulated harmonic drives. Owns sim time (/clock), integrates the plant
over each control period with the command it holds, publishes joint states, the end-effector
position, markers of the linkage and diagnostics.

Modes. lockstep: period k starts only when the command stamped t_k has arrived (the clock,
states and markers of t_k are published first and re-published every retry_period of wall time
until it does), so a run is deterministic and goes as fast as the pipeline allows. realtime:
a wall-clock timer steps the plant every period holding the last valid command; commands whose
stamp is not the period's are counted as late.

Parameters: mode, rate (Hz), substeps, hold (zoh|foh), torque_limit (N m, 0 = none), c_motor,
c_link (N m s/rad), initial_position ([x, y] m, at rest, springs unloaded), markers_rate (Hz of
sim time), diagnostics_period (s of sim time), retry_period (s of wall time), max_time (s of sim
time, 0 = no end), wait_for_subscribers (observers of fivebar/end_effector, such as a recorder, to wait for before the first period), robot.*.
"""
from __future__ import annotations

import math
import sys
import time

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PointStamped
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from fivebar_dynamics.kinematics import KinematicsError, joint_positions
from fivebar_dynamics.params import ParameterError
from fivebar_dynamics.ros_interface import FRAME, JOINTS, MessageError, read_command, sec_to_ns, set_stamp_ns
from fivebar_dynamics.ros_node import (QOS_CLOCK, QOS_STREAM, Rejects, choice, declare, declare_robot,
                                       default_sim_time, guarded, main_for, number, own_clock_feed, pair)

from .plant import Plant, PlantError


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


class JointSimNode(Node):
    def __init__(self, **kw):
        super().__init__("joint_sim_node", **kw)
        default_sim_time(self)
        self.rejects = Rejects(self)
        p = declare_robot(self)
        self.mode = choice("mode", declare(self, "mode", "lockstep"), ("lockstep", "realtime"))
        self.rate = number("rate", declare(self, "rate", 1000.0), lo=0.0, allow_zero=False)
        substeps = number("substeps", declare(self, "substeps", 10), lo=1, integer=True)
        hold = choice("hold", declare(self, "hold", "zoh"), ("zoh", "foh"))
        limit = number("torque_limit", declare(self, "torque_limit", 0.0), lo=0.0)
        c_motor = number("c_motor", declare(self, "c_motor", 0.0), lo=0.0)
        c_link = number("c_link", declare(self, "c_link", 0.0), lo=0.0)
        x0, y0 = pair("initial_position", declare(self, "initial_position", [0.1, 0.345]))
        self.markers_period_ns = sec_to_ns(1.0 / number(
            "markers_rate", declare(self, "markers_rate", 30.0), lo=0.0, allow_zero=False))
        self.diag_period_ns = sec_to_ns(number("diagnostics_period", declare(self, "diagnostics_period", 1.0),
                                               lo=0.0, allow_zero=False))
        retry = number("retry_period", declare(self, "retry_period", 0.05), lo=0.0, allow_zero=False)
        self.max_time_ns = sec_to_ns(number("max_time", declare(self, "max_time", 0.0), lo=0.0))
        self.wait_subs = number("wait_for_subscribers", declare(self, "wait_for_subscribers", 0), lo=0,
                                integer=True)
        self.p = p
        self.plant = Plant(p, 1.0 / self.rate, substeps, hold, limit if limit > 0 else None, c_motor, c_link)
        try:
            self.plant.reset_at_rest(x0, y0)
        except KinematicsError as e:
            raise ParameterError(f"parameter 'initial_position' = {[x0, y0]}: {e}") from None
        self.period_ns = sec_to_ns(1.0 / self.rate)
        self.retry_s = retry
        self.held_stamp = None
        self._announced = False
        self.k = 0
        self.held = np.zeros(2)
        self.applied = np.zeros(2)
        self.late = 0
        self.stopped = None
        self.latencies = []
        self.t_pub = None
        self.next_markers = 0
        self.next_diag = 0
        self.wall_first = None
        self.pub_clock = self.create_publisher(Clock, "/clock", QOS_CLOCK)
        self.feed_clock = own_clock_feed(self)
        self.pub_js = self.create_publisher(JointState, "joint_states", QOS_STREAM)
        self.pub_ee = self.create_publisher(PointStamped, "fivebar/end_effector", QOS_STREAM)
        self.pub_mk = self.create_publisher(MarkerArray, "fivebar/markers", QOS_STREAM)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", QOS_STREAM)
        self.create_subscription(JointState, "fivebar/joint_command",
                                 guarded(self, self.rejects, self.on_command), QOS_STREAM)
        wall = RosClock(clock_type=ClockType.STEADY_TIME)
        if self.mode == "lockstep":
            self.create_timer(retry, self.on_retry, clock=wall)
        else:
            self.create_timer(1.0 / self.rate, self.on_wall_tick, clock=wall)
        self._js = JointState()
        self._js.name = list(JOINTS)
        self._clock = Clock()
        self._ee = PointStamped()
        self._ee.header.frame_id = FRAME
        self._ready = False
        self.get_logger().info(f"harmonic drives: {self.mode} at {self.rate:g} Hz, {substeps} RK4 substeps, "
                               f"{hold}, torque limit {limit if limit > 0 else 'none'}, C0 = ({x0}, {y0}) m")
        if self.ready():
            self.publish_tick()

    @property
    def t_ns(self):
        return self.k * self.period_ns

    def publish_tick(self):
        """Clock, joint states, end effector (and markers, diagnostics when due) of t_k."""
        t_ns = self.t_ns
        set_stamp_ns(self._clock.clock, t_ns)
        o = self.plant.joint_outputs()
        y = self.plant.y
        js = self._js
        set_stamp_ns(js.header.stamp, t_ns)
        if self.p.rigid:
            spring = (float("nan"), float("nan"))
        else:
            spring = (-self.p.k * (o["q1"] + y[4] / self.p.n), -self.p.k * (o["q2"] + y[5] / self.p.n))
        js.position = [y[4], y[5], o["q1"], o["q2"], _wrap(o["psi1"] - o["q1"]), _wrap(o["psi2"] - o["q2"])]
        js.velocity = [y[6], y[7], o["qd1"], o["qd2"], o["psid1"] - o["qd1"], o["psid2"] - o["qd2"]]
        js.effort = [float(self.applied[0]), float(self.applied[1]), spring[0], spring[1], 0.0, 0.0]
        ee = self._ee
        set_stamp_ns(ee.header.stamp, t_ns)
        ee.point.x, ee.point.y, ee.point.z = float(y[0]), float(y[1]), 0.0
        if not self._announced:
            self._publish_clock()
        self._announced = False
        if self.pub_js.get_subscription_count():     # nobody listening: skip the serialisation
            self.pub_js.publish(js)
        self.pub_ee.publish(ee)
        if t_ns >= self.next_markers:
            self.next_markers = t_ns + self.markers_period_ns
            self.pub_mk.publish(self.markers(t_ns, o))
        if t_ns >= self.next_diag:
            self.next_diag = t_ns + self.diag_period_ns
            self.diagnostics(t_ns, o)

    def _publish_clock(self):
        self.t_pub = time.perf_counter()
        self.pub_clock.publish(self._clock)
        if self.feed_clock is not None:
            self.feed_clock(self._clock.clock)

    def markers(self, t_ns, o):
        A, B, C, D, E = joint_positions(self.p, float(self.plant.y[0]), float(self.plant.y[1]))
        arr = MarkerArray()
        stamp = Time()
        set_stamp_ns(stamp, t_ns)
        pts = [Point(x=float(v[0]), y=float(v[1]), z=0.0) for v in (A, B, C, D, E)]
        bars = Marker(type=Marker.LINE_STRIP, action=Marker.ADD, ns="fivebar", id=0)
        bars.points = pts
        bars.scale.x = 0.012
        bars.color = ColorRGBA(r=0.2, g=0.4, b=0.9, a=1.0)
        joints = Marker(type=Marker.SPHERE_LIST, action=Marker.ADD, ns="fivebar", id=1)
        joints.points = pts
        joints.scale.x = joints.scale.y = joints.scale.z = 0.025
        near = abs(o["kappa2"]) < 0.05
        joints.color = ColorRGBA(r=1.0, g=0.3 if near else 0.8, b=0.1, a=1.0)
        base = Marker(type=Marker.LINE_LIST, action=Marker.ADD, ns="fivebar", id=2)
        base.points = [pts[0], pts[4]]
        base.scale.x = 0.006
        base.color = ColorRGBA(r=0.4, g=0.4, b=0.4, a=1.0)
        for m in (bars, joints, base):
            m.header.frame_id = FRAME
            m.header.stamp = stamp
            m.pose.orientation.w = 1.0
        arr.markers = [bars, joints, base]
        return arr

    def latency_stats(self):
        if not self.latencies:
            return None
        a = np.array(self.latencies) * 1e6
        return {"periods": len(a), "median_us": float(np.median(a)), "p99_us": float(np.percentile(a, 99)),
                "max_us": float(a.max())}

    def diagnostics(self, t_ns, o):
        arr = DiagnosticArray()
        set_stamp_ns(arr.header.stamp, t_ns)
        st = DiagnosticStatus(name=f"{self.get_fully_qualified_name()}: harmonic drives", hardware_id="fivebar")
        st.level = DiagnosticStatus.OK
        st.message = self.stopped or f"{self.mode}, t = {t_ns * 1e-9:.3f} s"
        if self.stopped:
            st.level = DiagnosticStatus.ERROR
        elif self.plant.saturated_periods:
            st.level = DiagnosticStatus.WARN
            st.message += f", torque saturated in {self.plant.saturated_periods} periods"
        wall = time.monotonic() - self.wall_first if self.wall_first else 0.0
        vals = {"sim_time": f"{t_ns * 1e-9:.6f}",
                "real_time_factor": f"{(t_ns * 1e-9) / wall:.3f}" if wall > 0 else "nan",
                "kappa2": f"{o['kappa2']:.6g}", "assembly_mode": "left" if o["kappa2"] > 0 else "right",
                "kappa1_min": f"{min(abs(o['kappa11']), abs(o['kappa12'])):.6g}",
                "saturated_periods": str(self.plant.saturated_periods), "late_commands": str(self.late),
                "rejected": str(self.rejects.total)}
        lat = self.latency_stats()
        if lat:
            vals.update({f"latency_{k}": f"{v:.6g}" for k, v in lat.items()})
        st.values = [KeyValue(key=k, value=v) for k, v in vals.items()]
        arr.status = [st]
        self.pub_diag.publish(arr)

    def on_command(self, msg):
        try:
            stamp, tau = read_command(msg)
        except MessageError as e:
            self.rejects("command", str(e))
            return
        if self.mode == "realtime":
            if stamp > self.t_ns + self.period_ns:
                self.rejects("command from the future", f"stamp {stamp * 1e-9:.6f} s, now {self.t_ns * 1e-9:.6f} s")
                return
            self.held = np.array(tau)
            self.held_stamp = stamp
            return
        if stamp != self.t_ns:
            if stamp == self.t_ns - self.period_ns:
                return          # the answer to a re-published tick that was already served
            if stamp < self.t_ns:
                self.rejects("stale command", f"stamp {stamp * 1e-9:.6f} s, waiting for {self.t_ns * 1e-9:.6f} s")
            else:
                self.rejects("command from the future", f"stamp {stamp * 1e-9:.6f} s, waiting for {self.t_ns * 1e-9:.6f} s")
            return
        if self.stopped or (self.max_time_ns and self.t_ns >= self.max_time_ns) or not self.ready():
            return
        if self.t_pub is not None:
            self.latencies.append(time.perf_counter() - self.t_pub)
        self.advance(np.array(tau))

    def advance(self, tau):
        if self.wall_first is None:
            self.wall_first = time.monotonic()
        if self.mode == "lockstep" and not (self.max_time_ns and self.t_ns + self.period_ns >= self.max_time_ns):
            # the next tick is announced before this period is integrated: the planner and the
            # dynamics work on it meanwhile (the command cannot depend on a state not yet published)
            set_stamp_ns(self._clock.clock, self.t_ns + self.period_ns)
            self._publish_clock()
            self._announced = True
        try:
            self.plant.step(tau)
        except (PlantError, ValueError) as e:
            self.stopped = str(e)
            self.get_logger().error(f"plant stopped: {e}")
            self.diagnostics(self.t_ns, self.plant.joint_outputs())
            return
        self.wall_last = time.monotonic()
        self.applied = tau if self.plant.torque_limit is None else np.clip(tau, -self.plant.torque_limit,
                                                                             self.plant.torque_limit)
        self.k += 1
        self.publish_tick()

    def ready(self):
        """Lockstep starts once wait_for_subscribers observers follow the states."""
        if self._ready:
            return True
        self._ready = self.pub_ee.get_subscription_count() >= self.wait_subs
        if self._ready and self.wait_subs:
            self.get_logger().info(f"{self.wait_subs} observer(s) matched: starting")
        return self._ready

    def on_retry(self):
        if self.stopped or (self.max_time_ns and self.t_ns >= self.max_time_ns):
            return
        if not self.ready():
            return
        if self.t_pub is None or time.perf_counter() - self.t_pub > 0.8 * self.retry_s:
            self.next_diag = self.t_ns       # a stalled tick also refreshes the diagnostics
            self.publish_tick()

    def on_wall_tick(self):
        if self.stopped or (self.max_time_ns and self.t_ns >= self.max_time_ns) or not self.ready():
            return
        if self.held_stamp != self.t_ns and self.k > 0:
            self.late += 1
        self.advance(self.held.copy())

    def close(self):
        lat = self.latency_stats()
        if lat:
            wall = self.wall_last - self.wall_first
            self.get_logger().info(
                f"{lat['periods']} lockstep periods, clock -> command latency median {lat['median_us']:.0f} us, "
                f"p99 {lat['p99_us']:.0f} us; {self.k} periods stepped in {wall:.3f} s of wall time "
                f"({self.k / self.rate / wall:.2f}x real time)")


def main(args=None):
    sys.exit(main_for([JointSimNode], args))


if __name__ == "__main__":
    main()
