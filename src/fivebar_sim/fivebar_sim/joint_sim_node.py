"""joint_sim_node: the simulated harmonic drives, a lifecycle node. Owns sim time (/clock),
integrates the plant one control period at a time with the command buffered for that period, and
publishes joint states, the end-effector position, markers of the linkage and diagnostics.

This is the ROS shell: parameters, topics, services, the lifecycle and the states' publication.
The drives and the loop that steps them are its host (fivebar_sim.drive_hosts): lockstep steps
the drive in this process as soon as a period's command is buffered; realtime runs the servo
loop (buffer, drive, plant, absolute deadlines) in a process of its own (fivebar_sim.servo). The
messages' content comes from fivebar_sim.drive_report. Modes, commands, underruns, the lifecycle
(configure builds the plant at initial_position, deactivate puts the torque off and the brakes
on, ~/reset clears a latched fault): docs/interface.md.
"""
from __future__ import annotations

import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from fivebar_common import cdr
from fivebar_common.ros_interface import (FORWARD_TOPICS, FRAME, LINKS, MOTORS, PROGRESS_TOPIC,
                                          MessageError, forward_values, sec_to_ns,
                                          window_points)
from fivebar_common.ros_node import (QOS_CLOCK, QOS_STATES, QOS_STREAM, Params, Rejects, Sources,
                                     guarded, main_for, sweep_of)
from fivebar_dynamics.params import ParameterError
from fivebar_dynamics.robot_parameters import declare_drive, declare_robot

from . import drive_report as report
from . import sensors, servo
from .drive_hosts import LockstepHost, RealtimeHost
from .plant import PlantError
from .settings import SETTINGS

FIELDS = ("positions", "velocities", "effort")
# the waiting tick's re-publication while the observers are not matched yet (s of wall time): every
# re-published tick makes the planner send its horizon again
UNMATCHED_TICK_S = 0.5
HOSTS = {"lockstep": LockstepHost, "realtime": RealtimeHost}


def declare_parameters(pr: Params):
    """The drive's parameters (fivebar_sim.settings: names, units, ranges; dynamic ones)."""
    return pr.declare_all(SETTINGS)


