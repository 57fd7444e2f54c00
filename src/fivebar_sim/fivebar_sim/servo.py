"""The drives' servo loop in a process of its own (no rclpy), as a servo amplifier's firmware runs
on its own processor: absolute deadlines on the monotonic clock (multiples of the period), the
command buffer, the drive and the plant. The ROS node (joint_sim_node) is its host interface: it
writes the decoded commands into an inbox and publishes the states the loop writes into a ring,
so that no DDS call, executor callback or Python collection of the node can delay a period.

Both sides share one anonymous memory file (memfd, inherited by the child: nothing on the file
system, nothing left behind). Each ring has one writer; a writer fills a row, then advances the
ring's head (x86-64 keeps stores in order; CPython executes them in program order). Counters are
float64 (exact to 2**53).

    parent: link = ServoLink.create(); proc = start(link, config); ... link.put_commands(rows)
    child:  python -m fivebar_sim.servo FD   (config pickled on stdin)
"""
from __future__ import annotations

import gc
import mmap
import os
import pickle
import signal
import subprocess
import sys
import time

import numpy as np

from fivebar_common.process import die_with_parent

from .drive import Command, Drive, LatenessStats
from .plant import Plant, PlantError
from .plant_kernels import N_OUT, N_STATE, outputs

# control block (the node writes): requests and the dynamic parameters, applied when gen changes
# (enable: the lifecycle's active state, 1, or inactive, 0; reset: a count, each new one clears a
# latched fault)
CTL = ("go", "stop", "gen", "kp1", "kp2", "kd1", "kd2", "kpl1", "kpl2", "kdl1", "kdl2",
       "torque_limit", "underrun_hold", "in_head", "enable", "reset")
# status block (the loop writes)
ST = ("state", "k", "wall_first", "wall_last", "underruns", "faults", "saturated", "late",
      "duplicate", "conflict", "too_far", "last_reject_k", "ahead", "in_tail", "st_head",
      "lat_count", "lat_max", "lat_overruns", "text_seq", "text_len", "unstamped", "enabled",
      "fault_time")
WAITING, RUNNING, FAULT, STOPPED, ENDED = 0, 1, 2, 3, 4
STATE_NAMES = {WAITING: "running", RUNNING: "running", FAULT: "fault", STOPPED: "stopped",
               ENDED: "running"}
REASONS = ("late", "duplicate", "conflict", "too_far")
# inbox row: k, q_a1, q_a2, qd_a1, qd_a2, tau1, tau2, q_d1, q_d2, qd_d1, qd_d2, has_link;
# k = UNSTAMPED: a forward-form command, for the next period the loop steps (the latest wins)
IN_W = 12
UNSTAMPED = -1
N_INBOX = 1 << 14
# state row: k, y (N_STATE), applied torques (2), outputs (N_OUT, plant_kernels.OUT_NAMES)
ROW_K, ROW_Y, ROW_APPLIED, ROW_OUT = 0, 1, 1 + N_STATE, 3 + N_STATE
ST_W = 3 + N_STATE + N_OUT
N_STATES = 1 << 13
TEXT = 512
ROWS_PER_PERIOD = 64        # inbox rows taken per period once running (the rest next period)


