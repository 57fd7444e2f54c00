"""The drive around the plant, offline: servo PD against the linearised closed chain, commands
applied by stamp, underrun hold then the safe stop, the brake's energy account, lateness stats."""
import math

import numpy as np
import pytest
from scipy.linalg import expm

from fivebar_dynamics.feedforward import feedforward_jets
from fivebar_dynamics.kinematics import leg_jets
from fivebar_sim.drive import Command, Drive, LatenessStats
from fivebar_sim.plant import Plant

C0 = (0.1, 0.345)


def _link_inertia(p, x, y):
    """Joint-space link inertia M_q at rest at C, from the core's inverse dynamics (dynamics.py):
    at zero velocity the link torques are W = M_q qdd = M_q K xdd, K = dq/dx from the IK jets."""
    Wx = np.empty((2, 2))
    K = np.empty((2, 2))
    for j in range(2):
        a = [0.0, 0.0]
        a[j] = 1.0
        c = ([x, 0.0, a[0] / 2, 0.0, 0.0], [y, 0.0, a[1] / 2, 0.0, 0.0])
        _, _, _, W, _, _ = feedforward_jets(p, c, rigid=False)
        Wx[:, j] = (W[0][0], W[1][0])
        v = ([x, a[0]], [y, a[1]])
        lj = leg_jets(p, v)
        K[:, j] = (lj.q1[1], lj.q2[1])
    return Wx @ np.linalg.inv(K)


def _linear_response(p, kp, kd, delta, t):
    """Motor angle deviations of the linearised chain: I_a th'' = kp (delta - th) - kd th' -
    (k/n)(q + th/n), M_q q'' = -k (q + th/n), from rest (matrix exponential)."""
    M = _link_inertia(p, *C0)
    Mi = np.linalg.inv(M)
    k, n, Ia = p.k, p.n, p.I_a
    A = np.zeros((8, 8))
    A[0:4, 4:8] = np.eye(4)
    A[4:6, 0:2] = -k * Mi
    A[4:6, 2:4] = -k / n * Mi
    A[6:8, 0:2] = -(k / n) / Ia * np.eye(2)
    A[6:8, 2:4] = -(kp + k / n ** 2) / Ia * np.eye(2)
    A[6:8, 6:8] = -kd / Ia * np.eye(2)
    b = np.zeros(8)
    b[6:8] = kp * np.asarray(delta) / Ia
    # z' = A z + b from z = 0: z(t) = A^-1 (e^{At} - I) b, through the augmented exponential
    Aug = np.zeros((9, 9))
    Aug[:8, :8] = A
    Aug[:8, 8] = b
    return np.array([expm(Aug * ti)[:8, 8][2:4] for ti in t])


@pytest.mark.parametrize("update", ["stage", "period"])
def test_servo_pd_against_the_linearised_chain(paper, update):
    """A motor held at a reference step by the drive PD (gains and inertia known) moves as the
    linear 4-DOF model of motors, springs and link inertia says; the digital (per period) servo
    is close to it at 1 ms."""
    kp, kd, delta = 20.0, 0.4, (2e-4, -1e-4)
    pl = Plant(paper, substeps=10, kp=(kp, kp), kd=(kd, kd), servo_update=update)
    pl.reset_at_rest(*C0)
    qa0 = pl.y[4:6].copy()
    ref = np.array([qa0[0] + delta[0], qa0[1] + delta[1], 0.0, 0.0])
    out = []
    for _ in range(300):
        pl.step((0.0, 0.0), ref, ref)
        out.append(pl.y[4:6] - qa0)
    t = (np.arange(300) + 1) * 1e-3
    lin = _linear_response(paper, kp, kd, delta, t)
    err = np.max(np.abs(np.array(out) - lin)) / max(abs(d) for d in delta)
    assert np.max(np.abs(lin)) > 0.5 * max(abs(d) for d in delta)       # it really moves
    assert err < (1e-5 if update == "stage" else 5e-2)      # measured 9e-8 and 9e-3


