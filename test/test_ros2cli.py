"""What a ROS user types, with the real ROS 2 Jazzy tools (../shared/ros2-tools): `ros2 param set`
takes effect on a dynamic parameter and is refused on a read-only one without killing the node,
`ros2 param describe` names the parameter, its type, range and description; `ros2 run` of each
node from the README set-up; `ros2 launch` of case D, recorded, ends by itself; `ros2 topic echo`
of every topic; a namespaced `fivebar run --case B` runs B; the nodes of a `fivebar run` are
listed and their parameters read."""
import contextlib
import json
import os
import re
import signal
import subprocess
import time

import pytest

from rosutil import BIN, domain_id, env, node, wait_for


pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]
ROS2 = os.path.join(BIN, "ros2")
TOOLS = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "ros2-tools")

if not os.path.exists(ROS2):
    pytestmark = pytestmark + [pytest.mark.skip(
        reason=f"the ROS 2 command-line tools are not installed: {os.path.abspath(TOOLS)} is "
               "absent (a full ROS 2 install has them natively)")]


def ros2(d, verb, cmd, *args, timeout=60, spin=None):
    """A ros2cli call without the daemon, waiting `spin` s for discovery (ros2cli's direct node
    spins its whole --spin-time before it acts). By default 3 s; a `param` verb, which needs only
    its node, starts at 1 s and is tried again at 3 and 6 s while the tool says the node is not
    found (a busy host's discovery is late): the output of the last try."""
    spins = (spin,) if spin is not None else (1, 3, 6) if verb == "param" else (3,)
    for s in spins:
        r = subprocess.run([ROS2, verb, cmd, "--no-daemon", "--spin-time", str(s), *args],
                           capture_output=True, text=True, timeout=timeout, env=env(d))
        if "Node not found" not in r.stdout + r.stderr:
            break
    return r


@contextlib.contextmanager
def ros2_daemon(d):
    """The ros2 daemon of domain d while the block runs, as a ROS user has it: one participant
    that keeps the graph's discovery, where each --no-daemon call discovers the graph anew (on a
    loaded host `param get` once missed the node for 120 s while `node list` saw it)."""
    subprocess.run([ROS2, "daemon", "start"], capture_output=True, text=True, timeout=60,
                   env=env(d))
    try:
        yield
    finally:
        subprocess.run([ROS2, "daemon", "stop"], capture_output=True, text=True, timeout=60,
                       env=env(d))


@pytest.fixture
def sim_node():
    d = domain_id()
    sim = node("joint_sim_node", "-p", "joint_sim_node:mode:=realtime", "-p",
               "joint_sim_node:max_time:=0.0", domain=d)
    assert wait_for(lambda: "/joint_sim_node" in ros2(d, "node", "list").stdout,
                    timeout=60)
    yield d, sim
    out = sim.stop()
    assert "Traceback" not in out, out[-3000:]


def test_param_set_dynamic_takes_effect_read_only_refused(sim_node):
    d, sim = sim_node
    r = ros2(d, "param", "set", "/joint_sim_node", "kp", "[5.0, 6.0]")
    assert r.returncode == 0 and "Set parameter successful" in r.stdout, r.stdout + r.stderr
    r = ros2(d, "param", "get", "/joint_sim_node", "kp")
    assert "[5.0, 6.0]" in r.stdout, r.stdout
    r = ros2(d, "param", "set", "/joint_sim_node", "kp", "[-1.0, 0.0]")
    assert "Set parameter successful" not in r.stdout and "kp" in (r.stdout
                                                                   + r.stderr), r.stdout + r.stderr
    r = ros2(d, "param", "set", "/joint_sim_node", "rate", "500.0")
    assert "Set parameter successful" not in r.stdout and "read-only" in (r.stdout
                                                                          + r.stderr).lower()
    r = ros2(d, "param", "set", "/joint_sim_node", "use_sim_time", "false")
    assert "Set parameter successful" not in r.stdout
    r = ros2(d, "param", "set", "/joint_sim_node", "torque_limit", "abc")
    assert "Set parameter successful" not in r.stdout
    time.sleep(0.5)
    assert sim.p.poll() is None                      # the node is alive
    r = ros2(d, "param", "get", "/joint_sim_node", "torque_limit")
    assert "Double value is: 0.0" in r.stdout, r.stdout


