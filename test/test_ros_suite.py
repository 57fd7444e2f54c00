"""The node suite on real DDS in an isolated domain: case D end to end, composed, determinism,
limits, bad parameters, garbage commands, graph introspection and topic tools."""
import json
import math
import os
import subprocess

import numpy as np
import pytest

from rosutil import BIN, env, domain_id, fivebar, node, wait_for

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]


def _run(*args, status=0):
    r = fivebar("run", *args, "--json")
    assert r.returncode == status, r.stderr[-3000:]
    return json.loads(r.stdout)


@pytest.fixture(scope="module")
def runs(case_d_live, case_d_recording, case_d_composed):
    """The second run is recorded: its digest comes from the file, the others' from the run's
    observer."""
    return {"three": case_d_live, "three_again": case_d_recording[1],
            "composed": case_d_composed}


def _fine_peak(case):
    """max abs(tau) of the plan's feedforward on a 10 us grid (offline model, not the nodes)."""
    from fivebar_dynamics.feedforward import feedforward
    from fivebar_dynamics.params import RobotParams
    from fivebar_planner.plan import build_plan, case_spec
    p = RobotParams()
    plan = build_plan(case_spec(case), p)
    return float(np.max(np.abs(feedforward(p, plan, np.linspace(0.0, plan.T, 200001)).tau[0])))


def test_case_D_three_processes_follows_the_plan(runs):
    """Tracking within 10 um; the commands (zoh: each the mean over its period) peak at most at
    the plan's fine-grid peak and within 1e-3 N m of it."""
    s = runs["three"]
    assert s["ee_error_max"] <= 10e-6 and s["ee_error_crossing"] <= 10e-6
    assert s["assembly_before"] == "left" and s["assembly_after"] == "right" and s["reached_goal"]
    assert s["crossing_condition_met"] and s["type2_crossings"] == 1
    peak = _fine_peak("D")
    assert s["commands"] >= 2000 and peak - 1e-3 <= max(s["peak_command"]) <= peak + 1e-12
    assert all(rc == 0 for rc in s["exit_codes"].values()), s["exit_codes"]


def test_composed_gives_the_same_result(runs):
    a, b = runs["three"], runs["composed"]
    assert b["ee_error_max"] <= 10e-6 and b["assembly_after"] == "right"
    assert b["joint_states_digest"] == a["joint_states_digest"]


def test_lockstep_is_deterministic(runs):
    """Two runs publish the same joint states, byte for byte: one seen live, one recorded."""
    a, b = runs["three"], runs["three_again"]
    assert "record" not in a and b["record"].endswith("case_D.mcap")
    assert a["joint_states_count"] == b["joint_states_count"] == 2001
    assert a["joint_states_digest"] == b["joint_states_digest"]


def test_case_C_with_torque_limits_misses_the_goal():
    s = _run("--case", "C", "--torque-limit", "50", status=3)       # 3: the goal was not reached
    assert not s["reached_goal"] and s["goal_distance"] > 0.01
    assert int(s["sim"]["saturated_periods"]) > 0


@pytest.mark.parametrize("exe,arg,needle", [
    ("planner_node", "planner_node:case:=E", "case"),
    ("joint_sim_node", "joint_sim_node:rate:=-5.0", "rate"),
    ("joint_sim_node", "joint_sim_node:initial_position:=[0.4,0.45]", "initial_position"),
    ("dynamics_node", "dynamics_node:hold:=cubic", "hold"),
    ("dynamics_node", "robot.k:=-1.0", "robot.k"),
])
def test_bad_parameter_exits_nonzero_with_its_message(exe, arg, needle):
    d = domain_id()
    cfg = os.path.join(os.path.dirname(__file__), "..", "config")
    r = subprocess.run([os.path.join(BIN, exe), "--ros-args",
                        "--params-file", os.path.join(cfg, "fivebar.yaml"),
                        "--params-file", os.path.join(cfg, "suite.yaml"), "-p", arg],
                       capture_output=True, text=True, timeout=60, env=env(d))
    out = r.stdout + r.stderr
    assert r.returncode == 2 and f"parameter '{needle}" in out and "Traceback" not in out


