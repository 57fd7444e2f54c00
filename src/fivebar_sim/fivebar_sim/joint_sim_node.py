"""joint_sim_node: the simulated harmonic drives. Owns sim time (/clock), integrates the plant
one control period at a time with the command buffered for that period, publishes joint states,
the end-effector position, markers of the linkage and diagnostics.

Commands arrive ahead of time as windows (fivebar/joint_command, trajectory_msgs/JointTrajectory)
and are buffered by stamp; each drive applies tau = tau_ff + kp (q_ref - q_a) + kd (qd_ref - qd_a)
from its own state (fivebar_sim.plant, fivebar_sim.drive).

/clock is published every 1/clock_rate of sim time and whenever the drives wait for a command,
joint states and the end effector every 1/state_rate (every message carries its own stamp;
clock_rate = state_rate = rate gives all of them every period).

Modes. lockstep: period k is integrated as soon as its command is buffered, waiting only when the
buffer is empty (the tick is re-published every retry_period of wall time while it waits), so a
run is deterministic and as fast as the pipeline allows. realtime: period k starts at the
absolute deadline t0 + k / rate on the monotonic clock (no drift; after a stall the loop catches
up and counts overruns); it starts once start_buffer seconds of commands are buffered. A period
without a command is an underrun: the last command is held for at most underrun_hold periods, then
the drives stop safely (torque off, brakes on, an ERROR diagnostic, a latched fault).

In realtime the servo loop (buffer, drive, plant, deadlines) runs in a process of its own
(fivebar_sim.servo) and this node is its host interface: it forwards the commands and publishes
the states the loop writes, so that no DDS call or callback here can delay a period.

Managed drives (a lifecycle node; autostart: configure and activate at start). configure builds
the plant at initial_position, the drive and, in realtime, the servo process; activate applies
the commands (the first period waits for it); deactivate puts the torque off and the brakes on at
once, mid-motion too, while time goes on (lockstep: at the pace of the commands, which are taken
and dropped); cleanup and shutdown end the servo process and drop the plant (a new configure
starts again at t = 0, as a restart). A latched fault is cleared by deactivate then activate, or
by the `~/reset` service (std_srvs/Trigger), which checks the state first. After a clear, or an
activate, the drive applies the commands of the periods that follow: the plan's, wherever the
robot is.
"""
from __future__ import annotations

import math
import subprocess
import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from fivebar_common import cdr
from fivebar_common.ros_interface import (FORWARD_TOPICS, FRAME, JOINTS, LINKS, MOTORS,
                                          PROGRESS_TOPIC, MessageError, forward_values,
                                          sec_to_ns, window_points)
from fivebar_common.ros_node import (QOS_CLOCK, QOS_STATES, QOS_STREAM, Params, Rejects, Sources,
                                     guarded, main_for, sweep_of)
from fivebar_dynamics.kinematics import KinematicsError, joint_positions, mode_of
from fivebar_dynamics.params import ParameterError
from fivebar_dynamics.robot_parameters import declare_drive, declare_robot

from . import sensors, servo
from .drive import Command, LatenessStats
from .plant import PlantError
from .plant_kernels import N_STATE, OUT_NAMES
from .settings import SETTINGS