def test_param_describe_names_each_parameter(sim_node):
    d, _ = sim_node
    r = ros2(d, "param", "describe", "/joint_sim_node", "kp", "rate", "mode")
    out = r.stdout
    assert r.returncode == 0, r.stderr
    blocks = out.split("Parameter name: ")[1:]
    by = {b.split("\n", 1)[0].strip(): b for b in blocks}
    assert set(by) == {"kp", "rate", "mode"}, out
    assert ("Type: double array" in by["kp"] and "N m/rad" in by["kp"] and "Read only" not
            in by["kp"])
    assert "valid: 2 finite numbers >= 0" in by["kp"]
    assert "Type: double" in by["rate"] and "Hz" in by["rate"] and "Read only: true" in by["rate"]
    assert "Min value: 0.0" in by["rate"] and "Max value: 20000.0" in by["rate"]
    assert "Type: string" in by["mode"] and "realtime" in by["mode"]


def test_ros2_run_finds_and_starts_each_node():
    """`ros2 pkg executables` lists what the set-up installed in <prefix>/lib/<package>, and
    `ros2 run` starts each node (a bad parameter, given the same way, stops it with status 2)."""
    d = domain_id()
    r = subprocess.run([ROS2, "pkg", "executables"], capture_output=True, text=True, timeout=60,
                       env=env(d))
    listed = set(r.stdout.split("\n"))
    for line in ("fivebar_sim joint_sim_node", "fivebar_dynamics dynamics_node",
                 "fivebar_planner planner_node", "fivebar_bringup fivebar",
                 "fivebar_bringup recorder"):
        assert line in listed, r.stdout
    assert not any(line.startswith("fivebar_common ") for line in listed), r.stdout
    cfg = os.path.join(os.path.dirname(__file__), "..", "config")
    for pkg, exe in (("fivebar_sim", "joint_sim_node"), ("fivebar_dynamics", "dynamics_node"),
                     ("fivebar_planner", "planner_node")):
        p = subprocess.Popen([ROS2, "run", pkg, exe, "--ros-args", "--params-file",
                              os.path.join(cfg, "fivebar.yaml"),
                              "--params-file", os.path.join(cfg, "suite.yaml")], env=env(d),
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             start_new_session=True)
        try:
            assert wait_for(lambda: f"/{exe}" in ros2(d, "node", "list").stdout, timeout=60)
        finally:
            os.killpg(p.pid, signal.SIGINT)          # Ctrl-C: to the whole process group
            out = p.communicate(timeout=30)[0]
        assert p.returncode == 0 and "Traceback" not in out, out[-2000:]
    r = subprocess.run([ROS2, "run", "fivebar_sim", "joint_sim_node", "--ros-args", "-p",
                        "rate:=-5.0"], capture_output=True, text=True, timeout=60, env=env(d))
    assert r.returncode == 2 and "parameter 'rate'" in r.stdout + r.stderr


def test_ros2_launch_runs_case_D_recorded_and_ends(tmp_path):
    """Recorded, with the live view on (foxglove:=0, a free port): the goal reached, the
    recording complete and rosbag2's, the live view served beside it."""
    import rosbag2_rules
    d = domain_id()
    rec = tmp_path / "launch.mcap"
    r = subprocess.run([ROS2, "launch", "fivebar_bringup", "fivebar.launch.py", "case:=D",
                        f"record:={rec}", "foxglove:=0"], capture_output=True, text=True,
                       timeout=240, env=env(d))
    out = r.stdout + r.stderr
    assert "goal reached; assembly left -> right" in out, out[-4000:]
    assert re.search(r"live view on ws://127\.0\.0\.1:\d+ .* page http://127\.0\.0\.1:\d+/",
                     out), out[-3000:]
    assert r.returncode == 0 and re.search(r"watch-\d+ ended: ending the launch", out), \
        out[-3000:]
    # the launch drove the managed drives' transitions (autostart false)
    assert out.index("the drives are configured: activating them") < out.index(
        "drives active from t = 0.000000 s")
    assert rosbag2_rules.mcap_file(rec) == 9
    a = subprocess.run([os.path.join(BIN, "fivebar"), "analyze", str(rec), "--json"],
                       capture_output=True, text=True, timeout=120)
    s = json.loads(a.stdout)
    assert (a.returncode == 0 and s["case"] == "D" and s["reached_goal"] and s["ee_error_max"]
            <= 1e-5)