def test_zero_gains_are_the_paper_feedforward(paper):
    """With gains 0 the reference has no effect: the same state as a plain feedforward step."""
    a = Plant(paper)
    b = Plant(paper, kp=(0.0, 0.0), kd=(0.0, 0.0))
    for pl in (a, b):
        pl.reset_at_rest(*C0)
    for k in range(50):
        tau = (math.sin(k * 0.1), 0.5)
        a.step(tau)
        b.step(tau, (1.0, 2.0, 3.0, 4.0), (5.0, 6.0, 7.0, 8.0))
    assert np.array_equal(a.y, b.y)


def _commands(n):
    return [Command((0.1 * k, -0.1 * k), (0.01, 0.02), (math.sin(0.3 * k),
                                                        math.cos(0.2 * k))) for k in range(n)]


def test_commands_are_applied_by_stamp_whatever_the_arrival_order(paper, rng):
    cmds = _commands(60)
    states = []
    for order in (np.arange(60), rng.permutation(60)):
        pl = Plant(paper, kp=(5.0, 5.0), kd=(0.1, 0.1))
        pl.reset_at_rest(*C0)
        dr = Drive(pl, max_ahead=100, underrun_hold=0)
        for k in order:
            assert dr.buffer.insert(int(k), cmds[k], 0) is None
        for k in range(60):
            assert dr.step(k) is cmds[k]
        states.append(pl.y.copy())
    assert np.array_equal(states[0], states[1])
    # the same by hand: each period with its reference and the next one's
    pl = Plant(paper, kp=(5.0, 5.0), kd=(0.1, 0.1))
    pl.reset_at_rest(*C0)
    for k in range(60):
        nxt = cmds[k + 1].ref() if k + 1 < 60 else None
        pl.step(cmds[k].tau_ff, cmds[k].ref(), nxt)
    assert np.array_equal(pl.y, states[0])


def test_buffer_refuses_late_and_far_commands_and_knows_retransmissions(paper):
    pl = Plant(paper)
    pl.reset_at_rest(*C0)
    dr = Drive(pl, max_ahead=10, underrun_hold=0)
    cmds = _commands(5)
    for k in range(3):
        dr.buffer.insert(k, cmds[k], 0)
    dr.step(0)
    dr.step(1)
    assert dr.buffer.insert(0, cmds[0], 2) == "duplicate"
    assert dr.buffer.insert(1, cmds[4], 2) == "late"
    assert dr.buffer.insert(13, cmds[4], 2) == "too far ahead"
    assert dr.buffer.insert(12, cmds[4], 2) is None
    assert dr.buffer.insert(2, cmds[2], 2) is None                 # the same again: no conflict
    assert dr.buffer.insert(2, cmds[3], 2) == "conflict"           # another one: taken, flagged
    assert dr.buffer.peek(2) == cmds[3]


def test_underrun_holds_then_stops_safely(paper):
    hold = 4
    pl = Plant(paper)
    pl.reset_at_rest(*C0)
    dr = Drive(pl, max_ahead=100, underrun_hold=hold)
    cmds = [Command((pl.y[4], pl.y[5]), (0.0, 0.0), (2.0, -1.0))] * 20
    for k, c in enumerate(cmds):
        dr.buffer.insert(k, c, 0)
    E0 = pl.energy()
    for k in range(20):
        dr.step(k)
    assert dr.state == "running" and dr.underruns == 0
    for k in range(20, 20 + hold):
        dr.step(k)
        assert dr.state == "running"                     # holding the last command
        assert pl.applied == pytest.approx((2.0, -1.0))
    dr.step(20 + hold)
    assert dr.state == "fault" and "underrun" in dr.fault and dr.faults == 1
    assert dr.fault_time == pytest.approx((20 + hold) * pl.period, abs=1e-12)
    assert dr.underruns == hold + 1
    assert pl.braked and tuple(pl.y[6:8]) == (0.0, 0.0)
    for k in range(21 + hold, 400):
        dr.step(k)
    assert tuple(pl.applied) == (0.0, 0.0) and tuple(pl.y[6:8]) == (0.0, 0.0)
    # torque off, motors locked: the links swing on the springs; nothing is lost unaccounted
    assert abs(pl.energy() - E0 - pl.y[8] + pl.y[9]) <= 1e-9 * max(1.0, abs(pl.y[8]))
    assert dr.step(400) is None and dr.state == "fault"  # latched


