"""Goals at run time: a running suite (lockstep, recorded) takes goals on fivebar/goal one after
the other, one of them back across the type 2 singularity. Each motion is held to the same plan
run alone (the offline plant from rest), the robot to rest between them, and a goal sent while
the robot moves is refused.

The drives hold with their motor PD (the recommended gains, as real drives do after a move): with
the paper's pure feedforward the undamped plant keeps the residual vibration of one motion (its
2.7e-8 m at the goal) and the next crossing amplifies it (measured: 1.1e-6 m instead of 1.9e-7 m
alone)."""
import json
import math
import os

import pytest

from rosutil import BIN, Proc, domain_id, env, node, wait_for

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]

# after case D (0.1, 0.345) -> (-0.1, 0.145): back across, then on that side, then across again
GOALS = ((0.1, 0.345), (0.05, 0.3), (-0.05, 0.2))
REST_S = 3.0


def _alone(doc):
    """The plan of a document, solved again from its spec and run alone: the offline plant from
    rest at its start."""
    import numpy as np

    from fivebar_dynamics.plan_document import robot_from_document
    from fivebar_planner.plan import PlanSpec, build_plan
    from fivebar_sim.simulate import GAINS, SimConfig, simulate
    p = robot_from_document(doc)
    sp = doc["spec"]
    plan = build_plan(PlanSpec(**{k: tuple(v) if isinstance(v, list) else v
                                  for k, v in sp.items()}), p)
    assert np.array_equal(plan.law.cheb, doc["chebyshev"])
    return simulate(p, plan, SimConfig(gains=GAINS["pd"])).summary