def test_fivebar_run_drives_the_transitions_and_a_refused_configure_is_bad_input(tmp_path):
    """`fivebar run` starts the drives unconfigured and configures and activates them itself; a
    setting the drives refuse at configure (start_buffer beyond command_horizon_max) ends the
    run at once with 2, naming the parameter, before anything moves."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**/joint_sim_node:\n  ros__parameters:\n    start_buffer: 5.0\n")
    r = fivebar("run", "--case", "D", "--params-file", str(bad))
    assert r.returncode == 2, r.stderr[-3000:]
    assert "configure failed: parameter 'start_buffer'" in r.stderr
    assert "the drives refused to configure" in r.stderr and "Traceback" not in r.stderr
    assert "first period" not in r.stderr and "drives active" not in r.stderr


def _window(stamp_ns, names, rows, period_ns=1_000_000, fields=("positions", "velocities",
                                                                "effort")):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from fivebar_common.ros_interface import set_stamp_ns
    m = JointTrajectory()
    set_stamp_ns(m.header.stamp, stamp_ns)
    m.joint_names = list(names)
    for i, row in enumerate(rows):
        pt = JointTrajectoryPoint()
        for f, v in zip(fields, row):
            setattr(pt, f, [float(x) for x in v])
        set_stamp_ns(pt.time_from_start, i * period_ns)
        m.points.append(pt)
    return m


def test_garbage_commands_do_not_disturb_the_sim(paper):
    """Malformed, off-grid, far-future and stale command windows, and forward-form commands
    (malformed, or unstamped in lockstep), are rejected and counted; valid windows (names in any
    order) are applied by stamp, exactly as the offline plant does."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped
    from trajectory_msgs.msg import JointTrajectory

    from fivebar_common.ros_interface import stamp_to_ns
    from fivebar_common.ros_node import QOS_STREAM
    from fivebar_sim.plant import Plant

    d = domain_id()
    sim = node("joint_sim_node", "-p", "joint_sim_node:diagnostics_period:=0.001", domain=d)
    os.environ.update(env(d))
    rclpy.init()
    try:
        n = rclpy.create_node("garbage_test")
        pub = n.create_publisher(JointTrajectory, "fivebar/joint_command", QOS_STREAM)
        got = {}
        diag = {}
        n.create_subscription(PointStamped, "fivebar/end_effector",
                              lambda m: got.__setitem__(stamp_to_ns(m.header.stamp), (m.point.x,
                                                                                      m.point.y)),
                              QOS_STREAM)
        n.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diag.update(
            {kv.key: kv.value for st in m.status for kv in st.values}), QOS_STREAM)

        def spin():
            rclpy.spin_once(n, timeout_sec=0.02)

        assert wait_for(lambda: pub.get_subscription_count() > 0 and 0 in got, spin=spin)
        M = ["motor_1", "motor_2"]
        ok = ([0.0, 0.0], [0.0, 0.0], [1.0, 2.0])
        garbage = [_window(0, M, [([0.0, 0.0], [0.0, 0.0], [math.nan, 1.0])]),
                   _window(0, M, [([0.0, 0.0], [0.0, 0.0], [1.0])]),
                   _window(0, ["motor_1", "elbow"], [ok]),
                   _window(0, M, [([0.0, 0.0], [0.0, 0.0], [math.inf, 0.0])]),
                   _window(0, M, []),
                   _window(500, M, [ok]),                          # off the period grid
                   _window(5_000_000_000, M, [ok])]                # beyond command_horizon_max
        for g in garbage:
            pub.publish(g)
        from std_msgs.msg import Float64MultiArray
        fwd = n.create_publisher(Float64MultiArray, "motor_1_controller/commands", QOS_STREAM)
        assert wait_for(lambda: fwd.get_subscription_count() > 0, spin=spin)
        fwd.publish(Float64MultiArray(data=[0.0, 0.0]))        # not [position, velocity, effort]
        fwd.publish(Float64MultiArray(data=[0.0, 0.0, 1.0]))   # unstamped: not in lockstep
        for _ in range(40):
            spin()
        assert 1_000_000 not in got                       # nothing advanced the sim
        cmds = [(3.0, -2.0), (0.5, 0.25), (-1.0, 1.5)]
        # a valid window, names in the other order, sent as two windows out of order
        w = [([0.0, 0.0], [0.0, 0.0], [tb, ta]) for ta, tb in cmds]
        pub.publish(_window(2_000_000, ["motor_2", "motor_1"], w[2:]))
        pub.publish(_window(0, ["motor_2", "motor_1"], w[:2]))
        assert wait_for(lambda: 3_000_000 in got, spin=spin)
        pub.publish(_window(0, M, [ok]))                  # late now: another command for period 0
        assert wait_for(lambda: int(diag.get("rejected", 0)) >= 10, spin=spin)
        ref = Plant(paper)
        ref.reset_at_rest(0.1, 0.345)
        for c in cmds:
            ref.step(c)
        assert got[3_000_000] == pytest.approx(tuple(ref.y[:2]), abs=1e-15)
        assert int(diag["late_commands"]) == 1
        assert sim.p.poll() is None                       # still running
        n.destroy_node()
    finally:
        rclpy.try_shutdown()
        out = sim.stop()
    assert "rejected a message" in out and "forward command in lockstep" in out