class ServoLink:
    """Views of the shared block: ctl, st (float64), inbox and states rings, the lateness
    histogram, the text mailbox."""

    def __init__(self, fd: int):
        self.fd = fd
        self.size = os.fstat(fd).st_size
        self.mm = mmap.mmap(fd, self.size)
        buf = memoryview(self.mm)
        off = 0

        def take(dtype, shape):
            nonlocal off
            a = np.ndarray(shape, dtype=dtype, buffer=buf, offset=off)
            off += a.nbytes
            return a
        self.ctl = take(np.float64, len(CTL))
        self.st = take(np.float64, len(ST))
        self.inbox = take(np.float64, (N_INBOX, IN_W))
        self.states = take(np.float64, (N_STATES, ST_W))
        self.hist = take(np.int64, LatenessStats.FINE + LatenessStats.COARSE + 1)
        self.text = take(np.uint8, TEXT)
        self.c = {n: i for i, n in enumerate(CTL)}
        self.s = {n: i for i, n in enumerate(ST)}
        self.sent = {}          # parent side: period -> the row last written for it

    @classmethod
    def nbytes(cls):
        return 8 * (len(CTL) + len(ST) + N_INBOX * IN_W + N_STATES * ST_W
                    + LatenessStats.FINE + LatenessStats.COARSE + 1) + TEXT

    @classmethod
    def create(cls):
        """A new block, zeroed, the drive enabled (the host says otherwise)."""
        fd = os.memfd_create("fivebar_servo", 0)
        os.ftruncate(fd, cls.nbytes())
        link = cls(fd)
        link.set_ctl(enable=1.0)
        return link

    def get(self, name):
        return self.st[self.s[name]]

    def started(self) -> bool:
        """The loop has run its first period (it may have stopped since)."""
        return self.get("state") != WAITING

    def set_ctl(self, **kw):
        for k, v in kw.items():
            self.ctl[self.c[k]] = v

    # --- parent side --------------------------------------------------------------------------
    def put_commands(self, rows: np.ndarray, accept=None) -> int:
        """Append command rows (IN_W columns); returns how many were taken. A row equal to the
        one already written for its period (a re-sent window: the planner re-sends its horizon
        on every repeated tick while the loop starts) is taken without a write, so the inbox holds
        each command once and a slow start cannot fill it; a different one (a conflict) is
        written, for the loop to count. Only rows within accept = (first, last) period, where
        the loop takes them, are remembered: one it refuses (too far ahead) is written again
        when re-sent. Full only if the loop has stopped reading."""
        sent = self.sent
        lo, hi = accept if accept is not None else (-1, -1)
        fresh, before = [], []
        for j, r in enumerate(rows.tolist()):
            k = int(r[0])
            if sent.get(k) != r:
                fresh.append(j)
                if lo <= k <= hi:
                    before.append((k, sent.get(k)))
                    sent[k] = r
        if len(sent) > 2 * N_INBOX:
            newest = max(sent)
            for k in [k for k in sent if k < newest - N_INBOX]:
                del sent[k]
        dup = len(rows) - len(fresh)
        rows = rows[fresh]
        n = self._append(rows)
        unwritten = {int(r[0]) for r in rows[n:].tolist()}
        for k, prev in reversed(before):        # not written: the last row written stands
            if k in unwritten:
                if prev is None:
                    sent.pop(k, None)
                else:
                    sent[k] = prev
        return n + dup

    def put_latest(self, rows: np.ndarray) -> bool:
        """Append unstamped command rows (k = UNSTAMPED); every one is written, also one equal
        to the last (a command held by its sender is still a new command for its period). False
        when the inbox is full."""
        return self._append(rows) == len(rows)

    def _append(self, rows: np.ndarray) -> int:
        """Write rows at the inbox's head as far as there is room; how many were written."""
        head = int(self.ctl[self.c["in_head"]])
        n = min(len(rows), N_INBOX - (head - int(self.get("in_tail"))))
        for j in range(n):
            self.inbox[(head + j) % N_INBOX] = rows[j]
        self.ctl[self.c["in_head"]] = head + n
        return n

    def read_states(self, since: int, limit: int = N_STATES):
        """(rows of periods written from `since` on, at most `limit` of them, lost) where lost
        counts rows overwritten before they were read."""
        head = int(self.get("st_head"))
        lost = max(0, head - N_STATES - since)
        first = since + lost
        if first >= head:
            return np.empty((0, ST_W)), lost
        idx = np.arange(first, min(head, first + limit)) % N_STATES
        rows = self.states[idx].copy()
        again = int(self.get("st_head"))
        torn = max(0, again - N_STATES - first)     # overwritten while copying
        return rows[torn:], lost + torn

    def text_message(self):
        n = int(self.get("text_len"))
        return bytes(self.text[:n]).decode("utf-8", "replace")

    def lateness(self) -> LatenessStats:
        st = LatenessStats(self.hist)
        st.count = int(self.get("lat_count"))
        st.max_ns = int(self.get("lat_max"))
        st.overruns = int(self.get("lat_overruns"))
        return st

    def close(self):
        try:
            self.mm.close()
        except BufferError:       # views still alive: the mapping goes with the process
            pass
        os.close(self.fd)


