"""Two hosts: the simulated drives alone in one network namespace, planner, dynamics and recorder
in another, joined by a veth pair with addresses of our own (UDP only, discovery by static peers,
nothing leaves the two namespaces). Realtime at 1 kHz still has no underrun and no late command."""
import json
import os
import subprocess
import uuid

import pytest

from rosutil import BIN, domain_id, env

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]
CFG = os.path.join(os.path.dirname(__file__), "..", "config")


def _ip(*args):
    return subprocess.run(["ip", *args], capture_output=True, text=True)


@pytest.fixture
def two_hosts():
    tag = uuid.uuid4().hex[:6]
    a, b, va, vb = f"fb{tag}a", f"fb{tag}b", f"fv{tag}a", f"fv{tag}b"
    r = _ip("netns", "add", a)
    if r.returncode != 0:
        pytest.skip(f"cannot create network namespaces here: "
                    f"{r.stderr.strip() or 'ip netns add failed'}")
    try:
        steps = [("netns", "add", b), ("link", "add", va, "type", "veth", "peer", "name", vb),
                 ("link", "set", va, "netns", a), ("link", "set", vb, "netns", b),
                 ("-n", a, "addr", "add", "10.231.77.1/30", "dev", va),
                 ("-n", b, "addr", "add", "10.231.77.2/30", "dev", vb),
                 ("-n", a, "link", "set", "lo", "up"), ("-n", b, "link", "set", "lo", "up"),
                 ("-n", a, "link", "set", va, "up"), ("-n", b, "link", "set", vb, "up")]
        for s in steps:
            r = _ip(*s)
            if r.returncode != 0:
                pytest.skip(f"cannot set up the veth pair: ip {' '.join(s)}: {r.stderr.strip()}")
        yield (a, "10.231.77.1"), (b, "10.231.77.2")
    finally:
        _ip("netns", "del", a)
        _ip("netns", "del", b)


@pytest.mark.realtime
def test_realtime_across_two_network_namespaces(two_hosts, tmp_path, case_d_live):
    (ns_a, ip_a), (ns_b, ip_b) = two_hosts
    rec = tmp_path / "two_hosts.mcap"
    # across a network a lost datagram is repaired at the writer's next heartbeat (20 ms with
    # config/fastdds_network.xml): the horizon covers repairs plus a host stall
    horizon = tmp_path / "horizon.yaml"
    horizon.write_text("/**/planner_node:\n  ros__parameters:\n    horizon: 0.5\n")
    d = domain_id()

    def host_env(peer):
        e = env(d)
        e.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_STATIC_PEERS=peer,
                 FASTDDS_BUILTIN_TRANSPORTS="UDPv4",
                 FASTRTPS_DEFAULT_PROFILES_FILE=os.path.join(CFG, "fastdds_network.xml"))
        return e
    # the drives wait for the observer of the states of a recorded run: its recorder
    sim = subprocess.Popen(["ip", "netns", "exec", ns_a, os.path.join(BIN, "joint_sim_node"),
                            "--ros-args",
                            "--params-file", os.path.join(CFG, "fivebar.yaml"), "--params-file",
                            os.path.join(CFG, "suite.yaml"), "-p", "joint_sim_node:mode:=realtime",
                            "-p", "joint_sim_node:wait_for_subscribers:=1", "-p",
                            "joint_sim_node:start_buffer:=0.3"],
                           env=host_env(ip_b), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                           text=True)
    try:
        r = subprocess.run(["ip", "netns", "exec", ns_b, os.path.join(BIN, "fivebar"), "run",
                            "--case", "D",
                            "--external-drives", "--record", str(rec), "--params-file",
                            str(horizon), "--json", "--domain-id", str(d), "--timeout", "120"],
                           env=host_env(ip_a), capture_output=True, text=True, timeout=200)
        assert r.returncode == 0, r.stderr[-3000:] + r.stdout[-3000:]
        s = json.loads(r.stdout)
    finally:
        sim.terminate()
        out = sim.communicate(timeout=30)[0]
    assert s["sim"]["mode"] == "realtime", out[-2000:]
    errors = [line for line in out.splitlines() if "ERROR" in line or "WARN" in line]
    assert int(s["sim"]["underruns"]) == 0 and int(s["sim"]["late_commands"]) == 0, errors
    assert s["reached_goal"] and s["assembly_after"] == "right"
    details = {k: s.get(k) for k in ("samples", "t_first", "t_last", "received", "sim")}
    assert s["samples"] == 2001, details
    # the same commands applied: the lockstep run's error (this session's, on this host)
    lockstep = case_d_live["ee_error_max"]
    assert s["ee_error_max"] == pytest.approx(lockstep, abs=1e-9), (details, errors)
