"""What joint_sim_node takes in for the drives: the stamped command windows
(fivebar/joint_command), the forward form of ros2_control's forward controllers (realtime) and,
in lockstep, the recorders' progress (docs/interface.md). A bad message is rejected (logged once
per kind, counted in the diagnostics), never raised."""
from __future__ import annotations

import numpy as np
from std_msgs.msg import Float64MultiArray, Header
from trajectory_msgs.msg import JointTrajectory

from fivebar_common.ros_interface import (FORWARD_TOPICS, PROGRESS_TOPIC, MessageError,
                                          command_periods, forward_values)
from fivebar_common.ros_node import QOS_STREAM, guarded


class DriveInputs:
    """The node's command subscriptions, handed to its host (node.host) once configured."""

    def __init__(self, node, takes_progress: bool):
        self.n = node
        self.taken = 0          # command messages taken (valid or not): the host drains them
        rejects = node.rejects
        node.create_subscription(JointTrajectory, "fivebar/joint_command",
                                 guarded(node, rejects, self.on_command), QOS_STREAM, raw=True)
        self.forward = [None, None]         # the latest forward-form command of each motor
        for i, topic in enumerate(FORWARD_TOPICS):
            node.create_subscription(Float64MultiArray, topic, guarded(
                node, rejects, lambda m, i=i: self.on_forward(i, m)), QOS_STREAM)
        if takes_progress:
            node.create_subscription(Header, PROGRESS_TOPIC, self.on_progress, 10)

    def on_command(self, data):
        """A serialized window of stamped commands: each point on the period grid is buffered
        for its period."""
        n = self.n
        self.taken += 1
        if n.host is None:
            n.rejects("command while unconfigured", "the drives are not configured")
            return
        try:
            k, v, off_grid = command_periods(data, n.period_ns, n.host.drive.buffer.max_ahead + 1)
        except MessageError as e:
            n.rejects("command", str(e))
            return
        for t in off_grid:
            n.rejects("command off the period grid", f"stamp {t * 1e-9:.9f} s")
        n.host.put_window(k, v["positions"], v["velocities"], v["effort"])

    def on_forward(self, i, msg):
        """A forward-form command of motor i (ros_interface: FORWARD_TOPICS): with the other
        motor's latest, the command of the next period the servo loop steps (realtime; lockstep
        needs stamps)."""
        n = self.n
        self.taken += 1
        try:
            v = forward_values(msg.data)
        except MessageError as e:
            n.rejects("forward command", f"{FORWARD_TOPICS[i]}: {e}")
            return
        if n.host is None:
            n.rejects("command while unconfigured", "the drives are not configured")
            return
        if n.host.forward_refused:
            n.rejects(f"forward command in {n.mode}", n.host.forward_refused)
            return
        self.forward[i] = v
        if None not in self.forward:
            q, qd, tau = np.array(self.forward).T      # rows per field, a column per motor
            n.host.put_forward(q, qd, tau)

    def on_progress(self, msg):
        if self.n.host is not None:
            self.n.host.on_progress(msg)