def test_three_goals_at_run_time_each_as_its_plan_alone(tmp_path):
    import rclpy
    from geometry_msgs.msg import PointStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    from fivebar_bringup.analysis import analyze, load
    from fivebar_common.ros_interface import stamp_to_ns
    from fivebar_common.ros_node import QOS_LATCHED_READER, QOS_STREAM

    d = domain_id()
    rec = tmp_path / "goals.mcap"
    recorder = Proc([os.path.join(BIN, "recorder"), "--output", str(rec)], d,
                    log=tmp_path / "recorder.log")
    logs = {n: tmp_path / f"{n}.log" for n in ("planner_node", "dynamics_node", "joint_sim_node")}
    # the drives hold with their PD, and wait for this test as an observer besides the recorder
    # (a busy host's discovery must not let the first plan run before the test sees it)
    args = {"joint_sim_node": ("-p", "joint_sim_node:kp:=[20000.0, 20000.0]", "-p",
                               "joint_sim_node:kd:=[50.0, 50.0]", "-p",
                               "joint_sim_node:wait_for_subscribers:=2"),
            "planner_node": ("-p", "planner_node:t_start:=1.0")}
    nodes = [node(n, *args.get(n, ()), domain=d, log=logs[n]) for n in logs]
    os.environ.update(env(d))
    rclpy.init()
    status, clock = [], [None]
    try:
        n = rclpy.create_node("goal_sender")
        pub = n.create_publisher(PointStamped, "fivebar/goal", 10)
        n.create_subscription(String, "fivebar/planner_status",
                              lambda m: status.append(json.loads(m.data)), QOS_LATCHED_READER)
        n.create_subscription(Clock, "/clock",
                              lambda m: clock.__setitem__(0, stamp_to_ns(m.clock) * 1e-9),
                              QOS_STREAM)

        def spin():
            rclpy.spin_once(n, timeout_sec=0.02)

        # the planner's latched "waiting" says that the status reader is matched; only then the
        # drives' second observer, so that the first plan cannot run (a lockstep plan lasts
        # about a second) before this test can see it running
        assert wait_for(lambda: status, 60, spin=spin)
        assert status[0]["status"] == "waiting", status
        n.create_subscription(PointStamped, "fivebar/end_effector", lambda m: None,
                              QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))

        def send(x, y):
            m = PointStamped()
            m.header.frame_id = "base"
            m.point.x, m.point.y = x, y
            pub.publish(m)

        def rested():
            s = status[-1] if status else {}
            return (s.get("status") == "finished" and clock[0] is not None
                    and clock[0] >= s["t_end"] + REST_S)

        assert wait_for(lambda: pub.get_subscription_count() > 0
                        and status[-1]["status"] == "running", 60, spin=spin), status[-3:]
        send(0.0, 0.3)                          # while moving: refused, not queued
        assert wait_for(lambda: status[-1].get("last_goal") is not None, 20, spin=spin)
        refused = status[-1]["last_goal"]
        for x, y in GOALS:
            assert wait_for(rested, 120, spin=spin), status[-1:]
            taken = status[-1]["goals"]["taken"]
            send(x, y)
            assert wait_for(lambda: status[-1]["goals"]["taken"] > taken, 30, spin=spin), \
                status[-1]
        assert wait_for(rested, 120, spin=spin), status[-1:]
        send(1.0, 1.0)                          # out of reach: no motion, and the robot stays
        assert wait_for(lambda: status[-1]["last_goal"]["goal"] == [1.0, 1.0], 30, spin=spin)
        failed = status[-1]
    finally:
        rclpy.try_shutdown()
        out = {k: p.stop() for k, p in zip(logs, nodes)}
        recorder.stop(timeout=60)
    assert refused["result"] == "refused" and "moving" in refused["why"], refused
    assert failed["last_goal"]["result"] == "failed" and "reach" in failed["last_goal"]["why"]
    assert failed["status"] == "finished" and failed["goals"] == {"taken": 3, "refused": 1,
                                                                  "failed": 1}
    assert "Traceback" not in "".join(out.values())

    names, data, _, _ = load(rec)
    docs = {}
    for m in data["fivebar/plan"]:
        doc = json.loads(m.data)
        docs.setdefault(doc["plan_id"], doc)
    docs = sorted(docs.values(), key=lambda doc: doc["t_start"])
    assert [tuple(doc["spec"]["goal"]) for doc in docs[1:]] == list(GOALS)
    ee = sorted((stamp_to_ns(m.header.stamp) * 1e-9, m.point.x, m.point.y)
                for m in data["fivebar/end_effector"])
    crossings = []
    for i, doc in enumerate(docs):
        got = analyze(rec, plan_id=doc["plan_id"])
        assert [p["plan_id"] for p in got["plans"]] == [d_["plan_id"] for d_ in docs]
        assert got["plan_id"] == doc["plan_id"] and got["t_start"] == doc["t_start"]
        alone = _alone(doc)
        crossings.append(len(doc["crossings"]))
        print(f"plan {i}: {doc['spec']['start']} -> {doc['spec']['goal']}, t_start "
              f"{doc['t_start']:g} s, {len(doc['crossings'])} crossing(s): error max "
              f"{got['ee_error_max']:.4e} m (alone {alone['ee_error_max']:.4e}), goal distance "
              f"{got['goal_distance']:.3e} m (alone {alone['goal_distance']:.3e})")
        assert got["reached_goal"], got
        assert abs(got["ee_error_max"] - alone["ee_error_max"]) < 1e-8
        assert abs(got["goal_distance"] - alone["goal_distance"]) < 1e-8
        if i + 1 < len(docs):
            t_end = doc["t_start"] + doc["spec"]["duration"]
            rest = [(x, y) for t, x, y in ee if t_end <= t <= docs[i + 1]["t_start"]]
            assert len(rest) > REST_S * 900
            drift = max(math.hypot(x - rest[0][0], y - rest[0][1]) for x, y in rest)
            print(f"  at rest {len(rest)} states: drift {drift:.3e} m")
            assert drift < 1e-6
    assert crossings == [1, 1, 0, 1], "back across, on that side, across again"
    before = [(x, y) for t, x, y in ee if t <= docs[0]["t_start"]]
    assert len(before) > 900            # the first plan's 1 s wait at its start: no creep
    assert max(math.hypot(x - 0.1, y - 0.345) for x, y in before) < 1e-12
