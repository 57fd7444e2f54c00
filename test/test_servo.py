"""The servo loop in its own process (fivebar_sim.servo): the same trajectory as the drive run in
this process, commands applied by stamp whatever their order in the inbox, parameters taken
between periods, the rings' accounting, and the node's report when that process dies."""
import os
import signal
import time

import numpy as np
import pytest

from fivebar_dynamics.harmonic_drive import DriveParams
from fivebar_sim import servo
from fivebar_sim.drive import Command

from rosutil import domain_id, node, wait_for

RATE = 1000.0
CFG = dict(torque_limit=0.0, substeps=10, hold="zoh", c_motor=0.0, c_link=0.0, kp=[300.0, 300.0],
           kd=[2.0, 2.0], servo_update="stage", kp_link=[0.0, 0.0], kd_link=[0.0, 0.0],
           initial_position=[0.1, 0.345], command_horizon_max=2.0, underrun_hold=10)


def _commands(plant, n):
    """n periods: a motor reference ramping away from rest at 0.5 rad/s, a torque wave."""
    qa0 = plant.y[4:6].copy()
    t = np.arange(n + 1) / RATE
    q = qa0[None, :] + 0.5 * t[:, None] * np.array([1.0, -1.0])
    qd = np.tile([0.5, -0.5], (n + 1, 1))
    tau = 0.3 * np.sin(2 * np.pi * 5 * t)[:, None] * np.array([1.0, 0.5])
    return q, qd, tau


def _start(paper, n, ctl=None, spin_ns=0, params=None, drive=None):
    params = params or CFG
    link = servo.ServoLink.create()
    link.set_ctl(**dict(dict(kp1=params["kp"][0], kp2=params["kp"][1], kd1=params["kd"][0],
                             kd2=params["kd"][1], underrun_hold=params["underrun_hold"]),
                        **(ctl or {})))
    link.set_ctl(gen=1)
    proc = servo.start(link, dict(robot=paper, drive=drive or DriveParams(), rate=RATE,
                                  period_ns=int(1e9 / RATE), params=params, start_periods=n,
                                  priority=0, max_periods=n, spin_ns=spin_ns))
    return link, proc


def _finish(link, proc, n):
    assert wait_for(lambda: link.get("state") == servo.ENDED, timeout=60), link.text_message()
    rows, lost = link.read_states(0)
    link.set_ctl(stop=1)
    assert proc.wait(timeout=10) == 0
    assert lost == 0 and rows[:, servo.ROW_K].tolist() == list(range(n + 1))
    return rows


@pytest.mark.parametrize("spin_ns", [0, 200_000])
def test_servo_process_follows_the_local_drive_bit_for_bit(paper, spin_ns):
    """Commands written into the inbox in a shuffled order, the clock started by `go` (sleeping
    to each deadline, or polling its last 0.2 ms): every state row equals the drive stepped here
    with the same commands in period order."""
    n = 300
    plant, drive = servo.make_drive(paper, DriveParams(), RATE, CFG)
    q, qd, tau = _commands(plant, n)
    ks = np.arange(n + 1)
    link, proc = _start(paper, n, spin_ns=spin_ns)
    order = np.random.default_rng(3).permutation(n + 1)
    for chunk in np.array_split(order, 7):
        assert link.put_commands(servo.command_rows(ks[chunk], q[chunk], qd[chunk],
                                                    tau[chunk])) == len(chunk)
    time.sleep(0.2)
    assert not link.started()                             # it waits for go
    link.set_ctl(go=1)
    rows = _finish(link, proc, n)
    for k in range(n + 1):
        drive.buffer.insert(k, Command(tuple(q[k]), tuple(qd[k]), tuple(tau[k])), 0)
    for k in range(n):
        assert np.array_equal(rows[k, servo.ROW_Y:servo.ROW_Y + 12], plant.y), k
        drive.step(k)
    assert np.array_equal(rows[n, servo.ROW_Y:servo.ROW_Y + 12], plant.y)
    assert np.array_equal(rows[n, servo.ROW_APPLIED:servo.ROW_APPLIED + 2], plant.applied)
    assert link.get("underruns") == 0 and link.get("late") == 0
    # on deadlines: period n - 1 cannot start before (n - 1) periods of wall time; period 0 on a
    # multiple of the period of the monotonic clock
    assert link.get("wall_last") - link.get("wall_first") >= (n - 1) * 1e9 / RATE
    assert int(link.get("wall_first")) % round(1e9 / RATE) == 0
    lat = link.lateness()
    assert lat.count == n and lat.summary()["periods"] == n


