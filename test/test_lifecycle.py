"""Managed drives with the real `ros2 lifecycle` and `ros2 service call` (../shared/ros2-tools):
deactivate mid-motion puts the torque off and the brakes on at once and says so; activate
resumes holding; an underrun fault is cleared by ~/reset (refused when there is none) and by
deactivate then activate; unconfigured drives wait for configure."""
import os
import signal
import subprocess
import time

import numpy as np
import pytest

from rosutil import BIN, Proc, domain_id, env, node, wait_for

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]
ROS2 = os.path.join(BIN, "ros2")
if not os.path.exists(ROS2):
    pytestmark = pytestmark + [pytest.mark.skip(
        reason="the ROS 2 command-line tools are not installed (../shared/ros2-tools is absent; "
               "a full ROS 2 install has them natively)")]
SIM = "/joint_sim_node"


def ros2(d, *args, timeout=60):
    r = subprocess.run([ROS2, *args], capture_output=True, text=True, timeout=timeout, env=env(d))
    return r.stdout + r.stderr


def lifecycle(d, verb, *args):
    """`ros2 lifecycle VERB /joint_sim_node ARGS`, tried again, with a longer spin time, while a
    busy host's discovery has not found the node within the tool's spin time (which it always
    spins through before it acts)."""
    for spin in (1, 3, 6):
        out = ros2(d, "lifecycle", verb, "--no-daemon", "--spin-time", str(spin), SIM, *args)
        if "Node not found" not in out:
            break
    return out


class Observer:
    """The drives' diagnostics and clock, in this process."""

    def __init__(self, d):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock

        from fivebar_common.ros_interface import stamp_to_ns
        from fivebar_common.ros_node import QOS_STREAM
        os.environ.update(env(d))
        rclpy.init()
        self.rclpy = rclpy
        self.n = rclpy.create_node("lifecycle_observer")
        self.diag, self.t = {}, None
        self.n.create_subscription(DiagnosticArray, "/diagnostics", self._diag, QOS_STREAM)
        self.n.create_subscription(Clock, "/clock", lambda m: setattr(
            self, "t", stamp_to_ns(m.clock) * 1e-9), QOS_STREAM)

    def _diag(self, m):
        for st in m.status:
            if st.name.endswith("harmonic drives"):
                self.diag = dict({kv.key: kv.value for kv in st.values}, message=st.message,
                                 level=int.from_bytes(st.level, "little") if isinstance(
                                     st.level, bytes) else int(st.level))

    def spin(self):
        self.rclpy.spin_once(self.n, timeout_sec=0.02)

    def until(self, pred, timeout=60):
        return wait_for(pred, timeout, spin=self.spin)

    def close(self):
        self.rclpy.try_shutdown()


def _suite(d, tmp_path, mode, *plan):
    logs = {n: tmp_path / f"{n}.log" for n in ("planner_node", "dynamics_node", "joint_sim_node")}
    args = {"planner_node": plan, "joint_sim_node": ("-p", f"joint_sim_node:mode:={mode}",
                                                     "-p", "joint_sim_node:max_time:=0.0")}
    return {n: node(n, *args.get(n, ()), domain=d, log=logs[n]) for n in logs}


def _stop(procs):
    out = {n: p.stop() for n, p in procs.items()}
    for n, text in out.items():
        assert "Traceback" not in text, f"{n}:\n{text[-3000:]}"
    return out


@pytest.mark.realtime
def test_deactivate_mid_motion_brakes_and_activate_resumes_holding(tmp_path):
    """Realtime (lockstep outruns the tool's discovery), a 15 s motion: deactivated at t > 2 s,
    the motors stop at once (rate and torque exactly 0 in every state after) while the links
    swing on the loaded springs; the diagnostics say inactive, torque off, brakes on. Activated
    after the plan's end: the brakes are off (the springs move the motors again) and the holding
    command is applied."""
    d = domain_id()
    plan = ("-p", "planner_node:case:=custom", "-p", "planner_node:start:=[0.1, 0.345]", "-p",
            "planner_node:goal:=[-0.1, 0.145]", "-p", "planner_node:duration:=15.0")
    rec = tmp_path / "run.mcap"
    recorder = Proc([os.path.join(BIN, "recorder"), "--output", str(rec)], d,
                    log=tmp_path / "recorder.log")
    procs = _suite(d, tmp_path, "realtime", *plan)
    ob = Observer(d)
    try:
        assert ob.until(lambda: ob.t is not None and ob.t > 2.0, 90)
        asked_off = ob.t
        out = lifecycle(d, "set", "deactivate")
        assert "Transitioning successful" in out, out
        assert ob.until(lambda: ob.diag.get("state") == "inactive")
        assert "torque off, brakes on" in ob.diag["message"] and ob.diag["level"] == 1
        assert "inactive" in lifecycle(d, "get")
        t_off = float(ob.diag["sim_time"])
        assert t_off < 15.0, "deactivated before the motion's end"
        assert ob.until(lambda: ob.t is not None and ob.t > 17.0, 60)
        asked_on = ob.t
        out = lifecycle(d, "set", "activate")
        assert "Transitioning successful" in out, out
        assert ob.until(lambda: ob.diag.get("state") == "running")
        t_on = float(ob.diag["sim_time"])
        assert ob.until(lambda: ob.t > t_on + 1.0)
    finally:
        ob.close()
        _stop(procs)
        recorder.stop(timeout=60)
    from fivebar_bringup.analysis import load
    from fivebar_common.ros_interface import stamp_to_ns
    s = np.array([(stamp_to_ns(m.header.stamp) * 1e-9, *m.velocity[:2], *m.effort[:2])
                  for m in load(rec)[1]["joint_states"]])
    s = s[np.unique(s[:, 0], return_index=True)[1]]   # t = 0 is repeated until the start
    # every period from the first state the recorder took (its discovery may miss the first
    # second or so: a realtime run does not wait for it) until after the activation
    assert s[0, 0] < t_off - 0.1 and s[-1, 0] > t_on + 0.9, (s[0, 0], s[-1, 0])
    assert np.all(np.abs(np.diff(s[:, 0]) - 1e-3) < 1e-9), "every state"
    # the transitions as the states show them: the servo loop applies each at its next period,
    # after the last clock the observer had seen when it asked. The diagnostics that first say
    # so carry the last state the node had published: up to a diagnostics period (0.1 s) after
    # the transition, or before it by the states the node had still to drain from the loop
    locked = np.all(s[:, 1:5] == 0.0, axis=1)
    i0 = int(np.flatnonzero(locked & (s[:, 0] > 1.0))[0])   # 15 s of motion from t = 0
    i1 = i0 + int(np.flatnonzero(~locked[i0:])[0])
    assert asked_off < s[i0, 0] <= t_off + 0.25, (asked_off, s[i0, 0], t_off)
    assert asked_on < s[i1, 0] <= t_on + 0.25, (asked_on, s[i1, 0], t_on)
    assert s[i1, 0] - s[i0, 0] > 17.0 - t_off          # motors locked, no torque, throughout
    moving_before = s[(s[:, 0] > s[i0, 0] - 0.2) & (s[:, 0] < s[i0, 0])]
    assert np.abs(moving_before[:, 1:3]).max() > 1.0   # it was moving
    after = s[s[:, 0] > t_on + 0.01]
    assert np.abs(after[:, 1:3]).max() > 1e-3          # brakes off: the springs move the motors
    assert np.abs(after[:, 3:5]).max() < 1e-9          # the hold at the goal: no torque


