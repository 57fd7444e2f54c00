"""What a ROS user types, with the real ROS 2 Jazzy tools (../shared/ros2-tools): `ros2 param set`
takes effect on a dynamic parameter and is refused on a read-only one without killing the node,
`ros2 param describe` names the parameter, its type, range and description."""
import os
import subprocess
import time

import pytest

from rosutil import BIN, domain_id, env, node, wait_for

pytestmark = pytest.mark.timeout(300)
ROS2 = os.path.join(BIN, "ros2")
TOOLS = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "ros2-tools")

if not os.path.exists(ROS2):
    pytestmark = [pytestmark, pytest.mark.skip(
        reason=f"the ROS 2 command-line tools are not installed: {os.path.abspath(TOOLS)} is absent "
               "(a full ROS 2 install has them natively)")]


def ros2(d, verb, cmd, *args, timeout=60):
    """A ros2cli call without the daemon, waiting up to 3 s for discovery."""
    return subprocess.run([ROS2, verb, cmd, "--spin-time", "3", *args], capture_output=True, text=True,
                          timeout=timeout, env=env(d))


@pytest.fixture
def sim_node():
    d = domain_id()
    sim = node("joint_sim_node", "-p", "joint_sim_node:mode:=realtime", "-p", "joint_sim_node:max_time:=0.0", domain=d)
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
    assert "Set parameter successful" not in r.stdout and "kp" in (r.stdout + r.stderr), r.stdout + r.stderr
    r = ros2(d, "param", "set", "/joint_sim_node", "rate", "500.0")
    assert "Set parameter successful" not in r.stdout and "read-only" in (r.stdout + r.stderr).lower()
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
    assert "Type: double array" in by["kp"] and "N m/rad" in by["kp"] and "Read only" not in by["kp"]
    assert "valid: 2 finite numbers >= 0" in by["kp"]
    assert "Type: double" in by["rate"] and "Hz" in by["rate"] and "Read only: true" in by["rate"]
    assert "Min value: 0.0" in by["rate"] and "Max value: 20000.0" in by["rate"]
    assert "Type: string" in by["mode"] and "realtime" in by["mode"]
