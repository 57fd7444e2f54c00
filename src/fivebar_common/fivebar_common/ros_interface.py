"""The suite's ROS interface in standard message types: names, encodings, checks.

No rclpy here: these functions fill and read message objects, so they are testable offline.

Windows. Setpoints and commands are streamed ahead of time as trajectory_msgs/JointTrajectory
windows: header.stamp = the instant (sim time) of the first point, points[i].time_from_start =
the offset of point i from it, one point per control period; frame_id = 'base'.

Setpoint window (`fivebar/setpoint`): joint_names = SETPOINT_CHANNELS and each point's
`positions` holds their values at its instant: C and its derivatives 1..4 (m, m/s, ... m/s^4),
the actuated link setpoints q_1, q_2 (joint_a, joint_e) with derivatives 1..4 (rad, rad/s, ...),
and the path parameter s with derivatives 1..4.

Command window (`fivebar/joint_command`): joint_names = motor_1, motor_2 (and joint_a, joint_e:
COMMAND_JOINTS); for the control period that starts at each point's instant: positions = the
motor reference q_ref (rad), velocities = its rate (rad/s), effort = the feedforward torque tau_ff
(N m); for joint_a, joint_e the link reference q_d (rad), its rate, and the link torque W the
plan needs (N m) - what a drive with an output encoder uses (the link law). Drives accept
windows with the motors alone.

Forward form (ros2_control): per motor, std_msgs/Float64MultiArray on FORWARD_TOPICS, data =
FORWARD_INTERFACES = [position, velocity, effort] (q_ref rad, qd_ref rad/s, tau_ff N m), as
forward_command_controller/MultiInterfaceForwardCommandController takes them (one controller
per motor, interface_names in that order). No stamp: the latest command wins, from the next
period the drives step (realtime only). Remap the topics to a system's controller names.

Plan (`fivebar/plan`, std_msgs/String, transient local): a JSON document, see
fivebar_dynamics.plan_document.
"""
from __future__ import annotations

import math
import struct

import numpy as np

from . import cdr


MOTORS = ("motor_1", "motor_2")
LINKS = ("joint_a", "joint_e")
COMMAND_JOINTS = MOTORS + LINKS
JOINTS = ("motor_1", "motor_2", "joint_a", "joint_e", "joint_b", "joint_d")
FORWARD_TOPICS = ("motor_1_controller/commands", "motor_2_controller/commands")
FORWARD_INTERFACES = ("position", "velocity", "effort")
DERIV_SUFFIX = ("", "_d1", "_d2", "_d3", "_d4")
SETPOINT_ORDER = 4
SETPOINT_CHANNELS = tuple(
    [f"c_x{d}" for d in DERIV_SUFFIX] + [f"c_y{d}" for d in DERIV_SUFFIX]
    + [f"joint_a{d}" for d in DERIV_SUFFIX] + [f"joint_e{d}" for d in DERIV_SUFFIX]
    + [f"s{d}" for d in DERIV_SUFFIX])
FRAME = "base"
# std_msgs/Header from each recorder, 10 Hz of wall time: stamp = the oldest of the last stamps
# it has taken on each of PROGRESS_STREAMS (topics of different writers arrive out of step),
# frame_id = its node's name (lockstep drives do not outrun it: no state is lost)
PROGRESS_TOPIC = "fivebar/recorder_progress"
PROGRESS_STREAMS = ("joint_states", "fivebar/end_effector")
# joint_states again, every 1/sampled_rate of sim time (joint_sim_node's sampled_rate > 0):
# what an observer that need not every period reads without a reader on the per-period stream
SAMPLED_STATES_TOPIC = "fivebar/joint_states_sampled"
# observers that the drives' first period never waits for (wait_for_subscribers counts the
# others): the live view, which may start before the run's recorder and must not start the
# drives before it has subscribed
PASSIVE_OBSERVERS = ("fivebar_live_view", "fivebar_live_view_poll")
# the drives' status on /diagnostics is named '<node's full name>: DRIVES_STATUS'
DRIVES_STATUS = "harmonic drives"
# the drives' report after the plan, as the summaries keep it (`sim_after_plan`)
AFTER_PLAN_KEYS = ("sim_time", "state", "level", "message", "underruns", "faults",
                   "late_commands", "fault_time")


def status_report(st) -> dict:
    """A diagnostic_msgs/DiagnosticStatus as the summaries keep it: its key-value pairs, its
    message and its level (an int; rclpy gives the byte field as bytes)."""
    level = int.from_bytes(st.level, "little") if isinstance(st.level, bytes) else int(st.level)
    return {**{kv.key: kv.value for kv in st.values}, "message": st.message, "level": level}


def fault_after(report: dict, t_end: float | None) -> bool:
    """True when the drives' report (its key-value pairs) holds a fault latched at or after sim
    time t_end (s): the plan was done by then; the hold after it, not the motion, failed."""
    ft = report.get("fault_time")
    return t_end is not None and ft is not None and float(ft) >= t_end - 1e-9


