"""Long runs: ten minutes of sim time through the node suite with flat memory."""
import os

import pytest

from rosutil import domain_id, env, node, wait_for

pytestmark = [pytest.mark.ros]


@pytest.mark.soak
@pytest.mark.timeout(900)       # it waits up to 600 s for the 600 s of sim time
def test_ten_minutes_of_sim_time_keep_memory_flat():
    """10 minutes of sim time in lockstep (600,000 periods: the plan, then its goal held): no
    node's resident memory grows by more than 2 MB between minute 1 and minute 10 (60 B per period,
    as once measured, would be 32 MB), and no node saw a second source in the test's domain (the
    endpoints of another test's nodes cost each node megabytes: scripts/test.sh gives the lanes
    that run side by side disjoint domains)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from fivebar_common.ros_node import QOS_STREAM
    d = domain_id()
    procs = {"sim": node("joint_sim_node", "-p", "joint_sim_node:max_time:=600.0", domain=d),
             "dyn": node("dynamics_node", domain=d), "plan": node("planner_node", domain=d)}
    os.environ.update(env(d))
    rclpy.init()
    n = rclpy.create_node("memory_test")
    t = [0.0]
    foreign = set()

    def on_diag(m):
        for st in m.status:
            if "second source" in st.message or not st.name.startswith(
                    ("/joint_sim_node:", "/dynamics_node:", "/planner_node:")):
                foreign.add(f"{st.name}: {st.message}")
            elif "harmonic drives" in st.name:
                t[0] = max(t[0], float(next(kv.value for kv in st.values if kv.key == "sim_time")))
    n.create_subscription(DiagnosticArray, "/diagnostics", on_diag, QOS_STREAM)

    def rss():
        out = {}
        for k, p in procs.items():
            with open(f"/proc/{p.p.pid}/status") as f:
                out[k] = {line.split(":")[0]: int(line.split()[1]) * 1024 for line in f
                          if line.startswith(("VmRSS", "RssAnon", "RssFile", "RssShmem"))}
        return out

    def spin():
        rclpy.spin_once(n, timeout_sec=0.05)
    try:
        assert wait_for(lambda: t[0] >= 60.0, spin=spin, timeout=120)
        first = rss()
        assert wait_for(lambda: t[0] >= 600.0, spin=spin, timeout=600)
        last = rss()
    finally:
        n.destroy_node()
        rclpy.try_shutdown()
        for p in procs.values():
            p.stop()
    growth = {k: {f: last[k][f] - first[k][f] for f in first[k]} for k in first}
    print("resident memory growth from minute 1 to minute 10 (bytes):", growth)
    assert not foreign, sorted(foreign)[:5]
    assert all(g["VmRSS"] < 2 * 1024 * 1024 for g in growth.values()), growth
