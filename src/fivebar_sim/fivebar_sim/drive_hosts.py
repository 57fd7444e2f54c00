"""The two hosts of the drives behind joint_sim_node (the node is the ROS shell; a host owns the
drives and the loop that steps them).

LockstepHost: the drive and plant in the node's process; period k is stepped as soon as its
command is buffered (and the next one, when the servo acts), waiting otherwise, and for a
recorder that lags (fivebar/recorder_progress). RealtimeHost: the servo loop in a process of its
own (fivebar_sim.servo) keeps the deadlines; the host forwards the commands and the lifecycle,
publishes the states the loop writes and, once it runs, /clock at the loop's own period.

Both offer: put_window, put_forward (unless forward_refused says why not), apply (a dynamic
parameter), enable, reset, waiting, run, real_time_factor, status (one record: the drive's
state and counters, and `stalled`, the lockstep stall in progress), diagnostic_values (what only
that host has), close; and start_need, wall_first, wall_last.
"""
from __future__ import annotations

import math
import subprocess
import time

from fivebar_common.ros_interface import sec_to_ns

from . import servo
from .drive import Command, LatenessStats
from .plant import PlantError
from .plant_kernels import N_STATE, OUT_NAMES

GAINS = ("kp", "kd", "kp_link", "kd_link")
# lockstep: a recorder this many states behind is waited for (half the writers' history,
# QOS_STATES: a reader lagging that far loses nothing), checked every READER_CHECK periods
READER_LAG_MAX = 10000
READER_CHECK = 100
# lockstep: the executor is spun (commands, parameters, services) every SPIN_EVERY periods, and
# every period while fewer than SPIN_AHEAD are buffered (a turn costs about two periods' stepping)
SPIN_EVERY = 32
SPIN_AHEAD = 8
POLL_S = 0.001              # realtime: the node takes the servo loop's new states this often
# realtime: states published per turn of the node's loop, between which every command already
# received is taken: a node that fell behind (a busy host) catches up on its states without
# holding the commands back (one event per turn let 1000 periods of commands run dry)
STATES_PER_TURN = 20
DRAIN_MAX = 1000            # command messages taken at most per turn


