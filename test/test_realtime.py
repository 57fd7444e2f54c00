"""The simulated drives on real DDS: underrun -> safe stop within the configured periods, a
lockstep stall reported then resumed, realtime runs that apply exactly the lockstep commands."""
import json
import math
import os

import pytest

from rosutil import domain_id, env, fivebar, node, wait_for


pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]


class _Client:
    """A test node: publishes command windows, collects joint states and drive diagnostics."""

    def __init__(self, d):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory

        from fivebar_common.ros_interface import stamp_to_ns
        from fivebar_common.ros_node import QOS_STREAM
        os.environ.update(env(d))
        rclpy.init()
        self.rclpy = rclpy
        self.n = rclpy.create_node("drive_test")
        self.pub = self.n.create_publisher(JointTrajectory, "fivebar/joint_command", QOS_STREAM)
        self.js = {}
        self.diag = []
        from geometry_msgs.msg import PointStamped
        self.n.create_subscription(PointStamped, "fivebar/end_effector", lambda m: None,
                                   QOS_STREAM)
        self.n.create_subscription(JointState, "joint_states", lambda m: self.js.__setitem__(
            stamp_to_ns(m.header.stamp), (list(m.position), list(m.velocity), list(m.effort))),
                                   QOS_STREAM)

        def on_diag(m):
            for st in m.status:
                if "harmonic drives" in st.name:
                    lvl = (st.level if isinstance(st.level, int)
                           else int.from_bytes(st.level, "little"))
                    self.diag.append((lvl, st.message, {kv.key: kv.value for kv in st.values}))
        self.n.create_subscription(DiagnosticArray, "/diagnostics", on_diag, QOS_STREAM)

    def spin(self):
        self.rclpy.spin_once(self.n, timeout_sec=0.02)

    def send(self, k0, rows):
        from test_ros_suite import _window
        self.pub.publish(_window(k0 * 1_000_000, ["motor_1", "motor_2"], rows))

    def close(self):
        self.n.destroy_node()
        self.rclpy.try_shutdown()


@pytest.mark.realtime
def test_underrun_goes_safe_within_the_hold_and_says_so(paper):
    d = domain_id()
    hold = 5
    sim = node("joint_sim_node", "-p", "joint_sim_node:mode:=realtime", "-p",
               f"joint_sim_node:underrun_hold:={hold}",
               "-p", "joint_sim_node:start_buffer:=0.05", "-p",
               "joint_sim_node:diagnostics_period:=0.01",
               "-p", "joint_sim_node:wait_for_subscribers:=1", domain=d)
    c = _Client(d)
    try:
        assert wait_for(lambda: c.pub.get_subscription_count() > 0 and 0 in c.js, spin=c.spin,
                        timeout=30)
        qa = c.js[0][0][:2]
        c.send(0, [(qa, [0.0, 0.0], [0.5, -0.5])] * 100)        # 100 periods, then nothing
        assert wait_for(lambda: any(lvl == 2 for lvl, _, _ in c.diag), spin=c.spin, timeout=30)
        lvl, msg, vals = next(x for x in c.diag if x[0] == 2)
        assert "underrun" in msg and "brakes on" in msg and vals["state"] == "fault"
        assert f"no command for {hold + 1} period(s) at t = {(100 + hold) * 1e-3:.6f} s" in msg
        assert int(vals["faults"]) == 1 and int(vals["underruns"]) == hold + 1
        assert vals["fault_time"] == f"{(100 + hold) * 1e-3:.6f}"
        assert wait_for(lambda: max(c.js) > 300_000_000, spin=c.spin, timeout=30)   # time goes on
        for t, (pos, vel, eff) in c.js.items():
            if t <= 100_000_000:
                assert eff[:2] == pytest.approx([0.5, -0.5]) or t == 0
            elif t > (100 + hold + 1) * 1_000_000:
                # torque off, motors locked
                assert eff[:2] == [0.0, 0.0] and vel[:2] == [0.0, 0.0]
        assert sim.p.poll() is None
    finally:
        c.close()
        sim.stop()