def test_brake_on_rigid_joints_stops_the_links(paper):
    rigid = paper.replace(k=math.inf)
    pl = Plant(rigid)
    pl.reset_at_rest(*C0)
    for _ in range(100):
        pl.step((1.0, 1.0))
    T = pl.joint_outputs()["T_links"] + pl.joint_outputs()["T_motors"]
    assert T > 0
    d0 = pl.y[9]
    pl.brake()
    y = pl.y[:4].copy()
    for _ in range(100):
        pl.step((5.0, 5.0))
    assert np.array_equal(pl.y[:2], y[:2]) and tuple(pl.y[2:4]) == (0.0, 0.0)
    assert pl.y[9] - d0 == pytest.approx(T, rel=1e-12)


def test_lateness_percentiles_and_overruns():
    st = LatenessStats()
    for v in range(1, 101):
        st.add(v * 1000, 1_000_000)            # 1 .. 100 us
    st.add(2_500_000, 1_000_000)               # a 2.5 ms stall: one overrun
    s = st.summary()
    assert s["periods"] == 101 and s["overruns"] == 1 and s["max_us"] == 2500.0
    assert s["p50_us"] == pytest.approx(51.0, abs=1.0) and s["p99_us"] == pytest.approx(100.0,
                                                                                        abs=1.0)


def test_disable_mid_motion_then_enable_and_clear_a_fault(paper):
    """Disabled mid-motion: torque off, motors locked at once, the links swing on the springs
    with the energy accounted for; the commands of the periods in between are dropped and the
    next one is applied on enable. A latched fault is cleared by enable as well."""
    pl = Plant(paper)
    pl.reset_at_rest(*C0)
    dr = Drive(pl, max_ahead=1000, underrun_hold=2)
    for k in range(600):
        dr.buffer.insert(k, Command((pl.y[4], pl.y[5]), (0.0, 0.0), (3.0, -2.0 + k * 1e-3)), 0)
    E0 = pl.energy()
    for k in range(100):
        dr.step(k)
    assert np.abs(pl.y[6:8]).max() > 0.1                 # moving
    dr.disable()
    assert dr.state == "inactive" and pl.braked and tuple(pl.y[6:8]) == (0.0, 0.0)
    for k in range(100, 300):
        assert dr.step(k) is None
        assert tuple(pl.applied) == (0.0, 0.0) and tuple(pl.y[6:8]) == (0.0, 0.0)
    assert abs(pl.energy() - E0 - pl.y[8] + pl.y[9]) <= 1e-9 * max(1.0, abs(pl.y[8]))
    assert dr.buffer.peek(299) is None and dr.buffer.peek(300) is not None
    assert dr.enable() and not pl.braked and dr.state == "running"
    assert not dr.enable()
    assert dr.step(300).tau_ff == (3.0, -2.0 + 0.3)
    assert tuple(pl.applied) == pytest.approx((3.0, -1.7))
    for k in range(301, 600):
        dr.step(k)
    for k in range(600, 603):
        dr.step(k)
    assert dr.state == "fault" and pl.braked and dr.faults == 1
    dr.disable()
    assert dr.state == "inactive" and dr.fault is not None      # the reason is kept
    dr.buffer.insert(603, Command((pl.y[4], pl.y[5]), (0.0, 0.0), (0.0, 0.0)), 603)
    assert dr.enable() and dr.fault is None and not pl.braked
    assert dr.step(603) is not None and dr.state == "running"