class LockstepHost:
    start_need = 1          # periods of commands the first period needs
    clock_of_its_own = False    # /clock ticks with the states published (publish_tick)
    # why forward-form (unstamped) commands are refused
    takes_progress = True       # it steps at the pace of the observers' progress (PROGRESS_TOPIC)
    forward_refused = ("unstamped commands need mode realtime (lockstep steps a period when its "
                       "stamped command is buffered)")

    def __init__(self, node, plant, drive):
        self.n, self.plant, self.drive = node, plant, drive
        self.late = self.duplicates = self.conflicts = 0
        self.stalls = 0
        self.stalled = None
        self.latency = LatenessStats()     # how long each wait for commands lasted
        self.wall_first = self.wall_last = None
        self.readers = {}               # recorder name -> stamp of the last state it took
        self.waiting_readers = False
        self.reader_waits_given_up = 0

    # --- commands and settings --------------------------------------------------------------
    def put_window(self, k, q, qd, tau):
        """Commands of periods k (arrays, a row per period: 2 motor columns, optionally 2 link
        columns more)."""
        n = self.n
        for ki, cmd in zip(k.tolist(), Command.window(q, qd, tau)):
            why = self.drive.buffer.insert(ki, cmd, n.k)
            if why == "duplicate":
                self.duplicates += 1
            elif why == "conflict":
                self.conflicts += 1
            elif why is not None:
                if why == "late":
                    self.late += 1
                n.rejects(f"{why} command", f"stamp {ki * n.period_ns * 1e-9:.6f} s, "
                          f"now {n.t_ns * 1e-9:.6f} s")

    def apply(self, name, value, values):
        """A dynamic parameter, from the next period (values: all of them, the new one in)."""
        if name in GAINS:
            self.plant.set_gains(*(values[g] for g in GAINS))
        elif name == "torque_limit":
            self.plant.set_torque_limit(value if value > 0 else None)
        elif name == "underrun_hold":
            self.drive.underrun_hold = value

    def enable(self, on: bool):
        if on:
            self.drive.enable()
        else:
            self.drive.disable()

    def reset(self) -> bool:
        return self.drive.enable()

    def waiting(self, k) -> bool:
        """No command for period k yet (the tick then goes out at once: the planner resends)."""
        return self.drive.buffer.peek(k) is None

    # --- the loop ---------------------------------------------------------------------------
    def ready_to_step(self):
        """Period k can be stepped: its command is buffered and, when the drives' servo acts,
        the next one too (the reference inside the period runs to the next command's; without
        it the reference would be extrapolated, and the run would depend on arrival times)."""
        buf, k = self.drive.buffer, self.n.k
        return buf.peek(k) is not None and (not self.plant.servo_on
                                            or buf.peek(k + 1) is not None)

    def run(self, ex, alive):
        n = self.n
        waiting_since = None
        while alive():
            if n.done():
                n.idle(ex)
                continue
            if n.ready() and self.ready_to_step():
                if waiting_since is not None and self.wall_first is not None:
                    self.latency.add(time.monotonic_ns() - waiting_since, 1 << 62)
                waiting_since = None
                if self.stalled:
                    n.get_logger().info(f"lockstep resumed at t = {n.t_ns * 1e-9:.6f} s")
                    self.stalled = None
                self.step_period()
                if n.k % READER_CHECK == 0:
                    self.await_readers(ex, alive)
                if n.k % SPIN_EVERY == 0 or self.drive.buffer.peek(n.k + SPIN_AHEAD) is None:
                    ex.spin_once(timeout_sec=0.0)      # take what arrived (commands, parameters)
                continue
            if waiting_since is None:
                waiting_since = time.monotonic_ns()
            n.wait_tick(ex)
            waited = (time.monotonic_ns() - waiting_since) * 1e-9
            if (self.wall_first is not None and not self.stalled
                    and waited > n.cfg["stall_timeout"] and not self.ready_to_step()):
                self.stalls += 1
                missing = n.k if self.drive.buffer.peek(n.k) is None else n.k + 1
                self.stalled = (f"lockstep stalled: no command for t = "
                                f"{missing * n.period_ns * 1e-9:.6f} s "
                                f"for {waited:.1f} s of wall time")
                n.get_logger().error(self.stalled)
                n.out.next_diag = n.t_ns
                n.publish_tick()

    def step_period(self):
        """Integrate period k with the drive, then publish the tick of t_(k+1)."""
        n = self.n
        if self.wall_first is None:
            self.wall_first = time.monotonic()
        before = self.drive.state
        try:
            self.drive.step(n.k)
        except PlantError as e:
            n.stop(f"plant stopped: {e}")
            return
        if self.drive.state == "fault" and before != "fault":
            n.get_logger().error(f"{self.drive.fault}: torque off, brakes on")
            n.out.next_diag = n.t_ns
        self.wall_last = time.monotonic()
        n.k += 1
        n.publish_tick()

    def on_progress(self, msg):
        """A recorder's report of how far it has taken the sim's streams (PROGRESS_STREAMS)."""
        if msg.frame_id in self.readers or len(self.readers) < 16:
            self.readers[msg.frame_id] = msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec

    def reader_lag(self) -> int:
        """States the slowest recorder is behind the drives (0 without one)."""
        if not self.readers:
            return 0
        n = self.n
        return (n.t_ns - min(self.readers.values())) // (n.period_ns * n.state_every)

    def await_readers(self, ex, alive):
        """A recorder more than READER_LAG_MAX states behind is waited for until it is within
        half of that (the writers keep 20000: it then loses nothing), at most reader_wait_max of
        wall time; a stall of the recorder (SIGSTOP) pauses the run."""
        n = self.n
        limit = n.cfg["reader_wait_max"]
        if limit <= 0 or self.reader_lag() <= READER_LAG_MAX:
            return
        started = time.monotonic()
        self.waiting_readers = True
        n.get_logger().warning(f"lockstep waits at t = {n.t_ns * 1e-9:.6f} s: a recorder is "
                               f"{self.reader_lag()} states behind")
        n.diagnostics()
        while alive() and self.reader_lag() > READER_LAG_MAX // 2:
            ex.spin_once(timeout_sec=0.01)
            if time.monotonic() - started > limit:
                self.reader_waits_given_up += 1
                n.get_logger().error(f"a recorder took no state for {limit:g} s: going on "
                                     f"without it (it will miss states)")
                self.readers.clear()
                break
        else:
            n.get_logger().info(f"the recorder caught up after "
                                f"{time.monotonic() - started:.1f} s")
        self.waiting_readers = False

    # --- reports ----------------------------------------------------------------------------
    def real_time_factor(self):
        """Sim time over wall time from the first period's start to the end of the last one."""
        if self.wall_first is None or self.wall_last is None or self.wall_last <= self.wall_first:
            return math.nan
        return (self.n.k - 1) * self.n.period_ns * 1e-9 / (self.wall_last - self.wall_first)

    def status(self) -> dict:
        dr = self.drive
        return dict(state=dr.state, fault=dr.fault, fault_time=dr.fault_time,
                    underruns=dr.underruns, faults=dr.faults,
                    saturated=self.plant.saturated_periods, late=self.late,
                    duplicates=self.duplicates, conflicts=self.conflicts,
                    buffered=dr.buffer.ahead(self.n.k), lateness=None, stalled=self.stalled)

    def diagnostic_values(self, vals):
        if self.waiting_readers:
            vals["waiting_for"] = f"a recorder, {self.reader_lag()} states behind"
        vals["reader_waits_given_up"] = str(self.reader_waits_given_up)
        vals["stalls"] = str(self.stalls)
        if self.latency.count:
            vals.update({f"wait_{k}": f"{v:.6g}" for k, v in self.latency.summary().items()})

    def close(self):
        pass