def start(link: ServoLink, config: dict) -> subprocess.Popen:
    """The servo process: `python -m fivebar_sim.servo FD`, config on stdin; it dies with us."""
    proc = subprocess.Popen([sys.executable, "-m", "fivebar_sim.servo", str(link.fd)],
                            pass_fds=(link.fd,), stdin=subprocess.PIPE)
    proc.stdin.write(pickle.dumps(config))
    proc.stdin.close()
    return proc


def make_drive(robot, drive_params, rate, cfg):
    """The plant at rest at cfg['initial_position'] and the drive on it (the node's parameters
    cfg). ValueError / KinematicsError name what is wrong."""
    limit = cfg["torque_limit"]
    plant = Plant(robot, 1.0 / rate, cfg["substeps"], cfg["hold"], limit if limit > 0 else None,
                  cfg["c_motor"], cfg["c_link"], cfg["kp"], cfg["kd"], cfg["servo_update"],
                  drive=drive_params, kp_link=cfg["kp_link"], kd_link=cfg["kd_link"])
    plant.reset_at_rest(*cfg["initial_position"])
    max_ahead = max(1, int(round(cfg["command_horizon_max"] * rate)))
    return plant, Drive(plant, max_ahead, cfg["underrun_hold"])


def configured_drive(robot, drive_params, rate, cfg):
    """make_drive for a node's configure: ParameterError names the parameter that is wrong
    (initial_position out of reach, drive.*, a start_buffer beyond command_horizon_max)."""
    from fivebar_dynamics.kinematics import KinematicsError
    from fivebar_dynamics.params import ParameterError
    try:
        plant, drive = make_drive(robot, drive_params, rate, cfg)
    except KinematicsError as e:            # a ValueError too: first
        raise ParameterError(f"parameter 'initial_position' = "
                             f"{list(cfg['initial_position'])}: {e}") from None
    except ValueError as e:
        raise ParameterError(f"parameters 'drive.*': {e}") from None
    if max(1, int(round(cfg["start_buffer"] * rate))) > drive.buffer.max_ahead:
        raise ParameterError(f"parameter 'start_buffer' = {cfg['start_buffer']!r} is invalid: "
                             f"must be <= command_horizon_max = {cfg['command_horizon_max']!r} s")
    return plant, drive


def command_rows(stamps_k, q, qd, tau) -> np.ndarray:
    """Inbox rows from a decoded window: period indices, positions/velocities/efforts per point
    (2 motor columns, optionally then 2 link columns)."""
    n = len(stamps_k)
    rows = np.zeros((n, IN_W))
    rows[:, 0] = stamps_k
    rows[:, 1:3] = q[:, :2]
    rows[:, 3:5] = qd[:, :2]
    rows[:, 5:7] = tau[:, :2]
    if q.shape[1] == 4:
        rows[:, 7:9] = q[:, 2:]
        rows[:, 9:11] = qd[:, 2:]
        rows[:, 11] = 1.0
    return rows


def rest_commands(plant) -> tuple:
    """Two commands that hold `plant` where it rests (references its own motor and link
    angles, no feedforward), the first with a link reference, the second without: the code
    paths of a period, with the servo's feedback at 0."""
    qa, _, q, _ = plant._drive_state()
    qa, q, zero = tuple(map(float, qa)), tuple(map(float, q)), (0.0, 0.0)
    return Command(qa, zero, zero, q, zero), Command(qa, zero, zero)