def _two_namespaced_launches(tmp_path, paper, plans, mode, alone_digests=None):
    """`ros2 launch ... namespace:=robot1 case:=D record:=A` and `namespace:=robot2 case:=B
    record:=B` at once in one domain: both end 0 with their own goal reached, and each file holds
    only its robot's topics (and /diagnostics) and analyses as its own case, with the drives' 0
    underruns and 0 late commands, and case D's error of the offline plant (lockstep: to 1e-12
    m, and each robot's joint states those of its case run alone, by digest; realtime: to 1e-9
    m) (before: both watches exited 4, robot1 printed case B's torques)."""
    from fivebar_sim.simulate import SimConfig, simulate
    alone = simulate(paper, plans["D"], SimConfig()).summary["ee_error_max"]
    d = domain_id()
    procs = {}
    for ns, case in (("robot1", "D"), ("robot2", "B")):
        rec = tmp_path / f"{ns}.mcap"
        procs[ns] = (subprocess.Popen(
            [ROS2, "launch", "fivebar_bringup", "fivebar.launch.py", f"case:={case}",
             f"namespace:={ns}", f"record:={rec}", f"mode:={mode}"], stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, env=env(d), start_new_session=True), rec, case)
    try:
        for ns, (p, rec, case) in procs.items():
            try:
                out, _ = p.communicate(timeout=240)
            except subprocess.TimeoutExpired as e:
                out = e.output.decode(errors="replace") if isinstance(e.output, bytes) else (
                    e.output or "")
                raise AssertionError(f"{ns}'s launch still running after 240 s:\n"
                                     f"{out[-4000:]}") from None
            assert p.returncode == 0 and "goal reached" in out, out[-4000:]
            a = subprocess.run([os.path.join(BIN, "fivebar"), "analyze", str(rec), "--json"],
                               capture_output=True, text=True, timeout=120)
            assert a.returncode == 0, a.stderr[-2000:]
            s = json.loads(a.stdout)
            assert s["case"] == case and s["reached_goal"], (ns, s["case"])
            topics = {t["topic"] for t in s["topics"]}     # its own robot's, and /diagnostics
            assert all(t.startswith(f"/{ns}/") or t == "/diagnostics" for t in topics), topics
            assert f"/{ns}/joint_states" in topics, topics
            assert s["sim"]["mode"] == mode and s["sim"]["underruns"] == "0" and \
                s["sim"]["late_commands"] == "0", f"{s['sim']}\n{out[-3000:]}"
            if case == "D":             # as the offline plant gives it
                assert s["ee_error_max"] == pytest.approx(
                    alone, abs=1e-12 if mode == "lockstep" else 1e-9)
            if mode == "lockstep":
                assert (s["joint_states_digest"], s["joint_states_count"]) == \
                    alone_digests[case], ns
    finally:
        for p, _, _ in procs.values():      # a launch that did not end, with its nodes
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait()


def test_two_namespaced_launches_in_one_domain(tmp_path, paper, plans, alone_digests):
    _two_namespaced_launches(tmp_path, paper, plans, "lockstep", alone_digests)


test_two_namespaced_launches_in_one_domain.__doc__ = _two_namespaced_launches.__doc__


@pytest.mark.realtime
@pytest.mark.alone
def test_two_realtime_namespaced_launches_in_one_domain(tmp_path, paper, plans):
    """As in lockstep, in realtime, with the planner's default 1 s of setpoints ahead (see
    drive_hosts.RealtimeHost: the drives' node takes every waiting command before it publishes
    more states, and its /clock is the servo loop's)."""
    _two_namespaced_launches(tmp_path, paper, plans, "realtime")


