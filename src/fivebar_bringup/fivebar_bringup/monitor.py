"""In-run observer used by `fivebar run`: collects the suite's topics and summarises a run."""
from __future__ import annotations

import json

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from std_msgs.msg import Header, String

from fivebar_common import cdr
from fivebar_common.ros_interface import (AFTER_PLAN_KEYS, DRIVES_STATUS, PROGRESS_TOPIC,
                                          fault_after, stamp_to_ns, status_namespace,
                                          status_report)

from .analysis import commands_of, joint_states_digest
from fivebar_common.ros_node import QOS_LATCHED_READER, QOS_OBSERVE, QOS_STREAM, sweep_of


class Monitor(Node):
    """Per-tick topics are taken raw (serialized) during the run and decoded afterwards, so that
    observing costs the loop as little as possible. With streams=False (a recorded run: its
    summary and digest come from the recording) it takes none of them, so that the drives'
    per-period messages have one reader, the recorder, and not two (a second reader cost lockstep
    a quarter of its speed); it then follows the run by the plan, the status and the
    diagnostics."""

    def __init__(self, namespace="", digest=False, commands=False, streams=True):
        super().__init__("fivebar_run_monitor", namespace=namespace)
        self.plans = {}
        self.first_plan = None
        self.bad_messages = 0
        self.foreign = {}
        self.followed = []
        self.status = None
        self._raw = {"ee": [], "cmd": [], "js": []}
        self.ee, self.cmd = {}, {}          # decoded from _raw by decode()
        # the drives' status up to the first report at or after the plan's end
        self.sim_diag = {}
        # their last report after it (the run's teardown; external drives starved of commands once
        # the run stops its nodes)
        self.sim_after = {}
        # their first ERROR before the plan's end: a run fails on it even when a later report is
        # OK again (a lockstep stall that resumed), and no matter how late this node spins
        self.sim_error = None
        self.dyn_diag = {}
        self.create_subscription(String, "fivebar/plan", self._plan, QOS_LATCHED_READER)
        self.create_subscription(String, "fivebar/planner_status", self._status,
                                 QOS_LATCHED_READER)
        self._subs = []
        self.streams = streams
        if commands and streams:
            self._subs.append(self.create_subscription(JointTrajectory, "fivebar/joint_command",
                                                       self._raw["cmd"].append, QOS_OBSERVE,
                                                       raw=True))
        if digest and streams:
            self._subs.append(self.create_subscription(JointState, "joint_states",
                                                       self._raw["js"].append,
                                                       QOS_OBSERVE, raw=True))
        self.armed = False
        self.create_subscription(DiagnosticArray, "/diagnostics", self._diag, QOS_STREAM)
        self.recorded_until = None      # stamp up to which the recorder has taken the streams
        self.create_subscription(Header, PROGRESS_TOPIC, self._progress, 10)
        sweep_of(self)

    def _progress(self, m):
        t = m.stamp.sec * 1_000_000_000 + m.stamp.nanosec
        self.recorded_until = t if self.recorded_until is None else max(self.recorded_until, t)

    def recorder_done(self) -> bool:
        """The recorder has taken the joint states up to the plan's end."""
        end = self.t_end_ns()
        return end is not None and self.recorded_until is not None and self.recorded_until >= end

    EXPECTED_PUBLISHERS = {"fivebar/plan": 1, "fivebar/setpoint": 1, "fivebar/joint_command": 1,
                           "/clock": 1,
                           "joint_states": 1, "fivebar/end_effector": 1, "fivebar/feedforward": 1,
                           "fivebar/markers": 1, "fivebar/planner_status": 1, "/diagnostics": 3}

    def _own_namespace(self) -> str:
        ns = self.get_namespace()
        return "" if ns == "/" else ns.rstrip("/")

    def check_sources(self):
        """Publishers on the suite's topics beyond the run's own (graph API): the most seen.
        /diagnostics is global by convention: only this namespace's publishers count there."""
        for topic, expected in self.EXPECTED_PUBLISHERS.items():
            name = self.resolve_topic_name(topic)
            if topic == "/diagnostics":
                mine = (self._own_namespace() or "/")
                n = sum(1 for i in self.get_publishers_info_by_topic(name)
                        if (i.node_namespace.rstrip("/") or "/") == mine)
            else:
                n = self.count_publishers(name)
            if n > expected:
                self.foreign[topic] = max(n, self.foreign.get(topic, 0))
        return self.foreign

    def arm(self):
        """Subscribe to fivebar/end_effector, which the sim waits for, once the other streams are
        matched: then nothing of the run is missed (with streams=False: nothing to subscribe)."""
        if not self.armed and self.plan_doc is not None and all(s.get_publisher_count() > 0 for s
                                                                in self._subs):
            self.armed = True
            if not self.streams:
                return True
            self.create_subscription(PointStamped, "fivebar/end_effector", self._raw["ee"].append,
                                     QOS_OBSERVE, raw=True)
        return self.armed

    def decode(self):
        """Decode what arrived raw: ee {stamp_ns: (x, y)}, cmd {stamp_ns: effort}."""
        from rclpy.serialization import deserialize_message
        self.ee = {}
        for b in self._raw["ee"]:
            m = deserialize_message(b, PointStamped)
            self.ee[stamp_to_ns(m.header.stamp)] = (m.point.x, m.point.y)
        self.cmd = commands_of(deserialize_message(b, JointTrajectory) for b in self._raw["cmd"])

    @property
    def plan_doc(self):
        """The plan that ran: the last one the dynamics node followed, else the first seen."""
        return self.plans.get(self.followed[-1] if self.followed else None,
                              self.plans.get(self.first_plan))

    def _json(self, m, keys):
        try:
            doc = json.loads(m.data)
            if isinstance(doc, dict) and all(k in doc for k in keys):
                return doc
        except ValueError:
            pass
        self.bad_messages += 1
        self.get_logger().warning(f"ignored a malformed message [{self.bad_messages} so far]",
                                  throttle_duration_sec=1.0)
        return None

    def _plan(self, m):
        doc = self._json(m, ("plan_id", "spec", "t_start", "rate"))
        if doc is not None:
            self.plans[str(doc["plan_id"])] = doc
            self.first_plan = self.first_plan or str(doc["plan_id"])

    def _status(self, m):
        doc = self._json(m, ("status", "plan_id", "t_end"))
        if doc is not None and isinstance(doc.get("t_end"), (int, float)):
            self.status = doc

    def _diag(self, m):
        for st in m.status:
            if status_namespace(st.name) != self._own_namespace():
                continue            # another robot's node on the global /diagnostics
            if DRIVES_STATUS in st.name:
                d = status_report(st)
                if self.finished():
                    self.sim_after = d
                else:
                    self.sim_diag = d
                    end = self.t_end_ns()
                    if d["level"] == 2 and self.sim_error is None and not fault_after(
                            d, None if end is None else end * 1e-9):
                        self.sim_error = d
            elif "feedforward" in st.name:
                self.dyn_diag = vals = {kv.key: kv.value for kv in st.values}
                if vals.get("plan_id", "None") != "None" and vals["plan_id"] not in self.followed:
                    self.followed.append(vals["plan_id"])

    def t_end_ns(self):
        if self.status is None:
            return None
        return int(round(self.status["t_end"] * 1e9))

    def sim_time(self):
        """Sim time of the latest sim diagnostics (a cheap progress signal during the run)."""
        v = self.sim_diag.get("sim_time")
        return float(v) if v is not None else None

    def streams_complete(self):
        """Every per-period stream taken raw has reached the end of the plan (a fast lockstep run
        may still be delivering when the planner says it is finished), and the dynamics node, if
        there is one, has reported on the plan (its peak commands; a lockstep case D can end
        before this node's /diagnostics has matched the dynamics node's writer)."""
        end = self.t_end_ns()
        for raw in (self._raw["js"], self._raw["ee"]):      # each begins with its stamp
            if raw and end is not None and cdr.Reader(raw[-1]).time() < end:
                return False
        plan = None if self.status is None else str(self.status.get("plan_id"))
        return plan in self.followed or not self.count_publishers("fivebar/joint_command")

    def started(self):
        return bool(self._raw["ee"]) or (self.sim_time() or 0.0) > 0.0

    def finished(self):
        end = self.t_end_ns()
        t = self.sim_time()
        return end is not None and t is not None and t * 1e9 >= end


