"""Shared plumbing of the fivebar nodes (rclpy): QoS, parameters, rejections, the spin loop."""
from __future__ import annotations

import gc
import math
import signal
import sys

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .params import ParameterError, RobotParams

QOS_STREAM = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                        reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
QOS_LATCHED = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
QOS_CLOCK = QOS_STREAM

ANY = ParameterDescriptor(dynamic_typing=True)


def default_sim_time(node):
    """use_sim_time defaults to true for the suite's nodes unless given on the command line."""
    if "use_sim_time" not in getattr(node, "_parameter_overrides", {}):
        node.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])


def own_clock_feed(node):
    """Take the node's sim-time clock off /clock: returns feed(stamp) that sets it, or None when the
    node does not use sim time. For nodes whose clock the messages driving them already carry
    (the sim knows its time, the dynamics gets it with each setpoint): one fewer /clock reader."""
    ts = getattr(node, "_time_source", None)
    if ts is None or getattr(ts, "_clock_sub", None) is None:
        return None
    node.destroy_subscription(ts._clock_sub)
    ts._clock_sub = None
    from rosgraph_msgs.msg import Clock
    msg = Clock()

    def feed(stamp):
        msg.clock = stamp
        ts.clock_callback(msg)
    return feed


def declare(node, name, default):
    return node.declare_parameter(name, default, ANY).value


def declare_robot(node) -> RobotParams:
    """robot.* parameters (defaults: the paper's values); ParameterError names a bad one."""
    vals = {}
    for k, v in RobotParams().to_dict().items():
        vals[k] = declare(node, f"robot.{k}", v)
    try:
        return RobotParams.from_dict(vals)
    except ParameterError as e:
        raise ParameterError(str(e).replace("parameter '", "parameter 'robot.", 1)) from None


def number(name, value, lo=None, hi=None, allow_zero=True, integer=False):
    """A numeric parameter checked against its range; ParameterError otherwise."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok and integer:
        ok = float(value).is_integer()
    if ok and lo is not None:
        ok = value > lo or (allow_zero and value == lo)
    if ok and hi is not None:
        ok = value <= hi
    if not ok:
        rng = (f"{'an integer' if integer else 'a number'}"
               + (f" {'>=' if allow_zero else '>'} {lo}" if lo is not None else "")
               + (f" and <= {hi}" if hi is not None else ""))
        raise ParameterError(f"parameter '{name}' = {value!r} is invalid: must be {rng}")
    return int(value) if integer else float(value)


def choice(name, value, options):
    if value not in options:
        raise ParameterError(f"parameter '{name}' = {value!r} is invalid: must be one of {options}")
    return value


def pair(name, value):
    v = list(value) if isinstance(value, (list, tuple)) else None
    if v is None or len(v) != 2 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v):
        raise ParameterError(f"parameter '{name}' = {value!r} is invalid: must be two finite numbers")
    return (float(v[0]), float(v[1]))


class Rejects:
    """Counts rejected messages per reason and warns at most once a second per reason."""

    def __init__(self, node):
        self.node = node
        self.counts = {}

    def __call__(self, reason: str, detail: str = ""):
        self.counts[reason] = self.counts.get(reason, 0) + 1
        self.node.get_logger().warning(
            f"rejected a message ({reason}): {detail} [{self.counts[reason]} so far]",
            throttle_duration_sec=1.0)

    @property
    def total(self):
        return sum(self.counts.values())


def guarded(node, rejects, fn):
    """Wrap a callback so that an unexpected error in it is logged and counted, never raised."""
    def cb(msg):
        try:
            fn(msg)
        except Exception as e:  # a running node never crashes on a bad message
            rejects("error", f"{type(e).__name__}: {e}")
    return cb


_STOP = []
_WAKE = []


def _on_signal(signum, frame):
    _STOP.append(signum)
    for f in _WAKE:
        if not f.done():
            f.set_result(signum)


def spin(nodes, should_stop=None):
    """Spin an EventsExecutor with a finite timeout until SIGINT/SIGTERM, shutdown or should_stop().

    The signals only set a flag (no exception inside a callback); the loop notices it within
    one timeout.
    """
    from rclpy.experimental import EventsExecutor
    from rclpy.task import Future

    ex = EventsExecutor()
    for n in nodes:
        ex.add_node(n)
    stop = Future()
    _WAKE.append(stop)
    try:
        while rclpy.ok() and not _STOP and not (should_stop and should_stop()):
            ex.spin_until_future_complete(stop, timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        _WAKE.remove(stop)
        for n in nodes:
            ex.remove_node(n)


def main_for(factories, args=None, should_stop=None) -> int:
    """Console-script body: build the nodes (exit 2 on a bad parameter), spin, shut down."""
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=sys.argv if args is None else args, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _on_signal)
    nodes = []
    code = 0
    try:
        for make in factories:
            nodes.append(make())
    except ParameterError as e:
        from rclpy.logging import get_logger
        get_logger("fivebar").error(f"bad parameter, exiting: {e}")
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    if code == 0 and nodes:
        gc.collect()
        gc.freeze()   # start-up objects (plans, tables) leave the collector's scans: fewer pauses
        spin(nodes, should_stop)
    for n in nodes:
        close = getattr(n, "close", None)
        if close:
            close()
        n.destroy_node()
    rclpy.try_shutdown()
    return code