class ServoLoop:
    """The child's loop: takes the inbox into the drive's buffer, waits for `go` and start_periods
    of commands, then steps period k at t0 + k * period on the monotonic clock."""

    def __init__(self, link: ServoLink, config: dict):
        self.link = link
        self.cfg = config
        self.plant, self.drive = make_drive(config["robot"], config["drive"], config["rate"],
                                            config["params"])
        self.period_ns = config["period_ns"]
        self.k = 0
        self.in_tail = 0
        self.unstamped = 0          # forward-form commands taken
        self.gen = 0
        self.resets = 0             # the last reset count acted on
        self.text_seq = 0
        self.lateness = LatenessStats(link.hist)
        self._out = np.zeros(N_OUT)
        self.ppid = os.getppid()
        self.warm_up()

    def warm_up(self):
        """Every compiled kernel and code path of a period run once on a copy of the drive, so
        that no first period loads or compiles code. Its commands hold the plant where it rests
        (references 0 made the motor PD's first torque kp n q_d, about 1e6 N m: a realtime run
        with motor gains died before its first period)."""
        import copy
        plant = copy.deepcopy(self.plant)
        drive = Drive(plant, 4, 1)
        for k, cmd in enumerate(rest_commands(plant)):
            drive.buffer.insert(k, cmd, 0)
        for k in range(4):
            drive.step(k)
            outputs(plant.prm, plant.y, self._out)
        self.lateness.add(0, self.period_ns)
        self.lateness.hist[:] = 0
        self.lateness.count = self.lateness.max_ns = 0

    def say(self, text: str):
        b = text.encode()[:TEXT]
        self.link.text[:len(b)] = np.frombuffer(b, dtype=np.uint8)
        self.link.st[self.link.s["text_len"]] = len(b)
        self.text_seq += 1
        self.link.st[self.link.s["text_seq"]] = self.text_seq

    def _set(self, name, v):
        self.link.st[self.link.s[name]] = v

    def take_inbox(self, limit=None) -> int:
        """Inbox rows into the drive's buffer (at most limit); how many were taken."""
        link = self.link
        head = int(link.ctl[link.c["in_head"]])
        n = head - self.in_tail if limit is None else min(head - self.in_tail, limit)
        if n <= 0:
            return 0
        rows = link.inbox[np.arange(self.in_tail, self.in_tail + n) % N_INBOX].tolist()
        self.in_tail += n
        self._set("in_tail", self.in_tail)
        buf = self.drive.buffer
        for r in rows:
            k = int(r[0])
            cmd = (Command((r[1], r[2]), (r[3], r[4]), (r[5], r[6]), (r[7], r[8]), (r[9], r[10]))
                   if r[11] else Command((r[1], r[2]), (r[3], r[4]), (r[5], r[6])))
            if k == UNSTAMPED:
                buf.latest(cmd, self.k)
                self.unstamped += 1
                self._set("unstamped", self.unstamped)
                continue
            why = buf.insert(k, cmd, self.k)
            if why is not None:
                name = "too_far" if why == "too far ahead" else why
                self._set(name, self.link.get(name) + 1)
                if name != "duplicate":
                    self._set("last_reject_k", k)
        return n

    def apply_ctl(self):
        c = self.link.ctl
        i = self.link.c
        gen = int(c[i["gen"]])
        if gen == self.gen:
            return
        self.gen = gen
        self.plant.set_gains(c[i["kp1"]:i["kp2"] + 1].copy(), c[i["kd1"]:i["kd2"] + 1].copy(),
                             c[i["kpl1"]:i["kpl2"] + 1].copy(), c[i["kdl1"]:i["kdl2"] + 1].copy())
        lim = c[i["torque_limit"]]
        self.plant.set_torque_limit(lim if lim > 0 else None)
        self.drive.underrun_hold = int(c[i["underrun_hold"]])
        d = self.drive
        if c[i["enable"]] < 0.5:
            d.disable()
        elif d.state == "inactive":
            d.enable()
        if int(c[i["reset"]]) != self.resets:
            self.resets = int(c[i["reset"]])
            if d.state == "fault":
                d.enable()
        if self.link.get("state") == FAULT and d.state == "running":
            self.say("fault cleared")
            self._set("state", RUNNING)
        self._set("enabled", float(d.state != "inactive"))

    def write_state(self):
        """State row of t_k (after k periods)."""
        p = self.plant
        st = outputs(p.prm, p.y, self._out)
        if st != 0:
            p.joint_outputs()                   # raises PlantError with the plant's text
        k = self.k
        row = self.link.states[k % N_STATES]
        row[ROW_K] = k
        row[ROW_Y:ROW_Y + N_STATE] = p.y
        row[ROW_APPLIED:ROW_APPLIED + 2] = p.applied
        row[ROW_OUT:] = self._out
        self._set("st_head", k + 1)

    def publish_status(self):
        d, p, lat = self.drive, self.plant, self.lateness
        s, st = self.link.s, self.link.st
        st[s["k"]] = self.k
        st[s["underruns"]] = d.underruns
        st[s["faults"]] = d.faults
        st[s["saturated"]] = p.saturated_periods
        st[s["lat_count"]] = lat.count
        st[s["lat_max"]] = lat.max_ns
        st[s["lat_overruns"]] = lat.overruns
        st[s["wall_last"]] = time.monotonic_ns()

    def _orphaned(self):
        return os.getppid() != self.ppid or self.link.ctl[self.link.c["stop"]]

    def run(self):
        link = self.link
        self.apply_ctl()
        self.write_state()
        ahead = 0
        while not self._orphaned():                     # before the first period
            self.apply_ctl()
            if self.take_inbox():
                ahead = self.drive.buffer.ahead(0)
                self._set("ahead", ahead)
            # forward-form commands fill one period at most: the first one is enough
            if link.ctl[link.c["go"]] and (ahead >= self.cfg["start_periods"]
                                           or (self.unstamped and ahead)):
                break
            time.sleep(0.0005)
        if self._orphaned():
            return
        self.take_inbox()           # what came between the last look and `go`, for period 0 too
        self.set_priority()
        gc.collect()
        gc.freeze()
        gc.disable()                # the loop allocates little; collections only between periods
        t0 = first_deadline(time.monotonic_ns(), self.period_ns)
        self._set("wall_first", t0)
        self._set("state", RUNNING)
        max_k = self.cfg["max_periods"]
        period = self.period_ns
        spin = self.cfg["spin_ns"]
        while not self._orphaned():
            deadline = t0 + self.k * period
            now = time.monotonic_ns()
            if deadline - now > spin:
                time.sleep((deadline - now - spin) * 1e-9)
            while now < deadline:               # the last spin_margin: polling the clock
                now = time.monotonic_ns()
            self.lateness.add(now - deadline, period)
            before = self.drive.state
            try:
                self.drive.step(self.k)
                self.k += 1
                self.write_state()
            except PlantError as e:
                self.say(f"plant stopped: {e}")
                self._set("state", STOPPED)
                self.publish_status()
                break
            if self.drive.state == "fault" and before != "fault":
                self.say(self.drive.fault)
                self._set("fault_time", self.drive.fault_time)     # before the state: read with it
                self._set("state", FAULT)
            self.apply_ctl()
            self.take_inbox(ROWS_PER_PERIOD)
            self.publish_status()
            if self.k % 256 == 0:
                self._set("ahead", self.drive.buffer.ahead(self.k))
                if self.k % 1024 == 0:
                    gc.collect(0)
            if max_k and self.k >= max_k:
                break
        self._set("ahead", self.drive.buffer.ahead(self.k))
        self.publish_status()
        self._set("state", self.link.get("state") if self.link.get("state") in (FAULT, STOPPED)
                  else ENDED)
        while not self._orphaned():                     # done: keep the status readable
            time.sleep(0.01)

    def set_priority(self):
        """SCHED_FIFO and locked memory when configured (a refusal is reported, not fatal)."""
        prio = self.cfg["priority"]
        if prio <= 0:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
            note = f"servo loop on SCHED_FIFO priority {prio}"
        except (PermissionError, OSError) as e:
            self.say(f"warning: realtime_priority {prio} not granted ({e}): normal scheduling")
            return
        try:
            import ctypes
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            if libc.mlockall(1 | 2) != 0:                     # MCL_CURRENT | MCL_FUTURE
                raise OSError(ctypes.get_errno(), os.strerror(ctypes.get_errno()))
        except OSError as e:
            note += f"; memory not locked ({e})"
        self.say(note)


def first_deadline(now_ns: int, period_ns: int) -> int:
    """Period 0 starts at the first multiple of the period on the monotonic clock at least one
    period after now_ns: the periods of every run, and of every loop on the host at that rate,
    start at the same instants of that clock (as distributed clocks align the cycles of drives on
    one bus), whatever the start-up took."""
    return (now_ns // period_ns + 2) * period_ns


def main():
    die_with_parent(signal.SIGKILL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)       # the node stops us through `stop`
    fd = int(sys.argv[1])
    config = pickle.loads(sys.stdin.buffer.read())
    link = ServoLink(fd)
    loop = ServoLoop(link, config)
    loop.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