def test_lockstep_stall_is_reported_then_resumes():
    d = domain_id()
    sim = node("joint_sim_node", "-p", "joint_sim_node:stall_timeout:=0.3", "-p",
               "joint_sim_node:diagnostics_period:=0.001", "-p",
               "joint_sim_node:wait_for_subscribers:=1", domain=d)
    c = _Client(d)
    try:
        assert wait_for(lambda: c.pub.get_subscription_count() > 0 and 0 in c.js, spin=c.spin,
                        timeout=30)
        qa = c.js[0][0][:2]
        c.send(0, [(qa, [0.0, 0.0], [0.0, 0.0])] * 10)
        assert wait_for(lambda: any(lvl == 2 and "stalled" in m for lvl, m, _ in c.diag),
                        spin=c.spin, timeout=30)
        assert max(c.js) == 10_000_000                    # it waits at t = 10 ms, as lockstep must
        n = len(c.diag)
        c.send(10, [(qa, [0.0, 0.0], [0.0, 0.0])] * 10)
        assert wait_for(lambda: 20_000_000 in c.js, spin=c.spin, timeout=30)
        assert wait_for(lambda: any(lvl == 0 for lvl, _, _ in c.diag[n:]), spin=c.spin, timeout=30)
        assert int(c.diag[-1][2]["stalls"]) == 1
    finally:
        c.close()
        sim.stop()


@pytest.mark.realtime
def test_realtime_applies_exactly_the_lockstep_commands(case_d_live):
    """Streamed ahead, every command is in the drive before its period: the realtime run
    publishes the same joint states as lockstep (gains 0), byte for byte (the digest), with no
    underrun and no late command."""
    r = fivebar("run", "--case", "D", "--mode", "realtime", "--json", "--digest")
    assert r.returncode == 0, r.stderr[-3000:]
    rt, ls = json.loads(r.stdout), case_d_live
    assert rt["reached_goal"] and rt["assembly_after"] == "right"
    assert int(rt["sim"]["underruns"]) == 0 and int(rt["sim"]["late_commands"]) == 0
    assert rt["joint_states_count"] == ls["joint_states_count"] == 2001
    assert rt["joint_states_digest"] == ls["joint_states_digest"]
    assert rt["final_C"] == ls["final_C"] and rt["ee_error_max"] == ls["ee_error_max"]
    assert float(rt["sim"]["period_lateness_periods"]) >= 2000          # every period of the plan
    assert math.isfinite(float(rt["sim"]["period_lateness_p99_us"]))


@pytest.mark.realtime
@pytest.mark.alone
def test_the_ros2_control_command_form_reaches_the_drives(tmp_path):
    """Case D with the dynamics node streaming each period's command as ros2_control forwards it
    (std_msgs/Float64MultiArray [position, velocity, effort] per motor, on each /clock tick, no
    stamp) to realtime drives that hold the last command through up to 100 periods without a new
    one: a command is sent for every period of the plan, both motors' streams reach the drives,
    the run covers the plan without a fault and ends 0 or 3 (how close it follows the plan, and
    whether it crosses, varies from run to run: bench/bench_forward_latency.py measures it)."""
    f = tmp_path / "forward.yaml"
    f.write_text("/**/dynamics_node:\n  ros__parameters:\n    command_form: forward\n"
                 "/**/joint_sim_node:\n  ros__parameters:\n    clock_rate: 1000.0\n"
                 "    underrun_hold: 100\n")
    r = fivebar("run", "--case", "D", "--mode", "realtime", "--params-file", str(f), "--json")
    assert r.returncode in (0, 3), r.stderr[-3000:]
    s = json.loads(r.stdout)
    sim, dyn = s["sim"], s["dynamics"]
    assert dyn["command_form"] == "forward"
    # the drives' report at the plan's end: by then both motors' streams (2 per period, less
    # what was still in flight) had reached them
    assert float(sim["sim_time"]) >= 2.0 and int(dyn["forward_sent"]) >= 2000
    assert int(sim["forward_commands"]) >= 1.5 * 2000
    assert int(sim["faults"]) == 0 and s["coverage"]["complete"]
