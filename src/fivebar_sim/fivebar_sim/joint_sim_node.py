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
"""
from __future__ import annotations

import gc
import math
import os
import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from fivebar_common import cdr
from fivebar_common.ros_interface import (FRAME, JOINTS, LINKS, MOTORS, MessageError, sec_to_ns,
                                          window_points)
from fivebar_common.ros_node import (QOS_CLOCK, QOS_STATES, QOS_STREAM, Params, Rejects, Sources,
                                     guarded, main_for)
from fivebar_dynamics.kinematics import KinematicsError, joint_positions, mode_of
from fivebar_dynamics.params import ParameterError
from fivebar_dynamics.robot_parameters import declare_drive, declare_robot

from .drive import Command, Drive, LatenessStats
from .plant import HOLDS, SERVO_UPDATES, Plant, PlantError

FIELDS = ("positions", "velocities", "effort")
# realtime: callbacks, markers, diagnostics, collections start only with this much slack before the
# next period (at most half a period)
GUARD_NS = 400_000
# the waiting tick's re-publication while the observers are not matched yet (s of wall time): every
# re-published tick makes the planner send its horizon again
UNMATCHED_TICK_S = 0.5
GC_EVERY = 200              # periods between two young-generation collections in realtime
# realtime: an extra (markers, diagnostics) starts when the slack holds its measured duration plus
# this margin; after TASK_MAX_WAIT periods of waiting it starts at the start of a slack anyway
TASK_MARGIN_NS = 50_000
TASK_MAX_WAIT = 100


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def declare_parameters(pr: Params):
    """The drive's parameters (names, units, ranges; dynamic ones marked)."""
    d = pr.declare
    return dict(
        mode=d("mode", "lockstep", "str",
               "lockstep: step as soon as the command is there; realtime: "
               "wall-clock deadlines", choices=("lockstep", "realtime")),
        rate=d("rate", 1000.0, "float", "servo and command rate, Hz", lo=0.0, lo_open=True,
               hi=20000.0),
        state_rate=d("state_rate", 1000.0, "float",
                     "joint_states and fivebar/end_effector, Hz of sim "
                     "time (at most the rate)", lo=0.0, lo_open=True),
        clock_rate=d("clock_rate", 100.0, "float",
                     "/clock rate, Hz of sim time (also published whenever the "
                     "drives wait; at most the rate)", lo=0.0, lo_open=True),
        substeps=d("substeps", 10, "int", "RK4 substeps per control period", lo=1, hi=1000),
        hold=d("hold", "zoh", "str", "feedforward torque over a period: zoh held, foh ramp to it",
               choices=HOLDS),
        servo_update=d("servo_update", "stage", "str",
                       "drive PD at every integrator stage or once per period",
                       choices=SERVO_UPDATES),
        kp=d("kp", [0.0, 0.0], "floats",
             "drive proportional gain per motor, N m/rad (0: feedforward only)",
             lo=0.0, length=2, dynamic=True),
        kd=d("kd", [0.0, 0.0], "floats", "drive derivative gain per motor, N m s/rad", lo=0.0,
             length=2, dynamic=True),
        kp_link=d("kp_link", [0.0, 0.0], "floats",
                  "link law: gain on the link error in motor coordinates, -n (q_d,ref - q_d), "
                  "N m/rad (0: off; needs link references in the commands)", lo=0.0, length=2,
                  dynamic=True),
        kd_link=d("kd_link", [0.0, 0.0], "floats", "link law: gain on the link rate error, "
                  "N m s/rad", lo=0.0, length=2, dynamic=True),
        torque_limit=d("torque_limit", 0.0, "float", "motor torque limit, N m (0: none)", lo=0.0,
                       dynamic=True),
        c_motor=d("c_motor", 0.0, "float", "motor viscous friction, N m s/rad", lo=0.0),
        c_link=d("c_link", 0.0, "float", "link viscous friction, N m s/rad", lo=0.0),
        initial_position=d("initial_position", [0.1, 0.345], "floats",
                           "C at start (at rest, springs unloaded), m", length=2),
        markers_rate=d("markers_rate", 30.0, "float", "linkage markers, Hz of sim time", lo=0.0,
                       lo_open=True),
        diagnostics_period=d("diagnostics_period", 1.0, "float",
                             "diagnostics period, s of sim time", lo=0.0,
                             lo_open=True, dynamic=True),
        retry_period=d("retry_period", 0.05, "float",
                       "re-publication of a waiting tick, s of wall time", lo=0.0, lo_open=True),
        max_time=d("max_time", 0.0, "float", "stop stepping at this sim time, s (0: never)",
                   lo=0.0),
        wait_for_subscribers=d("wait_for_subscribers", 0, "int",
                               "observers of fivebar/end_effector to wait "
                               "for before the first period", lo=0, hi=100),
        start_settle=d("start_settle", 0.3, "float",
                       "after those observers are matched, the first period waits this "
                       "long (s of wall time; the tick is repeated, the commands re-sent)", lo=0.0,
                       hi=60.0),
        command_horizon_max=d("command_horizon_max", 2.0, "float",
                              "commands accepted up to this far ahead, s",
                              lo=0.0, lo_open=True, hi=60.0),
        underrun_hold=d("underrun_hold", 10, "int",
                        "periods the last command is held without a new one "
                        "before the safe stop", lo=0, hi=100000, dynamic=True),
        start_buffer=d("start_buffer", 0.15, "float",
                       "realtime: commands buffered before the clock starts, s "
                       "(at least one period; below command_horizon_max)", lo=0.0, lo_open=True,
                       hi=60.0),
        stall_timeout=d("stall_timeout", 5.0, "float",
                        "lockstep: waiting longer than this for a command is "
                        "reported as a stall, s of wall time", lo=0.0, lo_open=True, dynamic=True),
        realtime_priority=d("realtime_priority", 50, "int",
                            "realtime: SCHED_FIFO priority of the servo loop, "
                            "memory locked (0: normal scheduling); refused by the OS: a warning",
                            lo=0, hi=99), )