@pytest.mark.realtime
def test_graph_introspection_and_topic_tools():
    d = domain_id()
    procs = [node(exe, "-p", "joint_sim_node:max_time:=60.0", "-p",
                  "joint_sim_node:mode:=realtime", domain=d)
             for exe in ("joint_sim_node", "dynamics_node", "planner_node")]

    def echo(topic):
        for _ in range(3):          # a busy machine: an echo may find no message in its wait
            r = fivebar("topic", "echo", topic, "--once", domain=d, timeout=30)
            if r.returncode == 0:
                return r
        return r
    try:
        want = {"/clock": "[rosgraph_msgs/msg/Clock]",
                "/joint_states": "[sensor_msgs/msg/JointState]",
                "/fivebar/joint_command": "[trajectory_msgs/msg/JointTrajectory]",
                "/fivebar/end_effector": "[geometry_msgs/msg/PointStamped]",
                "/fivebar/setpoint": "[trajectory_msgs/msg/JointTrajectory]",
                "/fivebar/plan": "[std_msgs/msg/String]",
                "/fivebar/markers": "[visualization_msgs/msg/MarkerArray]",
                "/fivebar/feedforward": "[trajectory_msgs/msg/JointTrajectory]",
                "/fivebar/planner_status": "[std_msgs/msg/String]",
                "/diagnostics": "[diagnostic_msgs/msg/DiagnosticArray]"}
        found = {}

        def listed():
            r = fivebar("topic", "list", "-t", domain=d, timeout=60)
            found.update(dict(line.split(" ", 1) for line in r.stdout.splitlines()))
            return all(k in found for k in want)
        wait_for(listed, timeout=30)
        for k, v in want.items():
            assert found.get(k) == v, (k, found)
        r = echo("fivebar/plan")   # latched: a late joiner gets it
        assert (r.returncode == 0 and "fivebar.plan/1" in r.stdout
                and r.stdout.rstrip().endswith("---"))
        r = echo("/joint_states")
        assert "name:\n- motor_1\n- motor_2\n- joint_a" in r.stdout
        r = fivebar("topic", "hz", "/joint_states", "--count", "2", domain=d, timeout=60)
        rates = [float(line.split(":")[1]) for line in r.stdout.splitlines()
                 if line.startswith("average rate")]
        assert rates and min(rates) > 500          # realtime at 1 kHz
        r = fivebar("topic", "hz", "/clock", "--count", "2", domain=d, timeout=60)
        rates = [float(line.split(":")[1]) for line in r.stdout.splitlines()
                 if line.startswith("average rate")]
        assert rates and 50 < min(rates) < 150     # clock_rate 100 Hz of sim time
    finally:
        for p in procs:
            p.stop()