@pytest.mark.realtime
def test_underrun_fault_cleared_by_reset_and_by_deactivate_activate(tmp_path):
    """Realtime: the dynamics node frozen (SIGSTOP) for 1 s latches an underrun fault. ~/reset
    clears it once the commands flow again (and says there is nothing to clear otherwise); a
    second fault is cleared by deactivate then activate."""
    d = domain_id()
    procs = _suite(d, tmp_path, "realtime")
    ob = Observer(d)
    dyn = procs["dynamics_node"].p.pid

    def fault():
        os.kill(dyn, signal.SIGSTOP)
        try:
            assert ob.until(lambda: ob.diag.get("state") == "fault", 30), ob.diag
        finally:
            os.kill(dyn, signal.SIGCONT)
        assert "underrun" in ob.diag["message"]
        time.sleep(1.5)                                  # the commands flow again
    try:
        assert ob.until(lambda: ob.t is not None and ob.t > 3.0, 90)
        out = ros2(d, "service", "call", f"{SIM}/reset", "std_srvs/srv/Trigger")
        assert "success=False" in out and "no fault to clear" in out, out
        fault()
        out = ros2(d, "service", "call", f"{SIM}/reset", "std_srvs/srv/Trigger")
        assert "success=True" in out and "fault cleared" in out, out
        assert ob.until(lambda: ob.diag.get("state") == "running")
        assert ob.diag["resets"] == "1" and ob.diag["lifecycle"] == "active"
        fault()
        assert "Transitioning successful" in lifecycle(d, "set", "deactivate")
        assert ob.until(lambda: ob.diag.get("state") == "inactive")
        assert "Transitioning successful" in lifecycle(d, "set", "activate")
        assert ob.until(lambda: ob.diag.get("state") == "running")
        assert ob.diag["faults"] == "2"
    finally:
        ob.close()
        _stop(procs)


def test_unconfigured_drives_wait_for_configure_and_activate(tmp_path):
    """autostart false: no clock until `ros2 lifecycle set configure` then `activate`; cleanup
    drops the plant, a new configure starts again at t = 0."""
    d = domain_id()
    sim = node("joint_sim_node", "-p", "joint_sim_node:autostart:=false", domain=d,
               log=tmp_path / "sim.log")
    ob = Observer(d)
    try:
        assert ob.until(lambda: ob.diag.get("state") == "unconfigured", 60), ob.diag
        assert "unconfigured" in lifecycle(d, "get")
        assert ob.t is None
        assert "Transitioning successful" in lifecycle(d, "set", "configure")
        assert ob.until(lambda: ob.diag.get("lifecycle") == "inactive")
        assert ob.diag["waiting_for"].startswith("activation")
        assert "Transitioning successful" in lifecycle(d, "set", "activate")
        assert ob.until(lambda: ob.diag.get("lifecycle") == "active")
        assert ob.diag["sim_time"] == "0.000000"      # no commands: period 0 waits for them
        assert "Transitioning successful" in lifecycle(d, "set", "deactivate")
        assert "Transitioning successful" in lifecycle(d, "set", "cleanup")
        assert ob.until(lambda: ob.diag.get("state") == "unconfigured")
        assert "Transitioning successful" in lifecycle(d, "set", "configure")
        assert ob.until(lambda: ob.diag.get("lifecycle") == "inactive")
    finally:
        ob.close()
        out = sim.stop()
    assert "Traceback" not in out, out[-3000:]
