"""The live view's derived series (no ROS): what a person watching a crossing wants next to the raw
topics, computed from the joint states (C from the link encoders, the motor torques) and the plan
being followed.

One sample (a JSON object, the /fivebar/live channel of `fivebar watch --foxglove`) holds, at sim
time t (s): C and the plan's C_plan (m), the tracking error |C - C_plan| (m), the type 2 measure
kappa_2 (kinematics.type2_measure: dimensionless, the sine from BC to DC, zero on the singularity,
its sign the assembly mode), the linkage's joints A, B, C, D, E (m, frame base), the motor
torques (N m) and the drives' diagnostics (level 0 OK, 1 WARN, 2 ERROR, and message). Fields that
need the plan (C too: the robot's geometry comes with it) are null until one is known.
"""
from __future__ import annotations

import math

from fivebar_common import cdr
from fivebar_common.ros_interface import DRIVES_STATUS, MOTORS, status_namespace
from fivebar_dynamics.kinematics import (KinematicsError, chain_c, continuing_mode, dk,
                                         joint_positions, type2_measure)
from fivebar_dynamics.plan_document import robot_from_document, trajectory_from_document

LIVE_TOPIC = "fivebar/live"        # a channel of the live view only, not a ROS topic
DEFAULT_PORT = 8765                # the live view's WebSocket port (Foxglove's own default)
# the JSON schema of one sample: Foxglove's panels offer its fields by name
SCHEMA = {
    "type": "object",
    "title": "fivebar/live",
    "properties": {
        "header": {"type": "object", "properties": {"stamp": {"type": "object", "properties": {
            "sec": {"type": "integer"}, "nsec": {"type": "integer"}}}}},
        "t": {"type": "number", "description": "sim time, s"},
        "plan_time": {"type": ["number", "null"], "description": "t - t_start of the plan, s"},
        "C": {"type": ["array", "null"], "items": {"type": "number"},
              "description": "end effector from the joint states, m"},
        "C_plan": {"type": ["array", "null"], "items": {"type": "number"},
                   "description": "the plan's end effector at t, m"},
        "error": {"type": ["number", "null"], "description": "|C - C_plan|, m"},
        "kappa2": {"type": ["number", "null"], "description": "type 2 measure, 1 (0: singular)"},
        "zero": {"type": "number", "description": "0: the line kappa2 crosses"},
        "points": {"type": ["array", "null"], "description": "A, B, C, D, E (x, y), m"},
        "tau": {"type": ["array", "null"], "items": {"type": "number"},
                "description": "motor torques, N m"},
        "drives": {"type": ["object", "null"], "description": "level and message of the drives' "
                   "diagnostics"},
    },
}


def drives_of(statuses, own: str):
    """({level, message}, mode) of the drives' status of namespace own ("" for the root) among
    /diagnostics statuses (rclpy's or a decoder's: level as bytes or int), or None."""
    for st in statuses:
        if st.name.endswith(": " + DRIVES_STATUS) and status_namespace(st.name) == own:
            level = st.level
            level = int.from_bytes(level, "little") if isinstance(level, bytes) else int(level)
            mode = next((kv.value for kv in st.values if kv.key == "mode"), None)
            return {"level": level, "message": st.message}, mode
    return None


class LiveSeries:
    """Samples at sim time t from the latest joint state, the plan and the drives' status."""

    def __init__(self):
        self.next_ns = 0
        self.p = self.traj = None
        self.t_start = 0.0
        self.plan_id = None
        self.tau = None
        self.drives = None
        self.last_c = self.prev_c = None

    def set_plan(self, doc: dict):
        """The plan document now followed (fivebar/plan); MessageError if it is not valid."""
        p = robot_from_document(doc)
        traj, t_start, _, plan_id = trajectory_from_document(doc, p)
        self.p, self.traj, self.t_start, self.plan_id = p, traj, t_start, plan_id

    def _plan_c(self, t: float) -> list:
        """The plan's C at sim time t (its start before it, its goal after it)."""
        tp = min(max(t - self.t_start, 0.0), self.traj.T)
        c = self.traj.c_jet(self.traj.plan_time(tp), 0)
        return [float(c[0][0]), float(c[1][0])]

    def from_joint_state_cdr(self, data: bytes, every_ns: int):
        """The sample of a serialized sensor_msgs/JointState, once every every_ns of the stamps
        (the first at or after each step; None for the states between)."""
        t_ns = cdr.Reader(data).time()
        if t_ns < self.next_ns:
            return None
        self.next_ns = t_ns + every_ns
        _, names, q, _, effort = cdr.decode_joint_state(data)
        return self.from_joint_state(t_ns, names, q, effort)

    def from_joint_state(self, t_ns: int, names, position, effort) -> dict:
        """The sample of a joint state: the motor torques from its efforts; C by leg 1's chain
        (joint_a and the passive joint_b: exact), else from joint_a, joint_e in the assembly mode
        nearest the extrapolation of the last two C's (kinematics.dk: through a type 2 crossing
        too), once the robot is known (the plan)."""
        at = {n: i for i, n in enumerate(names)}
        if len(effort) == len(names) and all(m in at for m in MOTORS):
            self.tau = [float(effort[at[m]]) for m in MOTORS]
        x = y = None
        if self.p is not None and "joint_a" in at:
            qa = float(position[at["joint_a"]])
            if "joint_b" in at:
                x, y = chain_c(self.p, qa, float(position[at["joint_b"]]))
            elif "joint_e" in at:
                qe = float(position[at["joint_e"]])
                try:
                    both = [dk(self.p, qa, qe, m) for m in ("left", "right")]
                except KinematicsError:
                    both = []
                if both:
                    last = self.last_c or self._plan_c(t_ns * 1e-9)
                    x, y = both[continuing_mode(both, last, self.prev_c or last)]
        if x is not None:
            self.prev_c, self.last_c = self.last_c, (x, y)
        return self.sample(t_ns, x, y)

    def sample(self, t_ns: int, x, y) -> dict:
        """The sample of C = (x, y) (None: not known) at t_ns (ns of sim time)."""
        t = t_ns * 1e-9
        s = {"header": {"stamp": {"sec": t_ns // 10**9, "nsec": t_ns % 10**9}}, "t": t,
             "plan_time": None, "C": None if x is None else [x, y], "C_plan": None,
             "error": None, "kappa2": None, "zero": 0.0, "points": None, "tau": self.tau,
             "drives": self.drives}
        if self.traj is None or x is None:
            return s
        cp = self._plan_c(t)
        s.update(plan_time=t - self.t_start, C_plan=cp,
                 error=math.hypot(x - cp[0], y - cp[1]),
                 kappa2=float(type2_measure(self.p, x, y)))
        try:
            s["points"] = [[float(a), float(b)] for a, b in joint_positions(self.p, x, y)]
        except KinematicsError:
            pass            # C out of a leg's reach: no linkage to draw
        return s