FIELDS = ("positions", "velocities", "effort")
# the waiting tick's re-publication while the observers are not matched yet (s of wall time): every
# re-published tick makes the planner send its horizon again
UNMATCHED_TICK_S = 0.5
# lockstep: a recorder this many states behind is waited for (half the writers' history,
# QOS_STATES: a reader lagging that far loses nothing), checked every READER_CHECK periods
READER_LAG_MAX = 10000
READER_CHECK = 100
POLL_S = 0.001              # realtime: the node takes the servo loop's new states this often


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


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
        self.plant = self.drive = self.link = self.proc = None
        self.lifecycle = "unconfigured"
        self.builds = 0                 # configurations so far: the loop runs on the latest
        self.teardown = False           # cleanup or shutdown asked: the loop drops the drives
        self.k = 0
        self.t_pub = None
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
        if self.mode == "lockstep":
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

    def _build(self):
        """configure: the plant at rest at initial_position, the drive on it (inactive), and in
        realtime the servo process; every count from zero."""
        c = self.cfg
        self.plant, self.drive, self.start_periods = self._make_drives(c)
        self.drive.disable()
        self.readout = sensors.Readout(sensors.Sensors(
            sensors.Encoder(c["motor_encoder_counts"], c["encoder_noise"]),
            sensors.Encoder(c["link_encoder_counts"], c["encoder_noise"]), c["encoder_seed"]))
        self.y = self.plant.y.copy()
        self.applied = self.plant.applied.copy()
        self.outputs = self.plant.joint_outputs()
        self.k = 0
        self.stopped = None
        self.stalls = 0
        self.late = 0
        self.duplicates = 0
        self.conflicts = 0
        self.resets = 0
        self.foreign = ""
        self.stalled = None
        self.latency = LatenessStats()
        self.wall_first = None
        self.wall_last = None
        self.t_pub = None
        self.next_markers = 0
        self.next_diag = 0
        self._ready = False
        self._matched = None
        self.link = self.proc = None
        self._js_subs, self._js_at = 0, 0.0
        self.readers = {}               # recorder name -> stamp of the last state it took
        self.waiting_readers = False
        self.reader_waits_given_up = 0
        self.servo_seen = {"text_seq": 0, "state": servo.WAITING, "lost": 0,
                           **{r: 0 for r in servo.REASONS}}
        if self.mode == "realtime":
            self._start_servo()
        self.builds += 1
        limit = c["torque_limit"]
        self.get_logger().info(
            f"harmonic drives: {self.mode} at {self.rate:g} Hz, {c['substeps']} RK4 substeps, "
            f"{c['hold']}, servo kp {list(c['kp'])} kd {list(c['kd'])} kp_link "
            f"{list(c['kp_link'])} kd_link {list(c['kd_link'])} ({c['servo_update']}), "
            f"drives {'linear springs' if self.drive_params.linear else 'with effects'}, "
            f"torque limit {limit if limit > 0 else 'none'}, "
            f"C0 = ({c['initial_position'][0]}, {c['initial_position'][1]}) m"
            + (f", servo loop in process {self.proc.pid}" if self.proc else ""))

    # --- lifecycle ----------------------------------------------------------------------------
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

    def _set_enabled(self, on: bool):
        self.lifecycle = "active" if on else "inactive"
        if self.link is not None:
            self._write_ctl()
        elif on:
            self.drive.enable()
        else:
            self.drive.disable()
        self.next_diag = self.t_ns

    def on_activate(self, state):
        self._set_enabled(True)
        self.get_logger().info(f"drives active from t = {self.t_ns * 1e-9:.6f} s: the commands "
                               f"of the periods that follow are applied")
        return super().on_activate(state)

    def on_deactivate(self, state):
        self._set_enabled(False)
        self.get_logger().warning(f"drives deactivated at t = {self.t_ns * 1e-9:.6f} s: torque "
                                  f"off, brakes on")
        return super().on_deactivate(state)

    def _ask_teardown(self, what):
        self.lifecycle = what
        self.teardown = True
        if self.drive is not None and self.link is None:
            self.drive.disable()
        elif self.link is not None:
            self._write_ctl()

    def on_cleanup(self, state):
        self._ask_teardown("unconfigured")
        return super().on_cleanup(state)

    def on_shutdown(self, state):
        self._ask_teardown("finalized")
        return super().on_shutdown(state)

    def on_error(self, state):
        self._ask_teardown("unconfigured")
        return TransitionCallbackReturn.SUCCESS

    def _drop_drives(self):
        """After cleanup or shutdown (from the loop, not a callback): the servo process ended,
        the plant dropped."""
        self.teardown = False
        self._end_servo()
        self.plant = self.drive = None
        self.get_logger().info(f"drives {self.lifecycle}: plant and servo loop dropped")
        self.diagnostics()

    def on_reset(self, request, response):
        """~/reset: clear a latched fault, when the drives are active and in fault."""
        dr = self.drive_status() if self.drive is not None else {"state": self.lifecycle}
        if self.lifecycle != "active":
            response.success = False
            response.message = (f"the drives are {self.lifecycle}: nothing to reset (activate "
                                f"them: ros2 lifecycle set {self.get_fully_qualified_name()} "
                                f"activate)")
        elif self.stopped:
            response.success = False
            response.message = (f"{self.stopped}: the plant cannot go on; cleanup and "
                                f"configure start it again")
        elif dr["state"] != "fault":
            response.success = False
            response.message = f"no fault to clear: the drives are {dr['state']}"
        else:
            why = dr["fault"]
            self.resets += 1
            if self.link is not None:
                self.link.set_ctl(reset=self.resets)
                self._write_ctl()
                end = time.monotonic() + 1.0
                while self.link.get("state") == servo.FAULT and time.monotonic() < end:
                    time.sleep(0.001)
                ok = self.link.get("state") != servo.FAULT
            else:
                ok = self.drive.enable()
            response.success = bool(ok)
            response.message = (f"fault cleared ({why}): the commands from t = "
                                f"{self.t_ns * 1e-9:.6f} s are applied" if ok else
                                "the servo loop did not take the reset within 1 s")
            self.get_logger().info(f"~/reset: {response.message}")
            self.next_diag = self.t_ns
        return response

    def _make_drives(self, c):
        """The plant at rest at initial_position, the drive (servo, command buffer) on it, and
        the periods of commands the realtime loop waits for before it starts."""
        try:
            plant, drive = servo.make_drive(self.p, self.drive_params, self.rate, c)
        except KinematicsError as e:            # a ValueError too: first
            raise ParameterError(f"parameter 'initial_position' = "
                                 f"{list(c['initial_position'])}: {e}") from None
        except ValueError as e:
            raise ParameterError(f"parameters 'drive.*': {e}") from None
        start_periods = max(1, int(round(c["start_buffer"] * self.rate)))
        if start_periods > drive.buffer.max_ahead:
            raise ParameterError(f"parameter 'start_buffer' = {c['start_buffer']!r} is invalid: "
                                 f"must be <= command_horizon_max = "
                                 f"{c['command_horizon_max']!r} s")
        return plant, drive, start_periods

    def _start_servo(self):
        """Realtime: the servo loop's process, on the same parameters as the local plant."""
        self.link = servo.ServoLink.create()
        self._write_ctl()
        c = self.cfg
        self.proc = servo.start(self.link, dict(
            robot=self.p, drive=self.drive_params, rate=self.rate, period_ns=self.period_ns,
            params=dict(c),
            start_periods=self.start_periods, priority=c["realtime_priority"],
            spin_ns=min(sec_to_ns(c["spin_margin"]), self.period_ns),
            max_periods=self.max_time_ns // self.period_ns if self.max_time_ns else 0))

    def _write_ctl(self, **override):
        v = dict(self.params.values, **override)
        self.link.set_ctl(kp1=v["kp"][0], kp2=v["kp"][1], kd1=v["kd"][0], kd2=v["kd"][1],
                          kpl1=v["kp_link"][0], kpl2=v["kp_link"][1], kdl1=v["kd_link"][0],
                          kdl2=v["kd_link"][1], torque_limit=v["torque_limit"],
                          underrun_hold=v["underrun_hold"],
                          enable=float(self.lifecycle == "active"))
        self.link.set_ctl(gen=self.link.ctl[self.link.c["gen"]] + 1)

    def _apply(self, name, value):
        """A dynamic parameter set at run time takes effect from the next period (of the
        drives as configured now, and of those configured later)."""
        gains = ("kp", "kd", "kp_link", "kd_link")
        if self.plant is None:
            pass
        elif self.link is not None and name in gains + ("torque_limit", "underrun_hold"):
            self._write_ctl(**{name: value})
        elif name in gains:
            g = {k: (value if k == name else self.params.values[k]) for k in gains}
            self.plant.set_gains(g["kp"], g["kd"], g["kp_link"], g["kd_link"])
        elif name == "torque_limit":
            self.plant.set_torque_limit(value if value > 0 else None)
        elif name == "underrun_hold":
            self.drive.underrun_hold = value
        if name == "diagnostics_period":
            self.diag_period_ns = sec_to_ns(value)
            if self.plant is not None:
                self.next_diag = min(self.next_diag, self.t_ns + self.diag_period_ns)
        self.get_logger().info(f"parameter {name} = {value} from t = {self.t_ns * 1e-9:.6f} s")

    @property
    def t_ns(self):
        return self.k * self.period_ns

    # --- commands ---------------------------------------------------------------------------
    def on_command(self, data):
        if self.drive is None:
            self.rejects("command while unconfigured", "the drives are not configured")
            return
        try:
            stamps, v = window_points(data, MOTORS, FIELDS, self.drive.buffer.max_ahead + 1,
                                      optional=LINKS)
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
        if self.link is not None:
            rows = servo.command_rows(k, v["positions"], v["velocities"], v["effort"])
            taken = self.link.put_commands(rows, (self.k, self.k + self.drive.buffer.max_ahead))
            if taken < len(rows):
                self.rejects("servo inbox full", f"{len(rows) - taken} command(s) dropped")
            return
        q, qd, tau = v["positions"].tolist(), v["velocities"].tolist(), v["effort"].tolist()
        link = len(q[0]) == 4 if q else False
        for i, ki in enumerate(k.tolist()):
            cmd = (Command(tuple(q[i][:2]), tuple(qd[i][:2]), tuple(tau[i][:2]), tuple(q[i][2:]),
                           tuple(qd[i][2:])) if link else
                   Command(tuple(q[i]), tuple(qd[i]), tuple(tau[i])))
            why = self.drive.buffer.insert(ki, cmd, self.k)
            if why == "duplicate":
                self.duplicates += 1
            elif why == "conflict":
                self.conflicts += 1
            elif why is not None:
                if why == "late":
                    self.late += 1
                self.rejects(f"{why} command",
                             f"stamp {ki * self.period_ns * 1e-9:.6f} s, "
                             f"now {self.t_ns * 1e-9:.6f} s")

    def on_forward(self, i, msg):
        """A forward-form command of motor i (ros_interface: FORWARD_TOPICS): with the other
        motor's latest, the command of the next period the servo loop steps (realtime; lockstep
        needs stamps)."""
        try:
            v = forward_values(msg.data)
        except MessageError as e:
            self.rejects("forward command", f"{FORWARD_TOPICS[i]}: {e}")
            return
        if self.drive is None:
            self.rejects("command while unconfigured", "the drives are not configured")
            return
        if self.link is None:
            self.rejects("forward command in lockstep", "unstamped commands need mode realtime "
                         "(lockstep steps a period when its stamped command is buffered)")
            return
        self.forward[i] = v
        if None in self.forward:
            return
        q, qd, tau = np.array(self.forward).T          # rows per field, a column per motor
        rows = servo.command_rows([servo.UNSTAMPED], q[None], qd[None], tau[None])
        if not self.link.put_latest(rows):
            self.rejects("servo inbox full", "a forward command dropped")

    # --- the loop -----------------------------------------------------------------------------
    def done(self):
        return self.stopped is not None or (self.max_time_ns and self.t_ns >= self.max_time_ns)

    def ready(self):
        """The first period waits for wait_for_subscribers observers of the states, then for
        start_settle of wall time (the tick repeated meanwhile, so the command streams, re-sent,
        reach observers whose readers the publishers have only just matched)."""
        if self._ready:
            return True
        if self.lifecycle != "active":
            return False
        need = self.cfg["wait_for_subscribers"]
        if self._matched is None and self.pub_ee.get_subscription_count() >= need:
            self._matched = time.monotonic()
            if need:
                self.get_logger().info(f"{need} observer(s) matched")
        if self._matched is not None and (not need or time.monotonic() - self._matched
                                          >= self.cfg["start_settle"]):
            self._ready = True
            if need:
                self.publish_tick()             # the observers get the first state too
        return self._ready

    def run(self, ex, keep_going):
        """The node's own loop (called by ros_node.spin): drives the executor between periods,
        on the drives of the latest configure; unconfigured, it serves callbacks only."""
        while keep_going():
            if self.plant is None:
                ex.spin_once(timeout_sec=self.retry_s)
                if self.t_pub is None or time.monotonic() - self.t_pub > 1.0:
                    self.t_pub = time.monotonic()
                    self.diagnostics()
                continue
            build = self.builds

            def alive(build=build):
                return keep_going() and not self.teardown and self.builds == build

            self.publish_tick()
            if self.mode == "realtime":
                self._run_realtime(ex, alive)
            else:
                self._run_lockstep(ex, alive)
            if self.teardown:
                self._drop_drives()

    def _idle(self, ex):
        """Stopped or at max_time: serve callbacks, refresh diagnostics on the wall clock."""
        ex.spin_once(timeout_sec=self.retry_s)
        if self.t_pub is None or time.monotonic() - self.t_pub > 1.0:
            self.t_pub = time.monotonic()
            self.diagnostics()

    def _wait_tick(self, ex, timeout=None):
        """Waiting for commands: serve callbacks; re-publish the tick every retry_period (every
        UNMATCHED_TICK_S while the observers the first period waits for are not matched)."""
        ex.spin_once(timeout_sec=self.retry_s / 2 if timeout is None else timeout)
        every = self.retry_s if self._matched is not None else max(self.retry_s, UNMATCHED_TICK_S)
        if time.monotonic() - self.t_pub > every:
            self.next_diag = self.t_ns
            self.publish_tick()

    def _lockstep_ready(self):
        """Period k can be stepped: its command is buffered and, when the drives' servo acts,
        the next one too (the reference inside the period runs to the next command's; without
        it the reference would be extrapolated, and the run would depend on arrival times)."""
        buf = self.drive.buffer
        return buf.peek(self.k) is not None and (not self.plant.servo_on
                                                 or buf.peek(self.k + 1) is not None)

    def _run_lockstep(self, ex, keep_going):
        waiting_since = None
        while keep_going():
            if self.done():
                self._idle(ex)
                continue
            if self.ready() and self._lockstep_ready():
                if waiting_since is not None and self.wall_first is not None:
                    self.latency.add(time.monotonic_ns() - waiting_since, 1 << 62)
                waiting_since = None
                if self.stalled:
                    self.get_logger().info(f"lockstep resumed at t = {self.t_ns * 1e-9:.6f} s")
                    self.stalled = None
                self.step_period()
                if self.k % READER_CHECK == 0:
                    self._await_readers(ex, keep_going)
                if self.k % 8 == 0 or self.drive.buffer.peek(self.k + 8) is None:
                    ex.spin_once(timeout_sec=0.0)      # take what arrived (commands, parameters)
                continue
            if waiting_since is None:
                waiting_since = time.monotonic_ns()
            self._wait_tick(ex)
            waited = (time.monotonic_ns() - waiting_since) * 1e-9
            too_long = waited > self.cfg["stall_timeout"]
            if (self.wall_first is not None and not self.stalled and too_long
                    and not self._lockstep_ready()):
                self.stalls += 1
                missing = self.k if self.drive.buffer.peek(self.k) is None else self.k + 1
                self.stalled = (f"lockstep stalled: no command for t = "
                                f"{missing * self.period_ns * 1e-9:.6f} s "
                                f"for {waited:.1f} s of wall time")
                self.get_logger().error(self.stalled)
                self.next_diag = self.t_ns
                self.publish_tick()

    def _run_realtime(self, ex, keep_going):
        """The servo process keeps the deadlines; here: its start, its states published, its
        reports logged."""
        link = self.link
        while keep_going() and not link.started():
            if self.ready():
                link.set_ctl(go=1)
            self._wait_tick(ex, POLL_S * 5)
            self._servo_reports()
            if self.stopped:
                break
        if link.started():
            self.wall_first = link.get("wall_first") * 1e-9
            self.get_logger().info(f"first period at t = 0.000000 s: the servo clock runs "
                                   f"({int(link.get('ahead'))} periods of commands buffered)")
        while keep_going():
            if self.done():
                self._servo_reports()
                self._idle(ex)
                continue
            ex.spin_once(timeout_sec=POLL_S)
            self._take_states()
            self._servo_reports()

    def _take_states(self):
        """Publish the ticks of the states the servo loop has written since the last call."""
        rows, lost = self.link.read_states(self.k + 1)
        if lost:
            self.servo_seen["lost"] += lost
            self.rejects("servo states overwritten before publication", f"{lost} period(s)")
        for row in rows:
            self.k = int(row[servo.ROW_K])
            self.y = row[servo.ROW_Y:servo.ROW_Y + N_STATE]
            self.applied = row[servo.ROW_APPLIED:servo.ROW_APPLIED + 2]
            self.outputs = dict(zip(OUT_NAMES, row[servo.ROW_OUT:].tolist()))
            self._publish()
        if len(rows):
            self.wall_last = self.link.get("wall_last") * 1e-9

    def _servo_reports(self):
        """Log what the servo loop says (priority, faults), count its rejections, notice its
        end."""
        link, seen = self.link, self.servo_seen
        seq = int(link.get("text_seq"))
        state = int(link.get("state"))
        text = link.text_message() if seq != seen["text_seq"] else None
        seen["text_seq"] = seq
        if state != seen["state"]:
            seen["state"] = state
            if state == servo.FAULT:
                self._take_states()
                self.get_logger().error(f"{link.text_message()}: torque off, brakes on")
                text = None
                self.next_diag = self.t_ns
            elif state == servo.STOPPED:
                self._take_states()
                self.stopped = link.text_message()
                self.get_logger().error(self.stopped)
                text = None
                self.diagnostics()
        if text:
            log = self.get_logger()
            (log.warning if text.startswith("warning") else log.info)(text)
        for r in servo.REASONS:
            n = int(link.get(r))
            if n > seen[r]:
                if r != "duplicate":
                    kk = int(link.get("last_reject_k"))
                    self.rejects(f"{'too far ahead' if r == 'too_far' else r} command",
                                 f"stamp {kk * self.period_ns * 1e-9:.6f} s, "
                                 f"now {self.t_ns * 1e-9:.6f} s", n - seen[r])
                seen[r] = n
        if self.proc.poll() is not None and self.stopped is None:
            self.stopped = f"servo process exited with status {self.proc.returncode}"
            self.get_logger().error(self.stopped)
            self.diagnostics()

    def on_progress(self, msg):
        """A recorder's report of how far it has taken the sim's streams (PROGRESS_STREAMS)."""
        if msg.frame_id in self.readers or len(self.readers) < 16:
            self.readers[msg.frame_id] = msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec

    def _reader_lag(self) -> int:
        """States the slowest recorder is behind the drives (0 without one)."""
        if not self.readers:
            return 0
        return (self.t_ns - min(self.readers.values())) // (self.period_ns * self.state_every)

    def _await_readers(self, ex, keep_going):
        """Lockstep: a recorder more than READER_LAG_MAX states behind is waited for until it is
        within half of that (the writers keep 20000: it then loses nothing), at most
        reader_wait_max of wall time; a stall of the recorder (SIGSTOP) pauses the run."""
        limit = self.cfg["reader_wait_max"]
        if limit <= 0 or self._reader_lag() <= READER_LAG_MAX:
            return
        started = time.monotonic()
        self.waiting_readers = True
        self.get_logger().warning(f"lockstep waits at t = {self.t_ns * 1e-9:.6f} s: a recorder is "
                                  f"{self._reader_lag()} states behind")
        self.diagnostics()
        while keep_going() and self._reader_lag() > READER_LAG_MAX // 2:
            ex.spin_once(timeout_sec=0.01)
            if time.monotonic() - started > limit:
                self.reader_waits_given_up += 1
                self.get_logger().error(f"a recorder took no state for {limit:g} s: going on "
                                        f"without it (it will miss states)")
                self.readers.clear()
                break
        else:
            self.get_logger().info(f"the recorder caught up after "
                                   f"{time.monotonic() - started:.1f} s")
        self.waiting_readers = False

    def step_period(self):
        """Lockstep: integrate period k with the drive, then publish the tick of t_(k+1)."""
        if self.wall_first is None:
            self.wall_first = time.monotonic()
        before = self.drive.state
        try:
            self.drive.step(self.k)
        except PlantError as e:
            self.stopped = f"plant stopped: {e}"
            self.get_logger().error(self.stopped)
            self.diagnostics()
            return
        if self.drive.state == "fault" and before != "fault":
            self.get_logger().error(f"{self.drive.fault}: torque off, brakes on")
            self.next_diag = self.t_ns
        self.wall_last = time.monotonic()
        self.k += 1
        self.publish_tick()

    # --- outputs ------------------------------------------------------------------------------
    def publish_tick(self):
        """The tick of the local plant's state (lockstep, and realtime before the first
        period)."""
        try:
            self.outputs = self.plant.joint_outputs()
        except PlantError as e:
            self.stopped = f"plant stopped: {e}"
            self.diagnostics()
            return
        self.y = self.plant.y
        self.applied = self.plant.applied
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
        waiting = self.link is None and self.drive.buffer.peek(self.k) is None
        if self.k % self.clock_every == 0 or waiting:
            self.pub_clock.publish(cdr.encode_clock(t_ns))
        if self.k % self.state_every:
            pass
        elif self._js_listened():
            q, w = self.readout.read(t_ns, (y[4], y[5]), (o["q1"], o["q2"]), (y[6], y[7]),
                                     (o["qd1"], o["qd2"]), self.state_dt)
            self.pub_js.publish(cdr.encode_joint_state(
                t_ns, JOINTS,
                (q[0], q[1], q[2], q[3], _wrap(o["psi1"] - o["q1"]),
                 _wrap(o["psi2"] - o["q2"])),
                (w[0], w[1], w[2], w[3], o["psid1"] - o["qd1"], o["psid2"] - o["qd2"]),
                (self.applied[0], self.applied[1], o["spring1"], o["spring2"], 0.0, 0.0)))
        if self.k % self.state_every == 0:
            self.pub_ee.publish(cdr.encode_point_stamped(t_ns, FRAME, float(y[0]), float(y[1])))
        if t_ns >= self.next_markers:
            self.next_markers = t_ns + self.markers_period_ns
            self.pub_mk.publish(self.markers(t_ns))
        if t_ns >= self.next_diag:
            self.next_diag = t_ns + self.diag_period_ns
            self.diagnostics()

    def markers(self, t_ns) -> bytes:
        """The linkage as a visualization_msgs/MarkerArray (CDR): the bars A-B-C-D-E (line strip),
        the joints (spheres, red near a type 2 singularity) and the base A-E."""
        pts = np.zeros((5, 3))
        pts[:, :2] = joint_positions(self.p, float(self.y[0]), float(self.y[1]))
        near = abs(self.outputs["kappa2"]) < 0.05
        common = dict(stamp_ns=t_ns, frame_id=FRAME, ns="fivebar", action=Marker.ADD,
                      pose=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0))
        return cdr.encode_marker_array([
            dict(common, id=0, type=Marker.LINE_STRIP, scale=(0.012, 0.0, 0.0),
                 color=(0.2, 0.4, 0.9, 1.0), points=pts),
            dict(common, id=1, type=Marker.SPHERE_LIST, scale=(0.025, 0.025, 0.025),
                 color=(1.0, 0.3 if near else 0.8, 0.1, 1.0), points=pts),
            dict(common, id=2, type=Marker.LINE_LIST, scale=(0.006, 0.0, 0.0),
                 color=(0.4, 0.4, 0.4, 1.0), points=pts[[0, 4]])])

    def real_time_factor(self):
        """Sim time over wall time from the first period's start to the end of the last one
        stepped (realtime: the servo loop's own count and clock)."""
        k, last = self.k, self.wall_last
        if self.link is not None and self.link.started():
            k, last = int(self.link.get("k")), self.link.get("wall_last") * 1e-9
        if self.wall_first is None or last is None or last <= self.wall_first:
            return math.nan
        return (k - 1) * self.period_ns * 1e-9 / (last - self.wall_first)

    def drive_status(self) -> dict:
        """The drives' state and counts, from the local drive (lockstep) or the servo loop (with
        its period lateness)."""
        if self.link is None:
            dr = self.drive
            return dict(state=dr.state, fault=dr.fault, underruns=dr.underruns, faults=dr.faults,
                        saturated=self.plant.saturated_periods, late=self.late,
                        duplicates=self.duplicates, conflicts=self.conflicts,
                        buffered=dr.buffer.ahead(self.k), lateness=None)
        g = self.link.get
        state = servo.STATE_NAMES[int(g("state"))]
        if g("enabled") < 0.5 and state != "stopped":
            state = "inactive"
        return dict(state=state, fault=self.link.text_message() if state == "fault" else None,
                    underruns=int(g("underruns")), faults=int(g("faults")),
                    saturated=int(g("saturated")), late=int(g("late")),
                    duplicates=int(g("duplicate")), conflicts=int(g("conflict")),
                    buffered=int(g("ahead")), lateness=self.link.lateness())

    def status(self, dr):
        """(level, message) of the drives."""
        if self.stopped:
            return DiagnosticStatus.ERROR, self.stopped
        if dr["state"] == "fault":
            return DiagnosticStatus.ERROR, f"fault: {dr['fault']}; torque off, brakes on"
        if dr["state"] == "inactive":
            return DiagnosticStatus.WARN, (f"inactive ({self.lifecycle}): torque off, brakes on, "
                                           f"t = {self.t_ns * 1e-9:.3f} s")
        if self.stalled:
            return DiagnosticStatus.ERROR, self.stalled
        msg = f"{self.mode}, t = {self.t_ns * 1e-9:.3f} s"
        if self.foreign:
            return DiagnosticStatus.WARN, msg + f", {self.foreign}"
        if dr["conflicts"]:
            return DiagnosticStatus.WARN, msg + (f", {dr['conflicts']} conflicting "
                                                 f"command(s): two commands for the "
                                                 f"same period (a second source?)")
        if dr["underruns"]:
            return DiagnosticStatus.WARN, msg + f", {dr['underruns']} command underrun(s)"
        if dr["saturated"]:
            return (DiagnosticStatus.WARN,
                    msg + f", torque saturated in {dr['saturated']} periods")
        return DiagnosticStatus.OK, msg

    def _waiting_for(self) -> str:
        """What the first period still waits for (so that a run that never starts says why)."""
        need = self.cfg["wait_for_subscribers"]
        if self.lifecycle != "active":
            return f"activation (the drives are {self.lifecycle})"
        if self._matched is None:
            return (f"observers: {self.pub_ee.get_subscription_count()} "
                    f"of {need} matched on fivebar/end_effector")
        if not self._ready:
            return "the start_settle after the observers matched"
        need_cmds = self.start_periods if self.mode == "realtime" else 1
        return (f"commands: {self.drive_status()['buffered']} of {need_cmds} period(s) "
                f"buffered")

    def diagnostics(self):
        st = DiagnosticStatus(name=f"{self.get_fully_qualified_name()}: harmonic drives",
                              hardware_id="fivebar")
        if self.plant is None:
            st.level = DiagnosticStatus.WARN
            st.message = (f"{self.lifecycle}: no plant (ros2 lifecycle set "
                          f"{self.get_fully_qualified_name()} configure, then activate)")
            vals = {"mode": self.mode, "state": self.lifecycle, "lifecycle": self.lifecycle}
            self.pub_diag.publish(cdr.encode_diagnostics(
                self.t_ns, [(st.level, st.name, st.message, st.hardware_id, vals)]))
            return
        o = self.outputs
        dr = self.drive_status()
        vals = {}
        self.foreign = self.sources.report(vals)
        st.level, st.message = self.status(dr)
        vals.update({
            "mode": self.mode, "rate": f"{self.rate:g}", "sim_time": f"{self.t_ns * 1e-9:.6f}",
            "real_time_factor": f"{self.real_time_factor():.5f}",
            "state": "stopped" if self.stopped else dr["state"], "kappa2": f"{o['kappa2']:.6g}",
            "c_x": f"{self.y[0]:.9f}", "c_y": f"{self.y[1]:.9f}",
            "assembly_mode": mode_of(o["kappa2"]),
            "kappa1_min": f"{min(abs(o['kappa11']), abs(o['kappa12'])):.6g}",
            "saturated_periods": str(dr["saturated"]), "underruns": str(dr["underruns"]),
            "late_commands": str(dr["late"]), "duplicate_commands": str(dr["duplicates"]),
            "faults": str(dr["faults"]), "stalls": str(self.stalls),
            "buffered_periods": str(dr["buffered"]),
            "rejected": str(self.rejects.total), "conflicting_commands": str(dr["conflicts"]),
            "lifecycle": self.lifecycle, "resets": str(self.resets),
            "swept_messages": str(sweep_of(self).count)})
        if self.link is not None:
            vals["servo_pid"] = str(self.proc.pid)
            vals["states_lost"] = str(self.servo_seen["lost"])
            vals["forward_commands"] = str(int(self.link.get("unstamped")))
        if self.k == 0 and self.wall_first is None:
            vals["waiting_for"] = self._waiting_for()
        elif self.waiting_readers:
            vals["waiting_for"] = f"a recorder, {self._reader_lag()} states behind"
        if self.link is None:
            vals["reader_waits_given_up"] = str(self.reader_waits_given_up)
        for key, stats in (("period_lateness", dr["lateness"]), ("wait", self.latency)):
            if stats is not None and stats.count:
                vals.update({f"{key}_{k}": f"{v:.6g}" for k, v in stats.summary().items()})
        self.pub_diag.publish(cdr.encode_diagnostics(self.t_ns, [(st.level, st.name, st.message,
                                                                  st.hardware_id, vals)]))

    def _end_servo(self):
        """Realtime: the servo loop's last states published, its process ended."""
        if self.link is None:
            return
        self._take_states()
        self.link.set_ctl(stop=1)
        try:
            self.proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()

    def close(self):
        self._end_servo()
        self.diagnostics()          # the final counts, for whoever watches the run
        if self.plant is None or self.wall_first is None or self.wall_last is None:
            return
        dr = self.drive_status()
        lat = dr["lateness"].summary() if dr["lateness"] and dr["lateness"].count else None
        extra = (f"; period lateness p50 {lat['p50_us']:.0f} us, p99 {lat['p99_us']:.0f} us, max "
                 f"{lat['max_us']:.0f} us, {lat['overruns']} overrun(s)" if lat else "")
        self.get_logger().info(f"{self.k} periods in {self.wall_last - self.wall_first:.3f} s of "
                               f"wall time ({self.real_time_factor():.4f}x real time), "
                               f"{dr['underruns']} underrun(s){extra}")


def main(args=None):
    sys.exit(main_for([JointSimNode], args))


if __name__ == "__main__":
    main()