@pytest.mark.realtime
def test_namespaced_run_really_runs_case_B():
    from rosutil import fivebar
    r = fivebar("run", "--case", "B", "--mode", "realtime", "--namespace", "robot1", "--json")
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads(r.stdout)
    assert s["case"] == "B" and s["mode"] == "realtime" and s["reached_goal"]
    assert float(s["sim"]["real_time_factor"]) == pytest.approx(1.0, abs=0.01)


@pytest.mark.realtime
def test_ros2_topic_echo_of_every_topic():
    d = domain_id()
    procs = [node(exe, "-p", "joint_sim_node:mode:=realtime", "-p", "planner_node:duration:=60.0",
                  "-p", "planner_node:crossing_times:=[30.0]", "-p",
                  "planner_node:crossing_speeds:=[0.0333]",
                  domain=d) for exe in ("joint_sim_node", "dynamics_node", "planner_node")]
    topics = {"/clock": "rosgraph_msgs/msg/Clock", "/joint_states": "sensor_msgs/msg/JointState",
              "/fivebar/end_effector": "geometry_msgs/msg/PointStamped",
              "/fivebar/markers": "visualization_msgs/msg/MarkerArray",
              "/fivebar/setpoint": "trajectory_msgs/msg/JointTrajectory",
              "/fivebar/joint_command": "trajectory_msgs/msg/JointTrajectory",
              "/fivebar/feedforward": "trajectory_msgs/msg/JointTrajectory",
              "/fivebar/plan": "std_msgs/msg/String",
              "/fivebar/planner_status": "std_msgs/msg/String",
              "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"}

    def listed():
        r = subprocess.run([ROS2, "topic", "list"], capture_output=True, text=True, timeout=60,
                           env=env(d))
        return all(t in r.stdout for t in topics)
    try:
        with ros2_daemon(d):
            assert wait_for(listed, timeout=60)
        items = list(topics.items())
        for batch in (items[:5], items[5:]):     # five echo processes at a time
            echoes = []
            for topic, typ in batch:
                latched = topic in ("/fivebar/plan", "/fivebar/planner_status")
                qos = ["--qos-durability", "transient_local", "--qos-reliability",
                       "reliable"] if latched else []
                echoes.append((topic, subprocess.Popen(
                    [ROS2, "topic", "echo", "--once", "--no-daemon", *qos, topic, typ],
                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env(d))))
            for topic, e in echoes:
                try:
                    out, err = e.communicate(timeout=60)
                except subprocess.TimeoutExpired:
                    e.kill()
                    out, err = e.communicate()
                assert e.returncode == 0 and out.rstrip().endswith("---"), (
                    topic, out[-500:], err[-500:])
    finally:
        for p in procs:
            p.stop()


@pytest.mark.realtime
def test_ros2cli_sees_the_nodes_of_fivebar_run(tmp_path):
    """The graph of a `fivebar run` (its own ROS_DOMAIN_ID, as it prints) as ros2cli lists it:
    the four nodes, the suite's topics, a parameter read back; the run then ends cleanly on
    Ctrl-C."""
    from rosutil import Proc
    d = domain_id()
    run = Proc([os.path.join(BIN, "fivebar"), "run", "--duration", "150", "--crossing-times",
                "75", "--crossing-speeds", "0.01333", "--mode", "realtime", "--kp", "5", "5",
                "--domain-id", str(d), "--timeout", "250"], d, log=tmp_path / "run.log")
    try:
        want = ("/joint_sim_node", "/dynamics_node", "/planner_node", "/fivebar_run_monitor")
        seen = []

        def listed():
            seen.append(ros2(d, "node", "list", spin=min(3 + 2 * len(seen), 15)).stdout.split())
            return run.p.poll() is not None or all(n in seen[-1] for n in want)
        # each ros2 call is a new participant: discovery on a loaded host may take several
        assert wait_for(listed, timeout=120), (seen[-3:], run.output()[-3000:])
        assert run.p.poll() is None, run.output()[-3000:]
        suite = {"/clock", "/joint_states", "/fivebar/joint_command", "/fivebar/setpoint",
                 "/fivebar/plan", "/diagnostics"}
        topics = []

        def topics_listed():        # a new participant again: its discovery may be partial
            topics.append(ros2(d, "topic", "list", spin=min(3 + 2 * len(topics), 15)).stdout)
            return suite <= set(topics[-1].split())
        assert wait_for(topics_listed, timeout=120), topics[-3:]
        got = []

        def param_get():
            try:
                r = subprocess.run([ROS2, "param", "get", "--timeout", "10", "/joint_sim_node",
                                    "kp"], capture_output=True, text=True, timeout=45,
                                   env=env(d))
            except subprocess.TimeoutExpired:
                got.append("no answer within 45 s")
                return False
            got.append(r.stdout + r.stderr)
            return "Node not found" not in got[-1]
        with ros2_daemon(d):
            assert wait_for(param_get, timeout=120, step=0.5), got
        assert got[-1].strip() == "Double values are: [5.0, 5.0]", got
    finally:
        out = run.stop(timeout=30)
    assert "Traceback" not in out, out[-3000:]


