"""What joint_sim_node publishes of the drives: /clock, joint_states, fivebar/end_effector,
fivebar/markers, /diagnostics (and fivebar/joint_states_sampled where asked for), each at its own
rate (docs/interface.md). The content of each
message comes from fivebar_sim.drive_report; this is the publishers and their timing."""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from fivebar_common import cdr
from fivebar_common.ros_interface import (DRIVES_STATUS, FRAME, PASSIVE_OBSERVERS,
                                          SAMPLED_STATES_TOPIC, sec_to_ns)
from fivebar_common.ros_node import QOS_CLOCK, QOS_STATES, QOS_STREAM, sweep_of

from . import drive_report as report
from . import sensors


class DriveOutputs:
    """The node's publishers; publish(k) sends what is due at t_k (next_diag: the stamp from
    which the diagnostics are due again)."""

    def __init__(self, node, cfg):
        rate = cfg["rate"]
        self.n = node
        self.clock_every = max(1, int(round(rate / cfg["clock_rate"])))
        self.state_every = max(1, int(round(rate / cfg["state_rate"])))
        self.state_dt = self.state_every / rate
        self.markers_period_ns = sec_to_ns(1.0 / cfg["markers_rate"])
        self.diag_period_ns = sec_to_ns(cfg["diagnostics_period"])
        self.pub_clock = node.create_publisher(Clock, "/clock", QOS_CLOCK)
        ns = node.get_namespace()
        if ns != "/" and self.pub_clock.topic_name == "/clock":
            node.get_logger().warning(
                f"under the namespace {ns} the clock is still /clock, shared with every robot "
                f"in the domain: remap it for each node of this robot, -r /clock:={ns}/clock "
                "(fivebar run --namespace and the launch file do)")
        self.pub_js = node.create_publisher(JointState, "joint_states", QOS_STATES)
        self.pub_ee = node.create_publisher(PointStamped, "fivebar/end_effector", QOS_STATES)
        self.pub_mk = node.create_publisher(MarkerArray, "fivebar/markers", QOS_STREAM)
        self.pub_sampled = None
        if cfg["sampled_rate"] > 0:
            self.sampled_every = self.state_every * max(
                1, int(round(cfg["state_rate"] / cfg["sampled_rate"])))
            self.pub_sampled = node.create_publisher(JointState, SAMPLED_STATES_TOPIC,
                                                     QOS_STATES)
        self.pub_diag = node.create_publisher(DiagnosticArray, "/diagnostics", QOS_STREAM)
        self.t_pub = None
        self.next_markers = self.next_diag = 0

    def restart(self, cfg):
        """A new plant (configure): its encoders (sensors: resolution, noise) from zero, every
        output due at its first period."""
        self.readout = sensors.Readout(sensors.Sensors(
            sensors.Encoder(cfg["motor_encoder_counts"], cfg["encoder_noise"]),
            sensors.Encoder(cfg["link_encoder_counts"], cfg["encoder_noise"]),
            cfg["encoder_seed"]))
        self.t_pub = None
        self.next_markers = self.next_diag = 0
        self._js_subs, self._js_at = 0, 0.0

    def set_diagnostics_period(self, period_s, t_ns):
        self.diag_period_ns = sec_to_ns(period_s)
        self.next_diag = min(self.next_diag, t_ns + self.diag_period_ns)

    def observers(self) -> int:
        """The subscribers of fivebar/end_effector that the first period waits for (a graph
        query: asked only until it starts)."""
        infos = self.n.get_subscriptions_info_by_topic(self.pub_ee.topic_name)
        return sum(1 for i in infos if i.node_name not in PASSIVE_OBSERVERS)

    def _js_listened(self) -> bool:
        """Anyone on joint_states (nobody: the serialisation is skipped). Asked every time while
        nobody is, then once a second of wall time: the graph query costs as much as a publish."""
        now = time.monotonic()
        if not self._js_subs or now - self._js_at >= 1.0:
            self._js_subs = self.pub_js.get_subscription_count()
            self._js_at = now
        return self._js_subs > 0

    def publish(self):
        """Clock, joint states, end effector (and markers, diagnostics when due) of the node's
        t_k."""
        n = self.n
        k, t_ns, o, y = n.k, n.t_ns, n.outputs, n.y
        self.t_pub = time.monotonic()
        if (k % self.clock_every == 0 and not n.host.clock_of_its_own) or n.host.waiting(k):
            self.clock(t_ns)
        if k % self.state_every == 0:
            if self.pub_sampled is not None or self._js_listened():
                q, w = self.readout.read(t_ns, (y[4], y[5]), (o["q1"], o["q2"]),
                                         (y[6], y[7]), (o["qd1"], o["qd2"]), self.state_dt)
                js = report.joint_states(t_ns, q, w, o, n.applied)
                self.pub_js.publish(js)
                if self.pub_sampled is not None and k % self.sampled_every == 0:
                    self.pub_sampled.publish(js)
            self.pub_ee.publish(cdr.encode_point_stamped(t_ns, FRAME, float(y[0]), float(y[1])))
        if t_ns >= self.next_markers:
            self.next_markers = t_ns + self.markers_period_ns
            self.pub_mk.publish(report.linkage_markers(n.p, y[0], y[1], o["kappa2"], t_ns))
        if t_ns >= self.next_diag:
            self.next_diag = t_ns + self.diag_period_ns
            self.diagnostics()

    def clock(self, t_ns):
        self.pub_clock.publish(cdr.encode_clock(t_ns))

    def diagnostics(self):
        """The drives' status on /diagnostics (drive_report.status and values)."""
        n = self.n
        name = f"{n.get_fully_qualified_name()}: {DRIVES_STATUS}"
        host = n.host
        if host is None:
            msg = (f"{n.lifecycle}: no plant (ros2 lifecycle set "
                   f"{n.get_fully_qualified_name()} configure, then activate)")
            vals = {"mode": n.mode, "state": n.lifecycle, "lifecycle": n.lifecycle}
            self.pub_diag.publish(cdr.encode_diagnostics(
                n.t_ns, [(report.WARN, name, msg, "fivebar", vals)]))
            return
        dr = host.status()
        vals = {}
        n.foreign = n.sources.report(vals)
        t_s = n.t_ns * 1e-9
        level, msg = report.status(dr, n.stopped, n.lifecycle, n.mode, t_s, n.foreign)
        vals.update(report.values(dr, n.mode, n.rate, t_s, host.real_time_factor(), n.stopped,
                                  n.y, n.outputs, n.rejects.total, n.lifecycle, n.resets,
                                  sweep_of(n).count))
        host.diagnostic_values(vals)
        if n.k == 0 and host.wall_first is None:
            vals["waiting_for"] = n.gate.waiting_for(
                n.lifecycle, self.observers(), dr["buffered"],
                host.start_need)
        self.pub_diag.publish(cdr.encode_diagnostics(n.t_ns, [(level, name, msg, "fivebar",
                                                               vals)]))