def test_the_warm_up_holds_the_plant_at_rest_under_the_studys_motor_gains(paper):
    """The servo's warm-up commands (rest_commands) reference the plant's own angles: four
    periods under the recommended motor PD (kp 20000 N m/rad) leave the plant exactly at rest
    with no torque. (References 0 made the first torque kp n q_d, about 1e6 N m: with the
    catalog drives the realtime drives died before their first period whenever the motor gains
    were on.) Then a servo process with those gains and drives runs its commands to the end."""
    from fivebar_sim.drive import Drive
    pd = dict(CFG, kp=[20000.0, 20000.0], kd=[50.0, 50.0])
    plant, _ = servo.make_drive(paper, DriveParams(), RATE, pd)
    y0 = plant.y.copy()
    drive = Drive(plant, 4, 1)
    for k, cmd in enumerate(servo.rest_commands(plant)):
        drive.buffer.insert(k, cmd, 0)
    for k in range(4):
        drive.step(k)
        assert np.array_equal(plant.applied, [0.0, 0.0])
    assert np.max(np.abs(plant.y - y0)) == 0.0
    n = 100
    q, qd, tau = _commands(plant, n)
    link, proc = _start(paper, n, params=pd, drive=DriveParams.catalog())
    assert link.put_commands(servo.command_rows(np.arange(n + 1), q, qd, tau)) == n + 1
    link.set_ctl(go=1)
    _finish(link, proc, n)


def test_first_deadline_is_a_multiple_of_the_period_at_least_a_period_ahead():
    rng = np.random.default_rng(5)
    for period in (500_000, 1_000_000, 333_333):
        for now in rng.integers(0, 10 ** 15, 200).tolist() + [0, period, 7 * period - 1]:
            t0 = servo.first_deadline(now, period)
            assert t0 % period == 0 and period < t0 - now <= 2 * period


def test_servo_process_takes_its_parameters_and_counts_rejections(paper):
    """A torque limit written before the start saturates every period at the limit; commands for
    periods already applied are counted late, a different command for a buffered period as a
    conflict, one beyond the horizon as too far ahead."""
    n = 100
    plant, _ = servo.make_drive(paper, DriveParams(), RATE, CFG)
    q, qd, tau = _commands(plant, n)
    tau[:] = [2.0, -2.0]
    ks = np.arange(n + 1)
    link, proc = _start(paper, n, ctl=dict(torque_limit=0.25, kp1=0.0, kp2=0.0, kd1=0.0,
                                           kd2=0.0))
    link.put_commands(servo.command_rows(ks, q, qd, tau))
    other = tau[5:6] + 1.0
    link.put_commands(servo.command_rows(ks[5:6], q[5:6], qd[5:6], other))     # conflict
    link.put_commands(servo.command_rows(np.array([5000]), q[:1], qd[:1], tau[:1]))
    link.set_ctl(go=1)
    rows = _finish(link, proc, n)
    assert np.allclose(rows[1:, servo.ROW_APPLIED:servo.ROW_APPLIED + 2], [0.25, -0.25])
    assert link.get("saturated") == n
    assert link.get("conflict") == 1 and link.get("too_far") == 1


def test_unstamped_commands_start_the_loop_and_the_latest_wins(paper):
    """Forward-form commands (no stamp, as ros2_control forwards them): two written before the
    start, the second wins for period 0, and it alone starts a loop that waits for n periods of
    stamped commands; with no newer one it is held (an underrun each period, within
    underrun_hold), and no conflict is counted."""
    n = 50
    link, proc = _start(paper, n, ctl=dict(kp1=0.0, kp2=0.0, kd1=0.0, kd2=0.0,
                                           underrun_hold=n + 10))
    qa = servo.make_drive(paper, DriveParams(), RATE, CFG)[0].y[4:6]
    for tau in ((0.5, 0.5), (0.2, -0.1)):
        assert link.put_latest(servo.command_rows([servo.UNSTAMPED], qa[None], np.zeros((1, 2)),
                                                  np.array([tau])))
    link.set_ctl(go=1)
    rows = _finish(link, proc, n)
    # the applied torque is the mean over the period's stages: 0.2 to the last bit or two
    assert np.allclose(rows[1:, servo.ROW_APPLIED:servo.ROW_APPLIED + 2],
                       np.tile([0.2, -0.1], (n, 1)), rtol=0.0, atol=1e-15)
    assert link.get("unstamped") == 2 and link.get("conflict") == 0
    assert link.get("underruns") == n - 1 and link.get("faults") == 0