def test_a_later_p_wins_over_a_node_section_also_under_a_namespace(tmp_path):
    """`ros2 run ... --params-file fivebar.yaml --params-file suite.yaml -p mode:=realtime -p
    kp:=[...]` under a namespace: the later -p wins over suite.yaml's /**/joint_sim_node
    section (rclpy alone keeps the section's lockstep), as `ros2 param get` shows; a typo in a
    node's section stops it with 2 and the nearest name. No commands come, so no period runs:
    nothing here depends on the wall clock (not in the realtime lane)."""
    d = domain_id()
    cfg = os.path.join(os.path.dirname(__file__), "..", "config")
    base = [ROS2, "run", "fivebar_sim", "joint_sim_node", "--ros-args", "--params-file",
            os.path.join(cfg, "fivebar.yaml"), "--params-file", os.path.join(cfg, "suite.yaml")]
    p = subprocess.Popen(base + ["-p", "mode:=realtime", "-p", "kp:=[3.0, 4.0]", "-r",
                                 "__ns:=/robot1"], env=env(d), stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        assert wait_for(lambda: "/robot1/joint_sim_node" in ros2(d, "node", "list").stdout,
                        timeout=60)
        r = ros2(d, "param", "get", "/robot1/joint_sim_node", "mode")
        assert "String value is: realtime" in r.stdout, r.stdout + r.stderr
        r = ros2(d, "param", "get", "/robot1/joint_sim_node", "kp")
        assert "[3.0, 4.0]" in r.stdout, r.stdout + r.stderr
    finally:
        os.killpg(p.pid, signal.SIGINT)             # ros2 run and the node it started
        try:
            out = p.communicate(timeout=30)[0]
        finally:
            try:
                os.killpg(p.pid, signal.SIGKILL)    # whatever of the group is left
            except ProcessLookupError:
                pass
    assert "Traceback" not in out, out[-3000:]
    typo = tmp_path / "typo.yaml"
    typo.write_text("/robot1/joint_sim_node:\n  ros__parameters:\n    torque_limt: 1.0\n")
    r = subprocess.run(base + ["--params-file", str(typo), "-r", "__ns:=/robot1"], env=env(d),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "did you mean 'torque_limit'?" in r.stdout + r.stderr


def _launch(d, *args, timeout=240, during=None):
    """`ros2 launch fivebar_bringup fivebar.launch.py ARGS`: (exit status, output); during(p)
    is called once the launch runs."""
    p = subprocess.Popen([ROS2, "launch", "fivebar_bringup", "fivebar.launch.py", *args],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env(d))
    if during is not None:
        during(p)
    out = p.communicate(timeout=timeout)[0]
    return p.returncode, out


@pytest.mark.realtime
def test_ros2_launch_fails_honestly():
    """A node killed mid-run, a bad case or mode: `ros2 launch` exits 1 (launch's only failure
    status), naming what failed (before: 0 whatever happened)."""
    from rosutil import children, cmdline
    d = domain_id()

    def kill_dynamics(p):
        def dyn():
            return [c for c in children(p.pid) if "dynamics_node" in cmdline(c)]
        assert wait_for(lambda: bool(dyn()), 60)
        time.sleep(3.0)
        os.kill(dyn()[0], signal.SIGKILL)
    rc, out = _launch(d, "case:=D", "mode:=realtime", "timeout:=120", during=kill_dynamics)
    assert rc == 1, out[-3000:]
    assert "dynamics_node-2 ended with status -9: the run failed" in out or \
        "ended with status -9" in out, out[-3000:]
    for bad, needle in (("case:=Z", "launch argument case:='Z': must be one of"),
                        ("mode:=bogus", "launch argument mode:='bogus': must be one of"),
                        ("rate:=-5", "launch argument rate:=-5.0"),
                        ("foxglove:=http", "launch argument foxglove:='http': must be an "
                         "integer >= 0 and <= 65534")):
        rc, out = _launch(d, bad, timeout=60)
        assert rc == 1 and needle in out, out[-3000:]


def test_ros2_launch_takes_params_files_a_plan_file_and_the_rate(tmp_path):
    """params_file (two files, the later winning), plan_file and rate: the recording holds the
    custom plan at 500 Hz with the drives' gains of the files."""
    d = domain_id()
    plan = tmp_path / "plan.yaml"
    plan.write_text("start: [0.08, 0.36]\ngoal: [-0.07, 0.16]\nduration: 1.7\n")
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    a.write_text("/**/joint_sim_node:\n  ros__parameters:\n    kp: [100.0, 100.0]\n")
    b.write_text("/**:\n  ros__parameters:\n    kp: [200.0, 200.0]\n")
    rec = tmp_path / "run.mcap"
    rc, out = _launch(d, f"plan_file:={plan}", "rate:=500", f"params_file:={a} {b}",
                      f"record:={rec}")
    assert rc == 0 and "case custom" in out and "goal reached" in out, out[-3000:]
    r = subprocess.run([os.path.join(BIN, "fivebar"), "analyze", str(rec), "--json"],
                       capture_output=True, text=True, timeout=120)
    s = json.loads(r.stdout)
    assert s["case"] == "custom" and s["duration"] == 1.7 and s["reached_goal"]
    js = next(t for t in s["topics"] if t["topic"] == "/joint_states")
    assert js["rate_hz"] == pytest.approx(500.0, rel=0.01)
    assert "kp [200.0, 200.0]" in out


def test_a_goal_from_ros2_topic_pub_moves_the_robot():
    """The README's commands: after case D (lockstep) a goal from `ros2 topic pub --once` is taken
    and reached, and `ros2 topic echo` shows the planner's status; `ros2 param set` changes the
    goal's duration at run time."""
    d = domain_id()
    procs = [node(exe, domain=d) for exe in ("joint_sim_node", "dynamics_node", "planner_node")]
    try:
        last = [{}]

        def status():
            """The latched status as `ros2 topic echo` shows it ({} when this echo got none)."""
            r = ros2(d, "topic", "echo", "/fivebar/planner_status", "std_msgs/msg/String",
                     "--once", "--qos-durability", "transient_local", "--qos-reliability",
                     "reliable", "--full-length", "--field", "data", timeout=60)
            text = r.stdout
            last[0] = json.loads(text[text.index("{"):text.rindex("}") + 1]) if "{" in text \
                else {}
            return last[0]

        assert wait_for(lambda: status().get("status") == "finished", 90)
        r = ros2(d, "param", "set", "/planner_node", "goal_duration", "3.0")
        assert "Set parameter successful" in r.stdout, r.stdout + r.stderr
        r = subprocess.run([ROS2, "topic", "pub", "--once", "-w", "1", "--keep-alive", "2",
                            "/fivebar/goal",
                            "geometry_msgs/msg/PointStamped",
                            "{header: {frame_id: base}, point: {x: 0.1, y: 0.345}}"],
                           capture_output=True, text=True, timeout=60, env=env(d))
        assert r.returncode == 0, r.stdout + r.stderr
        assert wait_for(lambda: (lambda s: s.get("goals", {}).get("taken") == 1
                                 and s["status"] == "finished")(status()), 90), last[0]
        s = last[0]
        assert s["goal"] == [0.1, 0.345] and s["start"] == [-0.1, 0.145]
        assert s["t_end"] - s["t_start"] == pytest.approx(3.0)
    finally:
        out = "".join(p.stop() for p in procs)
    assert "Traceback" not in out, out[-3000:]
    assert "goal (0.1, 0.345) m: planning" in out