class JointSimNode(LifecycleNode):
    def __init__(self, **kw):
        super().__init__("joint_sim_node", **kw)
        self.rejects = Rejects(self)
        self.params = Params(self, self._apply)
        self.p = declare_robot(self.params)
        self.drive_params = declare_drive(self.params)
        c = self.cfg = declare_parameters(self.params)
        self.mode = c["mode"]
        self.rate = c["rate"]
        self.period_ns = sec_to_ns(1.0 / self.rate)
        self.clock_every = max(1, int(round(self.rate / c["clock_rate"])))
        self.state_every = max(1, int(round(self.rate / c["state_rate"])))
        self.state_dt = self.state_every / self.rate
        self.markers_period_ns = sec_to_ns(1.0 / c["markers_rate"])
        self.diag_period_ns = sec_to_ns(c["diagnostics_period"])
        self.retry_s = c["retry_period"]
        self.max_time_ns = sec_to_ns(c["max_time"])
        self.host = None                # the drives and their loop, once configured
        self.lifecycle = "unconfigured"
        self.builds = 0                 # configurations so far: the loop runs on the latest
        self.teardown = False           # cleanup or shutdown asked: the loop drops the drives
        self.k = 0
        self.t_pub = None
        self.stopped = None
        self.resets = 0
        self.pub_clock = self.create_publisher(Clock, "/clock", QOS_CLOCK)
        if self.get_namespace() != "/" and self.pub_clock.topic_name == "/clock":
            self.get_logger().warning(
                f"under the namespace {self.get_namespace()} the clock is still /clock, shared "
                "with every robot in the domain: remap it for each node of this robot, -r "
                f"/clock:={self.get_namespace()}/clock (fivebar run --namespace and the launch "
                "file do)")
        self.pub_js = self.create_publisher(JointState, "joint_states", QOS_STATES)
        self.pub_ee = self.create_publisher(PointStamped, "fivebar/end_effector", QOS_STATES)
        self.pub_mk = self.create_publisher(MarkerArray, "fivebar/markers", QOS_STREAM)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", QOS_STREAM)
        self.create_subscription(JointTrajectory, "fivebar/joint_command",
                                 guarded(self, self.rejects, self.on_command), QOS_STREAM,
                                 raw=True)
        self.forward = [None, None]         # the latest forward-form command of each motor
        for i, topic in enumerate(FORWARD_TOPICS):
            self.create_subscription(Float64MultiArray, topic, guarded(
                self, self.rejects, lambda m, i=i: self.on_forward(i, m)), QOS_STREAM)
        if HOSTS[self.mode].takes_progress:
            self.create_subscription(Header, PROGRESS_TOPIC, self.on_progress, 10)
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.sources = Sources(self)
        self.sources.watch("fivebar/joint_command")
        self.sources.watch("/clock")
        self.params.arm()
        if c["autostart"]:
            self._configure_error = None
            self.trigger_configure()
            if self._configure_error is not None:
                raise ParameterError(self._configure_error)
            self.trigger_activate()

    @property
    def t_ns(self):
        return self.k * self.period_ns

    # --- lifecycle ----------------------------------------------------------------------------
    def _build(self):
        """configure: the plant at rest at initial_position, the drive on it (inactive) and its
        host (realtime: the servo process); every count from zero."""
        c = self.cfg
        plant, drive = servo.configured_drive(self.p, self.drive_params, self.rate, c)
        drive.disable()
        self.readout = sensors.Readout(sensors.Sensors(
            sensors.Encoder(c["motor_encoder_counts"], c["encoder_noise"]),
            sensors.Encoder(c["link_encoder_counts"], c["encoder_noise"]), c["encoder_seed"]))
        self.k = 0
        self.y, self.applied = plant.y.copy(), plant.applied.copy()
        self.outputs = plant.joint_outputs()
        self.stopped = None
        self.foreign = ""
        self.t_pub = None
        self.next_markers = self.next_diag = 0
        self.gate = report.StartGate(c["wait_for_subscribers"], c["start_settle"])
        self._js_subs, self._js_at = 0, 0.0
        self.host = HOSTS[self.mode](self, plant, drive)
        self.builds += 1
        proc = getattr(self.host, "proc", None)
        self.get_logger().info(report.configured_line(c, self.mode, self.rate,
                                                      self.drive_params.linear,
                                                      proc.pid if proc else None))

    def on_configure(self, state):
        if self.teardown:               # cleaned up, and configured again before the loop ran
            self._drop_drives()
        try:
            self._build()
        except ParameterError as e:
            self._configure_error = str(e)
            self.get_logger().error(f"configure failed: {e}")
            return TransitionCallbackReturn.FAILURE
        self.lifecycle = "inactive"
        return super().on_configure(state)

    def _set_lifecycle(self, state):
        self.lifecycle = state
        if self.host is not None:
            self.host.enable(state == "active")
            self.next_diag = self.t_ns

    def on_activate(self, state):
        self._set_lifecycle("active")
        self.get_logger().info(f"drives active from t = {self.t_ns * 1e-9:.6f} s: the commands "
                               f"of the periods that follow are applied")
        return super().on_activate(state)

    def on_deactivate(self, state):
        self._set_lifecycle("inactive")
        self.get_logger().warning(f"drives deactivated at t = {self.t_ns * 1e-9:.6f} s: torque "
                                  f"off, brakes on")
        return super().on_deactivate(state)

    def _end(self, lifecycle):
        """cleanup, shutdown, error: the loop drops the drives (not a callback's job)."""
        self._set_lifecycle(lifecycle)
        self.teardown = True

    def on_cleanup(self, state):
        self._end("unconfigured")
        return super().on_cleanup(state)

    def on_shutdown(self, state):
        self._end("finalized")
        return super().on_shutdown(state)

    def on_error(self, state):
        self._end("unconfigured")
        return TransitionCallbackReturn.SUCCESS

    def _drop_drives(self):
        """After cleanup or shutdown (from the loop, not a callback): the host closed (the servo
        process ended), the plant dropped."""
        self.teardown = False
        self.host.close()
        self.host = None
        self.get_logger().info(f"drives {self.lifecycle}: plant and servo loop dropped")
        self.diagnostics()

    def on_reset(self, request, response):
        """~/reset: clear a latched fault, when the drives are active and in fault."""
        dr = self.host.status() if self.host is not None else {"state": self.lifecycle}
        msg = report.reset_refusal(self.lifecycle, self.stopped, dr["state"],
                                   self.get_fully_qualified_name())
        ok = False
        if msg is None:
            self.resets += 1
            ok = self.host.reset()
            msg = (f"fault cleared ({dr['fault']}): the commands from t = "
                   f"{self.t_ns * 1e-9:.6f} s are applied" if ok else
                   "the servo loop did not take the reset within 1 s")
            self.get_logger().info(f"~/reset: {msg}")
            self.next_diag = self.t_ns
        response.success, response.message = bool(ok), msg
        return response

    def _apply(self, name, value):
        """A dynamic parameter set at run time takes effect from the next period (of the
        drives as configured now, and of those configured later)."""
        if self.host is not None:
            self.host.apply(name, value, dict(self.params.values, **{name: value}))
        if name == "diagnostics_period":
            self.diag_period_ns = sec_to_ns(value)
            if self.host is not None:
                self.next_diag = min(self.next_diag, self.t_ns + self.diag_period_ns)
        self.get_logger().info(f"parameter {name} = {value} from t = {self.t_ns * 1e-9:.6f} s")

    # --- commands ---------------------------------------------------------------------------
    def on_command(self, data):
        if self.host is None:
            self.rejects("command while unconfigured", "the drives are not configured")
            return
        try:
            stamps, v = window_points(data, MOTORS, FIELDS,
                                      self.host.drive.buffer.max_ahead + 1, optional=LINKS)
        except MessageError as e:
            self.rejects("command", str(e))
            return
        k, off = np.divmod(stamps, self.period_ns)
        if off.any():
            for t in stamps[off != 0].tolist():
                self.rejects("command off the period grid", f"stamp {t * 1e-9:.9f} s")
            keep = off == 0
            k = k[keep]
            v = {f: a[keep] for f, a in v.items()}
        self.host.put_window(k, v["positions"], v["velocities"], v["effort"])

    def on_forward(self, i, msg):
        """A forward-form command of motor i (ros_interface: FORWARD_TOPICS): with the other
        motor's latest, the command of the next period the servo loop steps (realtime; lockstep
        needs stamps)."""
        try:
            v = forward_values(msg.data)
        except MessageError as e:
            self.rejects("forward command", f"{FORWARD_TOPICS[i]}: {e}")
            return
        if self.host is None:
            self.rejects("command while unconfigured", "the drives are not configured")
            return
        if self.host.forward_refused:
            self.rejects(f"forward command in {self.mode}", self.host.forward_refused)
            return
        self.forward[i] = v
        if None not in self.forward:
            q, qd, tau = np.array(self.forward).T      # rows per field, a column per motor
            self.host.put_forward(q, qd, tau)

    def on_progress(self, msg):
        if self.host is not None:
            self.host.on_progress(msg)

    # --- the loop -----------------------------------------------------------------------------
    def done(self):
        return self.stopped is not None or (self.max_time_ns and self.t_ns >= self.max_time_ns)

    def stop(self, why):
        """The plant cannot go on: said once, in the log and the diagnostics."""
        self.stopped = why
        self.get_logger().error(why)
        self.diagnostics()

    def ready(self):
        """The first period's conditions (report.StartGate) hold. Once they have, no graph
        query: the lockstep host asks every period."""
        if self.gate.open:
            return True
        is_open, matched, opened = self.gate.update(self.lifecycle == "active",
                                                    self.pub_ee.get_subscription_count())
        need = self.gate.need
        if matched and need:
            self.get_logger().info(f"{need} observer(s) matched")
        if opened and need:
            self.publish_tick()             # the observers get the first state too
        return is_open

    def run(self, ex, keep_going):
        """The node's own loop (called by ros_node.spin): the host's loop on the drives of the
        latest configure; unconfigured, it serves callbacks only."""
        while keep_going():
            if self.host is None:
                self.idle(ex)
                continue
            build = self.builds

            def alive(build=build):
                return keep_going() and not self.teardown and self.builds == build

            self.publish_tick()
            self.host.run(ex, alive)
            if self.teardown:
                self._drop_drives()

    def idle(self, ex):
        """Stopped, at max_time or unconfigured: serve callbacks, refresh diagnostics on the
        wall clock."""
        ex.spin_once(timeout_sec=self.retry_s)
        if self.t_pub is None or time.monotonic() - self.t_pub > 1.0:
            self.t_pub = time.monotonic()
            self.diagnostics()

    def wait_tick(self, ex, timeout=None):
        """Waiting for commands: serve callbacks; re-publish the tick every retry_period (every
        UNMATCHED_TICK_S while the observers the first period waits for are not matched)."""
        ex.spin_once(timeout_sec=self.retry_s / 2 if timeout is None else timeout)
        every = self.retry_s if self.gate.matched is not None else max(self.retry_s,
                                                                       UNMATCHED_TICK_S)
        if time.monotonic() - self.t_pub > every:
            self.next_diag = self.t_ns
            self.publish_tick()

    # --- outputs ------------------------------------------------------------------------------
    def publish_tick(self):
        """The tick of the local plant's state (lockstep, and realtime before the first
        period)."""
        plant = self.host.plant
        try:
            outputs = plant.joint_outputs()
        except PlantError as e:
            self.stopped = f"plant stopped: {e}"
            self.diagnostics()
            return
        self.show(self.k, plant.y, plant.applied, outputs)

    def show(self, k, y, applied, outputs):
        """Publish the state of t_k: y (plant_kernels' layout), applied torques, outputs."""
        self.k, self.y, self.applied, self.outputs = k, y, applied, outputs
        self._publish()

    def _js_listened(self) -> bool:
        """Anyone on joint_states (nobody: the serialisation is skipped). Asked every time while
        nobody is, then once a second of wall time: the graph query costs as much as a publish."""
        now = time.monotonic()
        if not self._js_subs or now - self._js_at >= 1.0:
            self._js_subs = self.pub_js.get_subscription_count()
            self._js_at = now
        return self._js_subs > 0

    def _publish(self):
        """Clock, joint states, end effector (and markers, diagnostics when due) of t_k."""
        t_ns = self.t_ns
        o, y = self.outputs, self.y
        self.t_pub = time.monotonic()
        if self.k % self.clock_every == 0 or self.host.waiting(self.k):
            self.pub_clock.publish(cdr.encode_clock(t_ns))
        if self.k % self.state_every:
            pass
        elif self._js_listened():
            q, w = self.readout.read(t_ns, (y[4], y[5]), (o["q1"], o["q2"]), (y[6], y[7]),
                                     (o["qd1"], o["qd2"]), self.state_dt)
            self.pub_js.publish(report.joint_states(t_ns, q, w, o, self.applied))
        if self.k % self.state_every == 0:
            self.pub_ee.publish(cdr.encode_point_stamped(t_ns, FRAME, float(y[0]), float(y[1])))
        if t_ns >= self.next_markers:
            self.next_markers = t_ns + self.markers_period_ns
            self.pub_mk.publish(report.linkage_markers(self.p, y[0], y[1], o["kappa2"], t_ns))
        if t_ns >= self.next_diag:
            self.next_diag = t_ns + self.diag_period_ns
            self.diagnostics()

    def diagnostics(self):
        name = f"{self.get_fully_qualified_name()}: harmonic drives"
        host = self.host
        if host is None:
            msg = (f"{self.lifecycle}: no plant (ros2 lifecycle set "
                   f"{self.get_fully_qualified_name()} configure, then activate)")
            vals = {"mode": self.mode, "state": self.lifecycle, "lifecycle": self.lifecycle}
            self.pub_diag.publish(cdr.encode_diagnostics(
                self.t_ns, [(report.WARN, name, msg, "fivebar", vals)]))
            return
        dr = host.status()
        vals = {}
        self.foreign = self.sources.report(vals)
        t_s = self.t_ns * 1e-9
        level, msg = report.status(dr, self.stopped, self.lifecycle, self.mode, t_s, self.foreign)
        vals.update(report.values(dr, self.mode, self.rate, t_s, host.real_time_factor(),
                                  self.stopped, self.y, self.outputs, self.rejects.total,
                                  self.lifecycle, self.resets, sweep_of(self).count))
        host.diagnostic_values(vals)
        if self.k == 0 and host.wall_first is None:
            vals["waiting_for"] = self.gate.waiting_for(
                self.lifecycle, self.pub_ee.get_subscription_count(), dr["buffered"],
                host.start_need)
        self.pub_diag.publish(cdr.encode_diagnostics(self.t_ns, [(level, name, msg, "fivebar",
                                                                  vals)]))

    def close(self):
        host = self.host
        if host is not None:
            host.close()
        self.diagnostics()          # the final counts, for whoever watches the run
        line = report.run_line(self.k, host) if host is not None else None
        if line:
            self.get_logger().info(line)


def main(args=None):
    sys.exit(main_for([JointSimNode], args))


if __name__ == "__main__":
    main()