def summarize_run(mon: Monitor, recording=None) -> dict:
    """Tracking error, torques, crossing and assembly modes of the run's recording, or of what the
    monitor saw (no recording, or a failed one)."""
    from .analysis import AnalysisError, analyze, analyze_data

    mon.decode()
    try:
        if recording is not None:
            out = analyze(recording, namespace=mon._own_namespace())
            out.pop("topics", None)
            out["sim"] = mon.sim_diag
        else:
            out = analyze_data(mon.plan_doc, mon.ee, mon.cmd, diag=mon.sim_diag)
    except AnalysisError as e:
        return {"plan_id": None, "error": str(e), "sim": mon.sim_diag}
    out.pop("series", None)
    if mon.sim_after:
        out["sim_after_plan"] = {k: mon.sim_after.get(k) for k in AFTER_PLAN_KEYS}
    out["dynamics"] = mon.dyn_diag
    if "peak_command" not in out and "peak_command_1" in mon.dyn_diag:
        out["peak_command"] = [float(mon.dyn_diag["peak_command_1"]),
                               float(mon.dyn_diag["peak_command_2"])]
        out["commands"] = int(mon.dyn_diag["commands"])
    if mon._raw["js"]:
        end = mon.t_end_ns()
        out["joint_states_digest"], out["joint_states_count"] = joint_states_digest(
            mon._raw["js"], end if end is not None else 1 << 62)
    if mon.streams:
        out["received"] = {"fivebar/end_effector": len(mon._raw["ee"]),
                           "fivebar/joint_command": len(mon._raw["cmd"]),
                           "joint_states": len(mon._raw["js"])}
    return out