class JointSimNode(Node):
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
        self.plant, self.drive, self.start_periods = self._make_drives(c)
        self.clock_every = max(1, int(round(self.rate / c["clock_rate"])))
        self.state_every = max(1, int(round(self.rate / c["state_rate"])))
        self.markers_period_ns = sec_to_ns(1.0 / c["markers_rate"])
        self.diag_period_ns = sec_to_ns(c["diagnostics_period"])
        self.retry_s = c["retry_period"]
        self.max_time_ns = sec_to_ns(c["max_time"])
        self.outputs = self.plant.joint_outputs()
        self.k = 0
        self.stopped = None
        self.stalls = 0
        self.late = 0
        self.duplicates = 0
        self.conflicts = 0
        self.foreign = ""
        self.stalled = None
        self.lateness = LatenessStats()
        self.latency = LatenessStats()
        self.wall_first = None
        self.wall_last = None
        self.t_pub = None
        self.next_markers = 0
        self.next_diag = 0
        self.pending = []          # (extra, period it was queued in)
        self.task_cost = {}        # measured duration of each extra, ns
        self.in_loop = False
        self.next_gc = 0
        self._ready = False
        self._matched = None
        self.pub_clock = self.create_publisher(Clock, "/clock", QOS_CLOCK)
        self.pub_js = self.create_publisher(JointState, "joint_states", QOS_STATES)
        self.pub_ee = self.create_publisher(PointStamped, "fivebar/end_effector", QOS_STATES)
        self.pub_mk = self.create_publisher(MarkerArray, "fivebar/markers", QOS_STREAM)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", QOS_STREAM)
        self.create_subscription(JointTrajectory, "fivebar/joint_command",
                                 guarded(self, self.rejects, self.on_command), QOS_STREAM,
                                 raw=True)
        self.sources = Sources(self)
        self.sources.watch("fivebar/joint_command")
        self.sources.watch("/clock")
        self.params.arm()
        limit = c["torque_limit"]
        self.get_logger().info(
            f"harmonic drives: {self.mode} at {self.rate:g} Hz, {c['substeps']} RK4 substeps, "
            f"{c['hold']}, servo kp {list(c['kp'])} kd {list(c['kd'])} kp_link "
            f"{list(c['kp_link'])} kd_link {list(c['kd_link'])} ({c['servo_update']}), "
            f"drives {'linear springs' if self.drive_params.linear else 'with effects'}, "
            f"torque limit {limit if limit > 0 else 'none'}, "
            f"C0 = ({c['initial_position'][0]}, {c['initial_position'][1]}) m")

    def _make_drives(self, c):
        """The plant at rest at initial_position, the drive (servo, command buffer) on it, and
        the periods of commands the realtime loop waits for before it starts."""
        limit = c["torque_limit"]
        try:
            plant = Plant(self.p, 1.0 / self.rate, c["substeps"], c["hold"],
                          limit if limit > 0 else None,
                          c["c_motor"], c["c_link"], c["kp"], c["kd"], c["servo_update"],
                          drive=self.drive_params, kp_link=c["kp_link"], kd_link=c["kd_link"])
        except ValueError as e:
            raise ParameterError(f"parameters 'drive.*': {e}") from None
        x0, y0 = c["initial_position"]
        try:
            plant.reset_at_rest(x0, y0)
        except KinematicsError as e:
            raise ParameterError(f"parameter 'initial_position' = {[x0, y0]}: {e}") from None
        max_ahead = max(1, int(round(c["command_horizon_max"] * self.rate)))
        start_periods = max(1, int(round(c["start_buffer"] * self.rate)))
        if start_periods > max_ahead:
            raise ParameterError(f"parameter 'start_buffer' = {c['start_buffer']!r} is invalid: "
                                 f"must be <= command_horizon_max = "
                                 f"{c['command_horizon_max']!r} s")
        return plant, Drive(plant, max_ahead, c["underrun_hold"]), start_periods

    def _apply(self, name, value):
        """A dynamic parameter set at run time takes effect from the next period."""
        if name in ("kp", "kd", "kp_link", "kd_link"):
            g = {k: (value if k == name else self.params.values[k])
                 for k in ("kp", "kd", "kp_link", "kd_link")}
            self.plant.set_gains(g["kp"], g["kd"], g["kp_link"], g["kd_link"])
        elif name == "torque_limit":
            self.plant.set_torque_limit(value if value > 0 else None)
        elif name == "diagnostics_period":
            self.diag_period_ns = sec_to_ns(value)
            self.next_diag = min(self.next_diag, self.t_ns + self.diag_period_ns)
        elif name == "underrun_hold":
            self.drive.underrun_hold = value
        self.get_logger().info(f"parameter {name} = {value} from t = {self.t_ns * 1e-9:.6f} s")

    @property
    def t_ns(self):
        return self.k * self.period_ns

    # --- commands ---------------------------------------------------------------------------
    def on_command(self, data):
        try:
            stamps, v = window_points(data, MOTORS, FIELDS, self.drive.buffer.max_ahead + 1,
                                      optional=LINKS)
        except MessageError as e:
            self.rejects("command", str(e))
            return
        q, qd, tau = v["positions"].tolist(), v["velocities"].tolist(), v["effort"].tolist()
        link = len(q[0]) == 4 if q else False
        for i, t in enumerate(stamps.tolist()):
            k, off = divmod(t, self.period_ns)
            if off:
                self.rejects("command off the period grid", f"stamp {t * 1e-9:.9f} s")
                continue
            cmd = (Command(tuple(q[i][:2]), tuple(qd[i][:2]), tuple(tau[i][:2]), tuple(q[i][2:]),
                           tuple(qd[i][2:])) if link else
                   Command(tuple(q[i]), tuple(qd[i]), tuple(tau[i])))
            why = self.drive.buffer.insert(k, cmd, self.k)
            if why == "duplicate":
                self.duplicates += 1
            elif why == "conflict":
                self.conflicts += 1
            elif why is not None:
                if why == "late":
                    self.late += 1
                self.rejects(f"{why} command",
                             f"stamp {t * 1e-9:.6f} s, now {self.t_ns * 1e-9:.6f} s")

    # --- the loop -----------------------------------------------------------------------------
    def done(self):
        return self.stopped is not None or (self.max_time_ns and self.t_ns >= self.max_time_ns)

    def ready(self):
        """The first period waits for wait_for_subscribers observers of the states, then for
        start_settle of wall time (the tick repeated meanwhile, so the command streams, re-sent,
        reach observers whose readers the publishers have only just matched)."""
        if self._ready:
            return True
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
        """The node's own loop (called by ros_node.spin): drives the executor between periods."""
        self.publish_tick()
        if self.mode == "realtime":
            self._run_realtime(ex, keep_going)
        else:
            self._run_lockstep(ex, keep_going)

    def _idle(self, ex):
        """Stopped or at max_time: serve callbacks, refresh diagnostics on the wall clock."""
        ex.spin_once(timeout_sec=self.retry_s)
        if self.t_pub is None or time.monotonic() - self.t_pub > 1.0:
            self.t_pub = time.monotonic()
            self.diagnostics()

    def _wait_tick(self, ex):
        """Waiting for commands: serve callbacks; re-publish the tick every retry_period (every
        UNMATCHED_TICK_S while the observers the first period waits for are not matched)."""
        ex.spin_once(timeout_sec=self.retry_s / 2)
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
        while keep_going() and not (self.ready() and self.drive.buffer.ahead(0)
                                    >= self.start_periods):
            self._wait_tick(ex)
        if not keep_going():
            return
        self._set_priority()
        t0 = time.monotonic_ns()
        self.wall_first = t0 * 1e-9
        self.get_logger().info(f"first period at t = {self.t_ns * 1e-9:.6f} s: the "
                               f"servo clock runs ({self.drive.buffer.ahead(self.k)} "
                               f"periods of commands buffered)")
        self.in_loop = True
        guard = min(GUARD_NS, self.period_ns // 2)
        gc.disable()                # collections run in the slack of a period, never inside one
        try:
            while keep_going():
                if self.done():
                    self.in_loop = False
                    self.run_pending()
                    self._idle(ex)
                    continue
                deadline = t0 + self.k * self.period_ns
                now = time.monotonic_ns()
                if now < deadline:
                    slack = deadline - now
                    task = self._fitting_task(slack, guard) if self.pending else None
                    if task is not None:
                        self._run_task(task)
                    elif slack <= guard:
                        # no callback may start this close to a period
                        time.sleep(slack * 1e-9)
                    elif self.k >= self.next_gc:
                        self.next_gc = self.k + GC_EVERY
                        gc.collect(0 if (self.k // GC_EVERY) % 10 else 1)
                    else:
                        ex.spin_once(timeout_sec=(slack - guard) * 1e-9)
                    continue
                late = now - deadline
                self.lateness.add(late, self.period_ns)
                self.step_period()
                if late >= self.period_ns and self.k % 8 == 0:
                    ex.spin_once(timeout_sec=0.0)        # catching up: commands keep coming in
        finally:
            gc.enable()
            self.in_loop = False

    def _fitting_task(self, slack, guard):
        """The first pending extra (markers, diagnostics) that fits in the slack by its measured
        duration (an unmeasured one needs the guard), or that has waited TASK_MAX_WAIT periods
        (then it is taken at the start of a slack and may make one period late)."""
        for task in self.pending:
            fn, since = task
            cost = self.task_cost.get(fn.__name__)
            if (slack >= (guard if cost is None else cost + TASK_MARGIN_NS)
                    or (self.k - since >= TASK_MAX_WAIT and slack >= guard)):
                return task
        return None

    def _run_task(self, task):
        self.pending.remove(task)
        fn = task[0]
        start = time.monotonic_ns()
        fn()
        took = time.monotonic_ns() - start
        # a decaying maximum: a rare slow run is remembered for a while, then forgotten
        self.task_cost[fn.__name__] = max(took, int(0.98 * self.task_cost.get(fn.__name__, 0)))

    def _queue(self, fn):
        """An extra for the slack of the coming periods, queued once: one already waiting serves
        the newer tick too (it reads the state when it runs)."""
        if all(f != fn for f, _ in self.pending):
            self.pending.append((fn, self.k))

    def _set_priority(self):
        """The servo loop as real-time code runs: SCHED_FIFO for this thread (the DDS threads keep
        theirs), its memory locked so that no page fault stalls a period."""
        prio = self.cfg["realtime_priority"]
        if prio <= 0:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
            self.get_logger().info(f"servo loop on SCHED_FIFO priority {prio}")
        except (PermissionError, OSError, AttributeError) as e:
            self.get_logger().warning(f"realtime_priority {prio} not "
                                      f"granted ({e}): normal scheduling")
            return
        try:
            import ctypes
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            if libc.mlockall(1 | 2) != 0:                     # MCL_CURRENT | MCL_FUTURE
                raise OSError(ctypes.get_errno(), os.strerror(ctypes.get_errno()))
        except OSError as e:
            self.get_logger().warning(f"memory not locked ({e})")

    def step_period(self):
        """Integrate period k with the drive, then publish the tick of t_(k+1)."""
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
        """Clock, joint states, end effector (and markers, diagnostics when due) of t_k."""
        t_ns = self.t_ns
        try:
            o = self.outputs = self.plant.joint_outputs()
        except PlantError as e:
            self.stopped = f"plant stopped: {e}"
            self.diagnostics()
            return
        y = self.plant.y
        self.t_pub = time.monotonic()
        if self.k % self.clock_every == 0 or (not self.in_loop
                                              and self.drive.buffer.peek(self.k) is None):
            self.pub_clock.publish(cdr.encode_clock(t_ns))
        if self.k % self.state_every:
            pass
        elif self.pub_js.get_subscription_count():     # nobody listening: skip the serialisation
            spring = self.plant.spring_torques(o)
            self.pub_js.publish(cdr.encode_joint_state(
                t_ns, JOINTS,
                (y[4], y[5], o["q1"], o["q2"], _wrap(o["psi1"] - o["q1"]),
                 _wrap(o["psi2"] - o["q2"])),
                (y[6], y[7], o["qd1"], o["qd2"], o["psid1"] - o["qd1"], o["psid2"] - o["qd2"]),
                (self.plant.applied[0], self.plant.applied[1], spring[0], spring[1], 0.0, 0.0)))
        if self.k % self.state_every == 0:
            self.pub_ee.publish(cdr.encode_point_stamped(t_ns, FRAME, float(y[0]), float(y[1])))
        if t_ns >= self.next_markers:
            self.next_markers = t_ns + self.markers_period_ns
            self._queue(self._publish_markers)
        if t_ns >= self.next_diag:
            self.next_diag = t_ns + self.diag_period_ns
            self._queue(self.diagnostics)
        if not self.in_loop:
            self.run_pending()

    def run_pending(self):
        """Markers and diagnostics of the current tick (in realtime: in the period's slack)."""
        while self.pending:
            self.pending.pop(0)[0]()

    def _publish_markers(self):
        self.pub_mk.publish(self.markers(self.t_ns))

    def markers(self, t_ns) -> bytes:
        """The linkage as a visualization_msgs/MarkerArray (CDR): the bars A-B-C-D-E (line strip),
        the joints (spheres, red near a type 2 singularity) and the base A-E."""
        pts = np.zeros((5, 3))
        pts[:, :2] = joint_positions(self.p, float(self.plant.y[0]), float(self.plant.y[1]))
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
        if self.wall_first is None or self.wall_last is None or self.wall_last <= self.wall_first:
            return math.nan
        return (self.k - 1) * self.period_ns * 1e-9 / (self.wall_last - self.wall_first)

    def status(self):
        """(level, message) of the drives."""
        dr = self.drive
        if self.stopped:
            return DiagnosticStatus.ERROR, self.stopped
        if dr.state == "fault":
            return DiagnosticStatus.ERROR, f"fault: {dr.fault}; torque off, brakes on"
        if self.stalled:
            return DiagnosticStatus.ERROR, self.stalled
        msg = f"{self.mode}, t = {self.t_ns * 1e-9:.3f} s"
        if self.foreign:
            return DiagnosticStatus.WARN, msg + f", {self.foreign}"
        if self.conflicts:
            return DiagnosticStatus.WARN, msg + (f", {self.conflicts} conflicting "
                                                 f"command(s): two commands for the "
                                                 f"same period (a second source?)")
        if dr.underruns:
            return DiagnosticStatus.WARN, msg + f", {dr.underruns} command underrun(s)"
        if self.plant.saturated_periods:
            return (DiagnosticStatus.WARN,
                    msg + f", torque saturated in {self.plant.saturated_periods} periods")
        return DiagnosticStatus.OK, msg

    def _waiting_for(self) -> str:
        """What the first period still waits for (so that a run that never starts says why)."""
        need = self.cfg["wait_for_subscribers"]
        if self._matched is None:
            return (f"observers: {self.pub_ee.get_subscription_count()} "
                    f"of {need} matched on fivebar/end_effector")
        if not self._ready:
            return "the start_settle after the observers matched"
        need_cmds = self.start_periods if self.mode == "realtime" else 1
        return f"commands: {self.drive.buffer.ahead(self.k)} of {need_cmds} period(s) buffered"

    def diagnostics(self):
        o = self.outputs
        st = DiagnosticStatus(name=f"{self.get_fully_qualified_name()}: harmonic drives",
                              hardware_id="fivebar")
        dr = self.drive
        vals = {}
        self.foreign = self.sources.report(vals)
        st.level, st.message = self.status()
        vals.update({
            "mode": self.mode, "rate": f"{self.rate:g}", "sim_time": f"{self.t_ns * 1e-9:.6f}",
            "real_time_factor": f"{self.real_time_factor():.5f}",
            "state": "stopped" if self.stopped else dr.state, "kappa2": f"{o['kappa2']:.6g}",
            "c_x": f"{self.plant.y[0]:.9f}", "c_y": f"{self.plant.y[1]:.9f}",
            "assembly_mode": mode_of(o["kappa2"]),
            "kappa1_min": f"{min(abs(o['kappa11']), abs(o['kappa12'])):.6g}",
            "saturated_periods": str(self.plant.saturated_periods), "underruns": str(dr.underruns),
            "late_commands": str(self.late), "duplicate_commands": str(self.duplicates),
            "faults": str(dr.faults), "stalls": str(self.stalls),
            "buffered_periods": str(dr.buffer.ahead(self.k)),
            "rejected": str(self.rejects.total), "conflicting_commands": str(self.conflicts)})
        if self.k == 0 and self.wall_first is None:
            vals["waiting_for"] = self._waiting_for()
        for key, stats in (("period_lateness", self.lateness), ("wait", self.latency)):
            if stats.count:
                vals.update({f"{key}_{k}": f"{v:.6g}" for k, v in stats.summary().items()})
        self.pub_diag.publish(cdr.encode_diagnostics(self.t_ns, [(st.level, st.name, st.message,
                                                                  st.hardware_id, vals)]))

    def close(self):
        self.diagnostics()          # the final counts, for whoever watches the run
        if self.wall_first is None or self.wall_last is None:
            return
        lat = self.lateness.summary() if self.lateness.count else None
        extra = (f"; period lateness p50 {lat['p50_us']:.0f} us, p99 {lat['p99_us']:.0f} us, max "
                 f"{lat['max_us']:.0f} us, {lat['overruns']} overrun(s)" if lat else "")
        self.get_logger().info(f"{self.k} periods in {self.wall_last - self.wall_first:.3f} s of "
                               f"wall time ({self.real_time_factor():.4f}x real time), "
                               f"{self.drive.underruns} underrun(s){extra}")


def main(args=None):
    sys.exit(main_for([JointSimNode], args))


if __name__ == "__main__":
    main()