def status_namespace(status_name: str) -> str:
    """The namespace ("" for the root) of the node a /diagnostics status names: the suite's
    statuses are '<node's full name>: what' (/diagnostics is global: robots share it)."""
    return status_name.split(":", 1)[0].rsplit("/", 1)[0]


class MessageError(ValueError):
    """A message that does not follow the interface; the text says what is wrong."""


def forward_values(data) -> tuple:
    """(q_ref, qd_ref, tau_ff) of a forward-form command's data; MessageError unless it holds
    len(FORWARD_INTERFACES) finite numbers."""
    v = tuple(float(x) for x in data)
    if len(v) != len(FORWARD_INTERFACES) or not all(math.isfinite(x) for x in v):
        raise MessageError(f"{len(v)} value(s) {list(v)[:6]}: a forward command holds "
                           f"{len(FORWARD_INTERFACES)} finite numbers "
                           f"[{', '.join(FORWARD_INTERFACES)}]")
    return v


def stamp_to_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def set_stamp_ns(stamp, ns: int):
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)


def sec_to_ns(t: float) -> int:
    return int(round(t * 1e9))


def _stamp_of(pt_time, base_ns):
    return base_ns + int(pt_time.sec) * 1_000_000_000 + int(pt_time.nanosec)


def window_stamps(msg):
    """Absolute instants (ns) of a window's points, without checks (recordings, monitors)."""
    base = stamp_to_ns(msg.header.stamp)
    return [_stamp_of(pt.time_from_start, base) for pt in msg.points]


_FIELD = {"positions": 0, "velocities": 1, "accelerations": 2, "effort": 3}


def window_points(data: bytes, names, fields, max_points, optional=()):
    """(stamps_ns, {field: array (points, joints)}) of a serialized JointTrajectory window, the
    joint values reordered to `names` (then `optional`, when the window has them all); MessageError
    if it does not decode, the names are not exactly `names` or `names` + `optional` (any order), a
    field has the wrong length, a value is not finite, or the window is empty, longer than
    max_points or not increasing in time."""
    try:
        base, _, jn, offsets, cols = cdr.decode_window(data, max_points)
    except (cdr.CdrError, struct.error) as e:
        raise MessageError(f"window does not decode as "
                           f"trajectory_msgs/JointTrajectory: {e}") from None
    required = list(names)
    names = (required + list(optional) if optional and len(jn) == len(required) + len(optional)
             else required)
    if jn == names:
        order = None
    elif sorted(jn) == sorted(names) and len(jn) == len(names):
        order = [jn.index(n) for n in names]
    else:
        extra = f", optionally with {list(optional)}" if optional else ""
        raise MessageError(f"window joint_names {jn[:4]}{'...' if len(jn) > 4 else ''} must be "
                           f"exactly {required[:4]}{'...' if len(required) > 4 else ''} "
                           f"({len(required)} names{extra})")
    if not 0 < len(offsets) <= max_points:
        raise MessageError(f"window has {len(offsets)} points, need 1..{max_points}")
    off = np.array(offsets, dtype=np.int64)
    if off[0] < 0 or np.any(np.diff(off) <= 0):
        raise MessageError("window points must have time_from_start >= 0, strictly increasing")
    m = len(names)
    out = {}
    for f in fields:
        col = cols[_FIELD[f]]
        if isinstance(col, np.ndarray):
            if col.shape[1] != m:
                raise MessageError(f"window point {f} has {col.shape[1]} values, need {m}")
            v = col
        elif any(len(c) != m for c in col):
            raise MessageError(f"window point {f} has "
                               f"{[len(c) for c in col if len(c) != m][0]} values, need {m}")
        else:
            v = np.concatenate(col).reshape(len(col), m)
        if order is not None:
            v = v[:, order]
        if not np.isfinite(v).all():
            raise MessageError(f"window point {f} has values that are not finite")
        out[f] = v
    return base + off, out


COMMAND_FIELDS = ("positions", "velocities", "effort")


def command_periods(data: bytes, period_ns: int, max_points: int):
    """(k, {field: rows}, off_grid) of a serialized fivebar/joint_command window: each point's
    period index, its values (the motors' columns, then the links' when the window has them) and
    the stamps (ns) of the points off the period grid, which are left out (window_points raises
    MessageError on a window that is not a valid command)."""
    stamps, v = window_points(data, MOTORS, COMMAND_FIELDS, max_points, optional=LINKS)
    k, off = np.divmod(stamps, period_ns)
    bad = off != 0
    if not bad.any():
        return k, v, []
    return k[~bad], {f: a[~bad] for f, a in v.items()}, stamps[bad].tolist()


_INV_FACT = [1.0 / math.factorial(j) for j in range(len(DERIV_SUFFIX))]


def setpoint_jet(values):
    """C jet (Taylor coefficient lists) from the channel values of one setpoint."""
    n = len(DERIV_SUFFIX)
    cx = [values[j] * _INV_FACT[j] for j in range(n)]
    cy = [values[n + j] * _INV_FACT[j] for j in range(n)]
    return cx, cy