def test_a_resent_horizon_takes_the_inbox_once():
    """While the loop starts (not reading yet), the planner re-sends its 1 s horizon on every
    repeated tick: 40 copies of 1000 periods fill no inbox (before: 16 commands dropped, up to
    381 under load)."""
    link = servo.ServoLink.create()
    ks = np.arange(1000)
    q = np.zeros((1000, 2))
    for _ in range(40):
        assert link.put_commands(servo.command_rows(ks, q, q, q), (0, 2000)) == 1000
    assert int(link.ctl[link.c["in_head"]]) == 1000
    # beyond where the loop takes them (too far ahead, refused): written again when re-sent
    far = servo.command_rows(np.arange(3000, 3010), q[:10], q[:10], q[:10])
    assert link.put_commands(far, (0, 2000)) == 10 and link.put_commands(far, (0, 2000)) == 10
    assert int(link.ctl[link.c["in_head"]]) == 1020


def test_servo_rings_account_for_what_they_cannot_hold():
    link = servo.ServoLink.create()
    rows = np.zeros((servo.N_INBOX + 5, servo.IN_W))
    rows[:, 0] = np.arange(len(rows))                       # one row per period
    everywhere = (0, 10 ** 7)
    assert link.put_commands(rows, everywhere) == servo.N_INBOX     # nobody reads: full
    assert link.put_commands(rows[:1], everywhere) == 1      # written already: no second write
    new = rows[:1].copy()
    new[0, 0] = 10 ** 6
    assert link.put_commands(new, everywhere) == 0           # full for anything new
    other = rows[:1].copy()
    other[0, 1] = 0.5
    assert link.put_commands(other, everywhere) == 0         # a conflict needs room too
    link.st[link.s["in_tail"]] = 10
    assert link.put_commands(rows, everywhere) == len(rows)  # the 5 that did not fit, now
    assert int(link.ctl[link.c["in_head"]]) == servo.N_INBOX + 5
    n = servo.N_STATES + 37
    for k in range(n):
        link.states[k % servo.N_STATES, servo.ROW_K] = k
    link.st[link.s["st_head"]] = n
    got, lost = link.read_states(0)
    assert lost == 37 and got[:, servo.ROW_K].tolist() == list(range(37, n))
    got, lost = link.read_states(n - 3)
    assert lost == 0 and got[:, servo.ROW_K].tolist() == [n - 3, n - 2, n - 1]
    got, lost = link.read_states(0, 5)          # a bounded turn: the oldest kept rows first
    assert lost == 37 and got[:, servo.ROW_K].tolist() == list(range(37, 42))
    got, lost = link.read_states(n - 3, 20)
    assert lost == 0 and got[:, servo.ROW_K].tolist() == [n - 3, n - 2, n - 1]
    link.close()


@pytest.mark.realtime
@pytest.mark.ros
def test_a_dead_servo_process_stops_the_drives_and_says_so(paper):
    """SIGKILL of the servo loop's process (as a crashed drive): the node reports an ERROR
    diagnostic naming it, and keeps serving."""
    from test_realtime import _Client
    d = domain_id()
    sim = node("joint_sim_node", "-p", "joint_sim_node:mode:=realtime",
               "-p", "joint_sim_node:diagnostics_period:=0.01",
               "-p", "joint_sim_node:wait_for_subscribers:=1", domain=d)
    c = _Client(d)
    try:
        assert wait_for(lambda: c.pub.get_subscription_count() > 0 and c.diag, spin=c.spin,
                        timeout=30)
        pid = int(c.diag[-1][2]["servo_pid"])
        os.kill(pid, signal.SIGKILL)
        assert wait_for(lambda: any(lvl == 2 and "servo process exited with status -9" in m
                                    for lvl, m, _ in c.diag), spin=c.spin, timeout=30)
        assert sim.p.poll() is None
    finally:
        c.close()
        sim.stop()


@pytest.fixture(autouse=True)
def _no_stray_children():
    yield
    assert not [p for p in os.listdir("/proc") if p.isdigit()
                and _is_servo_of_this_test(int(p))]


def _is_servo_of_this_test(pid):
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            cmd = f.read().split(b"\0")
        with open(f"/proc/{pid}/stat") as f:
            ppid = int(f.read().rsplit(")", 1)[1].split()[1])
    except OSError:
        return False
    return b"fivebar_sim.servo" in cmd and ppid == os.getpid()