class RealtimeHost:
    takes_progress = False
    forward_refused = None
    clock_of_its_own = False    # until the first period; then /clock is the loop's (publish_clock)

    def __init__(self, node, plant, drive):
        self.n, self.plant, self.drive = node, plant, drive
        self.wall_first = self.wall_last = None
        self.clock_k = 0
        c = node.cfg
        self.start_need = max(1, int(round(c["start_buffer"] * node.rate)))
        self.seen = {"text_seq": 0, "state": servo.WAITING, "lost": 0,
                     **{r: 0 for r in servo.REASONS}}
        self.reset_seq = 0          # the CTL's reset field: a new value asks the loop to clear
        self.link = servo.ServoLink.create()
        self.write_ctl(node.params.values)
        self.proc = servo.start(self.link, dict(
            robot=node.p, drive=node.drive_params, rate=node.rate, period_ns=node.period_ns,
            params=dict(c), start_periods=self.start_need, priority=c["realtime_priority"],
            spin_ns=min(sec_to_ns(c["spin_margin"]), node.period_ns),
            max_periods=node.max_time_ns // node.period_ns if node.max_time_ns else 0))

    def write_ctl(self, v):
        """The dynamic parameters and the lifecycle's enable, applied from the loop's next
        period (a new generation)."""
        self.link.set_ctl(kp1=v["kp"][0], kp2=v["kp"][1], kd1=v["kd"][0], kd2=v["kd"][1],
                          kpl1=v["kp_link"][0], kpl2=v["kp_link"][1], kdl1=v["kd_link"][0],
                          kdl2=v["kd_link"][1], torque_limit=v["torque_limit"],
                          underrun_hold=v["underrun_hold"],
                          enable=float(self.n.lifecycle == "active"), reset=self.reset_seq)
        self.link.set_ctl(gen=self.link.ctl[self.link.c["gen"]] + 1)

    # --- commands and settings --------------------------------------------------------------
    def put_window(self, k, q, qd, tau):
        n = self.n
        rows = servo.command_rows(k, q, qd, tau)
        taken = self.link.put_commands(rows, (n.k, n.k + self.drive.buffer.max_ahead))
        if taken < len(rows):
            n.rejects("servo inbox full", f"{len(rows) - taken} command(s) dropped")

    def put_forward(self, q, qd, tau):
        rows = servo.command_rows([servo.UNSTAMPED], q[None], qd[None], tau[None])
        if not self.link.put_latest(rows):
            self.n.rejects("servo inbox full", "a forward command dropped")

    def apply(self, name, value, values):
        if name in GAINS + ("torque_limit", "underrun_hold"):
            self.write_ctl(values)

    def enable(self, on: bool):
        self.write_ctl(self.n.params.values)

    def reset(self) -> bool:
        """Asks the loop to clear its fault; True once it has (within 1 s)."""
        self.reset_seq += 1
        self.write_ctl(self.n.params.values)
        end = time.monotonic() + 1.0
        while self.link.get("state") == servo.FAULT and time.monotonic() < end:
            time.sleep(0.001)
        return bool(self.link.get("state") != servo.FAULT)

    def waiting(self, k) -> bool:
        return False

    # --- the loop ---------------------------------------------------------------------------
    def run(self, ex, alive):
        """The servo process keeps the deadlines; here: its start, its states published, its
        reports logged."""
        n, link = self.n, self.link
        while alive() and not link.started():
            if n.ready():
                link.set_ctl(go=1)
            n.wait_tick(ex, POLL_S * 5)
            self.reports()
            if n.stopped:
                break
        if link.started():
            self.wall_first = link.get("wall_first") * 1e-9
            n.get_logger().info(f"first period at t = 0.000000 s: the servo clock runs "
                                f"({int(link.get('ahead'))} periods of commands buffered)")
        self.clock_of_its_own = True
        behind = False
        while alive():
            if n.done() and not behind:
                self.reports()
                n.idle(ex)
                continue
            self.take_commands(ex, 0.0 if behind else POLL_S)
            self.publish_clock()
            behind = self.take_states()
            self.reports()

    def publish_clock(self):
        """/clock up to the servo loop's newest period, not to the states published so far: ROS
        time is the drives' time also while the node catches up on its states, so that the
        planner's lead and every check against ROS time keep to the loop (states the node has yet
        to publish are then stamped behind ROS time). The ticks of the clock_every grid that the
        node fell behind on are published too, in order, as far back as the drives hold a
        command (underrun_hold periods): the ros2_control form sends one command per tick, and a
        command for an older tick could not keep the drives from an underrun. Older ones are
        skipped: published in a burst (49f05a1), each of them set the planner and the dynamics
        node working on a stale tick, and two realtime launches side by side then passed 0 of 5
        (bench_pairs, no busy loop; 5 of 5 with the newest tick alone)."""
        every = self.n.out.clock_every
        k = int(self.link.get("st_head")) - 1
        k -= k % every
        back = max(self.clock_k + every, k - int(self.n.params.values["underrun_hold"]))
        for j in range(back + (-back) % every, k + 1, every):
            self.n.out.clock(j * self.n.period_ns)
        self.clock_k = max(self.clock_k, k)

    def take_commands(self, ex, timeout):
        """Spin until no command message is waiting (the commands come before the states)."""
        inputs = self.n.inputs
        for _ in range(DRAIN_MAX):
            before = inputs.taken
            ex.spin_once(timeout_sec=timeout)
            if inputs.taken == before:
                return
            timeout = 0.0

    def take_states(self) -> bool:
        """Publish the ticks of the states the servo loop has written since the last call, at
        most STATES_PER_TURN of them; True if more are waiting."""
        n = self.n
        rows, lost = self.link.read_states(n.k + 1, STATES_PER_TURN)
        if lost:
            self.seen["lost"] += lost
            n.rejects("servo states overwritten before publication", f"{lost} period(s)")
        for row in rows:
            n.show(int(row[servo.ROW_K]), row[servo.ROW_Y:servo.ROW_Y + N_STATE],
                   row[servo.ROW_APPLIED:servo.ROW_APPLIED + 2],
                   dict(zip(OUT_NAMES, row[servo.ROW_OUT:].tolist())))
        if len(rows):
            self.wall_last = self.link.get("wall_last") * 1e-9
        return int(self.link.get("st_head")) > n.k + 1

    def reports(self):
        """Log what the servo loop says (priority, faults), count its rejections, notice its
        end."""
        n, link, seen = self.n, self.link, self.seen
        seq = int(link.get("text_seq"))
        state = int(link.get("state"))
        text = link.text_message() if seq != seen["text_seq"] else None
        seen["text_seq"] = seq
        if state != seen["state"]:
            seen["state"] = state
            if state == servo.FAULT:
                self.take_states()
                n.get_logger().error(f"{link.text_message()}: torque off, brakes on")
                text = None
                n.out.next_diag = n.t_ns
            elif state == servo.STOPPED:
                self.take_states()
                n.stop(link.text_message())
                text = None
        if text:
            log = n.get_logger()
            (log.warning if text.startswith("warning") else log.info)(text)
        for r in servo.REASONS:
            count = int(link.get(r))
            if count > seen[r]:
                if r != "duplicate":
                    kk = int(link.get("last_reject_k"))
                    n.rejects(f"{'too far ahead' if r == 'too_far' else r} command",
                              f"stamp {kk * n.period_ns * 1e-9:.6f} s, "
                              f"now {n.t_ns * 1e-9:.6f} s", count - seen[r])
                seen[r] = count
        if self.proc.poll() is not None and n.stopped is None:
            n.stop(f"servo process exited with status {self.proc.returncode}")

    # --- reports ----------------------------------------------------------------------------
    def real_time_factor(self):
        """The servo loop's own count and clock."""
        if not self.link.started():
            return math.nan
        k, last = int(self.link.get("k")), self.link.get("wall_last") * 1e-9
        if self.wall_first is None or last <= self.wall_first:
            return math.nan
        return (k - 1) * self.n.period_ns * 1e-9 / (last - self.wall_first)

    def status(self) -> dict:
        g = self.link.get
        state = servo.STATE_NAMES[int(g("state"))]
        if g("enabled") < 0.5 and state != "stopped":
            state = "inactive"
        fault = state == "fault"
        return dict(state=state, fault=self.link.text_message() if fault else None,
                    fault_time=g("fault_time") if fault else None,
                    underruns=int(g("underruns")), faults=int(g("faults")),
                    saturated=int(g("saturated")), late=int(g("late")),
                    duplicates=int(g("duplicate")), conflicts=int(g("conflict")),
                    buffered=int(g("ahead")), lateness=self.link.lateness(), stalled=None)

    def diagnostic_values(self, vals):
        vals["servo_pid"] = str(self.proc.pid)
        vals["states_lost"] = str(self.seen["lost"])
        vals["forward_commands"] = str(int(self.link.get("unstamped")))

    def close(self):
        """The loop's last states published, its process ended."""
        self.take_states()
        self.link.set_ctl(stop=1)
        try:
            self.proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