def test_drive_pd_follows_the_plan():
    """Feedback in the drive (PD on the motor angles against the streamed reference) keeps the
    plan; on the exact model it only corrects the hold error."""
    s = _run("--case", "D", "--kp", "5", "5", "--kd", "0.5", "0.5")
    assert s["ee_error_max"] <= 10e-6 and s["assembly_after"] == "right" and s["reached_goal"]


def test_nodes_do_not_outlive_a_killed_run():
    import signal
    import time
    d = domain_id()
    p = subprocess.Popen([os.path.join(BIN, "fivebar"), "run", "--case", "D", "--domain-id",
                          str(d)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env(d))

    def children():
        out = subprocess.run(["pgrep", "-P", str(p.pid)], capture_output=True,
                             text=True).stdout.split()
        return [int(x) for x in out]

    assert wait_for(lambda: len(children()) == 3, timeout=30)
    kids = children()
    p.send_signal(signal.SIGKILL)
    p.wait()

    def gone():
        return all(not os.path.exists(f"/proc/{k}") or open(f"/proc/{k}/stat").read().split()[2]
                   == "Z" for k in kids)
    assert wait_for(gone, timeout=20)
    time.sleep(0.2)


def test_a_plant_stop_ends_the_run_with_its_reason():
    """Case C without torque limits diverges at the crossing: the drives publish the stop (ERROR,
    time and reason) and `fivebar run` ends with status 1 instead of waiting for its timeout."""
    r = fivebar("run", "--case", "C", "--timeout", "120")
    assert r.returncode == 1, r.stderr[-3000:]
    assert "the drives report an error: plant stopped: simulation stopped at t = 1.0" in r.stderr
    assert "no end of plan" not in r.stderr


def test_the_sweep_takes_what_no_executor_event_announced():
    """A reader whose executor is never told of new data (the events executor's failure after a
    stop and continue) still gets every message, in order, typed or raw, from the sweep; and
    an executor spun afterwards delivers none of them a second time."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from std_msgs.msg import Header

    from fivebar_common.ros_node import QOS_STREAM, sweep_of

    os.environ.update(env(domain_id()))
    rclpy.init()
    try:
        a, b = rclpy.create_node("sweep_writer"), rclpy.create_node("sweep_reader")
        pub = a.create_publisher(Header, "sweep_test", QOS_STREAM)
        typed, raw = [], []
        b.create_subscription(Header, "sweep_test", lambda m: typed.append(m.frame_id), QOS_STREAM)
        b.create_subscription(Header, "sweep_test", raw.append, QOS_STREAM, raw=True)
        assert wait_for(lambda: pub.get_subscription_count() == 2, timeout=10)
        for i in range(50):
            pub.publish(Header(frame_id=str(i)))
        sweep = sweep_of(b)
        assert wait_for(lambda: sweep() or len(typed) == len(raw) == 50, timeout=10)
        assert typed == [str(i) for i in range(50)] and sweep.count == 100
        assert all(isinstance(r, bytes) for r in raw)
        ex = EventsExecutor()
        ex.add_node(b)
        for _ in range(20):
            ex.spin_once(timeout_sec=0.01)
        assert len(typed) == len(raw) == 50
        pub.publish(Header(frame_id="50"))
        assert wait_for(lambda: len(typed) == 51, spin=lambda: ex.spin_once(timeout_sec=0.02))
        ex.remove_node(b)
    finally:
        rclpy.try_shutdown()
