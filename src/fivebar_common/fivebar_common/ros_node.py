"""Shared plumbing of the fivebar nodes (rclpy): QoS, parameters, rejections, the spin loop."""
from __future__ import annotations

import faulthandler
import gc
import math
import signal
import sys
import time

import rclpy

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.executors import ExternalShutdownException
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .errors import ParameterError
from .settings import Setting, check_sources, effective, parameter_sources

QOS_STREAM = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
QOS_LATCHED = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
# readers of the latched topics: deep enough that latched samples of several writers arriving at
# once (a second source) cannot overwrite one another before they are taken
QOS_LATCHED_READER = QoSProfile(depth=20, history=HistoryPolicy.KEEP_LAST,
                                reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)
QOS_CLOCK = QOS_STREAM
# commands a person or a node sends now and then (fivebar/goal): the ROS default, reliable and
# volatile, which `ros2 topic pub` matches
QOS_GOAL = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
# the drives' per-period states: a reader (a recorder) may lag a fast lockstep loop by 20000
# states (20 s of sim time at 1 kHz) before the oldest unread ones are overwritten
QOS_STATES = QoSProfile(depth=20000, history=HistoryPolicy.KEEP_LAST,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
# observers that must see every sample (recorder, run monitor): a deep reader history, so that a
# reader lagging by seconds of a fast lockstep run loses nothing
QOS_OBSERVE = QoSProfile(depth=20000, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)


def with_sim_time_default(argv):
    """argv with use_sim_time:=true put before the user's ROS arguments: the suite runs on the
    drives' /clock unless a later -p or --params-file says otherwise (later settings win)."""
    return [argv[0], "--ros-args", "-p", "use_sim_time:=true", "--", *argv[1:]]


_TYPES = {"float": ParameterType.PARAMETER_DOUBLE, "int": ParameterType.PARAMETER_INTEGER,
          "bool": ParameterType.PARAMETER_BOOL, "str": ParameterType.PARAMETER_STRING,
          "floats": ParameterType.PARAMETER_DOUBLE_ARRAY}
_TYPE_NAMES = {ParameterType.PARAMETER_DOUBLE: "a double (write 1.0, not 1)",
               ParameterType.PARAMETER_INTEGER: "an integer",
               ParameterType.PARAMETER_BOOL: "true or false",
               ParameterType.PARAMETER_STRING: "a string",
               ParameterType.PARAMETER_DOUBLE_ARRAY: "a list of doubles"}
Spec = Setting
_TYPE_OF = {"float": Parameter.Type.DOUBLE, "int": Parameter.Type.INTEGER,
            "bool": Parameter.Type.BOOL, "str": Parameter.Type.STRING,
            "floats": Parameter.Type.DOUBLE_ARRAY}


def descriptor(s: Setting) -> ParameterDescriptor:
    """The ROS parameter descriptor of a setting: type, description with unit, range, read-only
    unless it may change at run time."""
    unit = f" [{s.unit}]" if s.unit else ""
    d = ParameterDescriptor(name=s.name, type=_TYPES[s.kind], description=s.description + unit,
                            read_only=not s.dynamic)
    extra = []
    if s.kind in ("float", "floats") and s.lo is not None and s.hi is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(s.lo),
                                                     to_value=float(s.hi), step=0.0)]
    elif s.kind == "int" and s.lo is not None and s.hi is not None:
        d.integer_range = [IntegerRange(from_value=int(s.lo), to_value=int(s.hi), step=1)]
    if s.choices is not None or s.lo is not None or s.hi is not None:
        extra.append(f"valid: {s.valid_text()}")
    if s.optional:
        extra.append("optional (unset: not used)")
    d.additional_constraints = "; ".join(extra)
    return d


# the ROS arguments the process was started with (main_for): the parameter sources that
# Params applies in argument order
_ARGV: list = []


def _ros_value(s: Setting, v):
    return list(v) if s.kind == "floats" and v is not None else v


class Params:
    """A node's parameters: each declared with its own descriptor (description, range,
    read_only), validated at start-up (ParameterError) and, for the dynamic ones, at every set
    (refused with the reason; accepted values are passed to apply(name, value))."""

    def __init__(self, node, apply=None, argv=None):
        self.node = node
        self.specs: dict[str, Setting] = {}
        self.apply = apply
        self.values = {}
        self._armed = False
        self._sources = parameter_sources(_ARGV if argv is None else argv)
        self._given = effective(self._sources, node.get_fully_qualified_name())

    def declare(self, name, default, kind, description, **kw):
        return self.declare_setting(Setting(name, kind, default, description, **kw))

    def declare_all(self, table) -> dict:
        """Declare every setting of a table: {name: value}."""
        return {s.name: self.declare_setting(s) for s in table}

    def declare_setting(self, spec: Setting):
        """Declare one setting with its descriptor; its value is the last of the process's
        parameter sources that gives one (checked, naming the source), else the default."""
        name, kind, default = spec.name, spec.kind, spec.default
        self.specs[name] = spec
        from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
        given = self._given.get(name)
        try:
            if given is not None:
                v = spec.check(given[0], given[1])
                init = _ros_value(spec, v) if v is not None else _TYPE_OF[kind]
                value = self.node.declare_parameter(name, init, descriptor(spec),
                                                    ignore_override=True).value
            else:
                init = _ros_value(spec, default) if default is not None else _TYPE_OF[kind]
                value = self.node.declare_parameter(name, init, descriptor(spec)).value
        except InvalidParameterTypeException as e:
            got = getattr(e, "parameter", None)
            raise ParameterError(f"parameter '{name}' has the wrong type{_given(got)}: must be "
                                 f"{_TYPE_NAMES[_TYPES[kind]]} ({spec.valid_text()})") from None
        except InvalidParameterValueException:
            raise ParameterError(f"parameter '{name}' is invalid: must be "
                                 f"{spec.valid_text()}") from None
        v = spec.check(value)
        self.values[name] = v
        return v

    def arm(self):
        """Check the parameter sources against every declared setting (a key of a section that
        names this node and is none of its settings is an error), then validate run-time sets."""
        check_sources(self._sources, self.node.get_fully_qualified_name(), self.specs)
        if not self._armed:
            self._armed = True
            self.node.add_on_set_parameters_callback(self._on_set)

    def _on_set(self, params):
        from rcl_interfaces.msg import SetParametersResult
        accepted = []
        for prm in params:
            if prm.name == "use_sim_time":
                if prm.value != self.node.get_parameter("use_sim_time").value:
                    return SetParametersResult(successful=False,
                                               reason="use_sim_time cannot change at "
                                               "run time (set it at start-up)")
                continue
            spec = self.specs.get(prm.name)
            if spec is None:
                continue
            if not spec.dynamic:
                return SetParametersResult(successful=False,
                                           reason=f"parameter '{prm.name}' is read-only "
                                           "(it cannot change at run time)")
            try:
                accepted.append((prm.name, spec.check(prm.value)))
            except ParameterError as e:
                return SetParametersResult(successful=False, reason=str(e))
        for name, v in accepted:
            self.values[name] = v
            if self.apply is not None:
                self.apply(name, v)
        return SetParametersResult(successful=True)


def _given(p):
    try:
        return f" ({p.value!r})" if p is not None else ""
    except Exception:  # noqa: BLE001 - only for the message
        return ""


class Rejects:
    """Counts rejected messages per reason and warns at most once a second per reason."""

    def __init__(self, node):
        self.node = node
        self.counts = {}
        self.logged = {}

    def __call__(self, reason: str, detail: str = "", n: int = 1):
        """n messages rejected for reason (detail: the last one's)."""
        self.counts[reason] = self.counts.get(reason, 0) + n
        now = time.monotonic()
        if now - self.logged.get(reason, -math.inf) >= 1.0:
            self.logged[reason] = now
            self.node.get_logger().warning(f"rejected a message ({reason}): {detail} "
                                           f"[{self.counts[reason]} so far]")

    @property
    def total(self):
        return sum(self.counts.values())


class Sources:
    """The publishers a node sees on the topics it consumes (graph API). More than expected means
    a second source: another run in the same domain, or a foreign node."""

    REFRESH_S = 1.0

    def __init__(self, node):
        self.node = node
        self.topics = {}
        self._counts = None
        self._at = 0.0

    def watch(self, topic: str, expected: int = 1):
        self.topics[topic] = (self.node.resolve_topic_name(topic), expected)
        self._counts = None

    def counts(self) -> dict:
        """Publishers per watched topic: graph queries, at most once per REFRESH_S of wall time
        (a periodic caller in a servo loop must not pay them every time)."""
        now = time.monotonic()
        if self._counts is None or now - self._at >= self.REFRESH_S:
            self._counts = {t: self.node.count_publishers(fq)
                            for t, (fq, _) in self.topics.items()}
            self._at = now
        return self._counts

    def report(self, vals: dict) -> str:
        """Adds publishers_<topic> to vals; returns the warning ('' when all is as expected)."""
        bad = []
        for t, n in self.counts().items():
            vals["publishers_" + t.strip("/").replace("/", "_")] = str(n)
            if n > self.topics[t][1]:
                bad.append(f"{n} publishers on {self.topics[t][0]} (expected {self.topics[t][1]})")
        return "; ".join(bad) + (": a second source (another run in this domain?)" if bad else "")


def guarded(node, rejects, fn):
    """Wrap a callback so that an unexpected error in it is logged and counted, never raised."""
    def cb(msg):
        try:
            fn(msg)
        except Exception as e:  # a running node never crashes on a bad message
            rejects("error", f"{type(e).__name__}: {e}")
    return cb


SWEEP_S = 0.5          # s of wall time between direct takes from every reader (see Sweep)
SWEEP_MAX = 20000      # messages per reader and sweep: a writer's whole history


class Sweep:
    """Every SWEEP_S of wall time, take what waits in each of a node's readers without an
    executor event and hand it to the subscription's callback. The events executor was seen
    never to be told of new data again on a reader (after its process was stopped and continued
    while the writers kept publishing): without the sweep such a reader takes nothing more, for
    good; with it, it lags by at most SWEEP_S. `count` is the number of messages it took."""

    def __init__(self, node):
        from rclpy.clock import Clock, ClockType

        self.node = node
        self.count = 0
        self._at = time.monotonic()
        node._fivebar_sweep = self
        node.create_timer(SWEEP_S, self, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def poll(self):
        """The sweep from the spinning loop itself, once SWEEP_S has passed since the last one:
        a stopped and continued process was seen with its executor dispatching no event for
        tens of seconds, the sweep's own timer included."""
        if time.monotonic() - self._at >= SWEEP_S:
            self()

    def __call__(self):
        self._at = time.monotonic()
        from rclpy.subscription import Subscription

        for sub in list(self.node.subscriptions):
            for _ in range(SWEEP_MAX):
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, sub.raw)
                if got is None:
                    break
                self.count += 1
                if sub._callback_type is Subscription.CallbackType.MessageOnly:
                    sub.callback(got[0])
                else:
                    sub.callback(*got)


def sweep_of(node) -> Sweep:
    """The node's Sweep (made on first use)."""
    return getattr(node, "_fivebar_sweep", None) or Sweep(node)


_STOP = []
_WAKE = []
# a node still alive this long after SIGINT/SIGTERM prints every thread's traceback to stderr
# ("Timeout (0:00:06)!"), so that a shutdown that hangs until fivebar run's SIGKILL (at 10 s) says
# where it hangs
STOP_GRACE_S = 6.0


def _on_signal(signum, frame):
    if not _STOP:
        faulthandler.dump_traceback_later(STOP_GRACE_S)
    _STOP.append(signum)
    for f in _WAKE:
        if not f.done():
            f.set_result(signum)


# how long release() waits for a spin in another thread to return
RELEASE_WAIT_S = 1.0


def release(ex) -> None:
    """Shut the EventsExecutor down: its nodes' entities leave it now, before the nodes go.

    remove_node() alone defers that to the executor's next spin, and until then it holds every
    subscription, timer and service of the node as in use: destroy_node() cannot destroy them,
    and their rcl objects go only when the executor's destructor runs, whenever that is.
    """
    ex.shutdown(timeout_sec=RELEASE_WAIT_S)


def spin(nodes, should_stop=None):
    """Spin an EventsExecutor with a finite timeout until SIGINT/SIGTERM, shutdown or
    should_stop().

    Between spins, each node's Sweep and its poll() (the recorder's periodic duties) run from
    this loop itself. A node with a loop of its own (run(executor, keep_going), the simulated
    drives) drives the executor instead; keep_going() is false once a signal, a shutdown or
    should_stop() says so. The signals only set a flag (no exception inside a callback). Once
    stopped, a node with a drain(executor) method (the recorder) is given the executor to take
    what is still in flight.
    """
    from rclpy.experimental import EventsExecutor
    from rclpy.task import Future

    ex = EventsExecutor()
    for n in nodes:
        sweep_of(n)
        ex.add_node(n)
    stop = Future()
    _WAKE.append(stop)

    def keep_going():
        return rclpy.ok() and not _STOP and not (should_stop and should_stop())
    loops = [n for n in nodes if hasattr(n, "run")]
    try:
        if loops:
            loops[0].run(ex, keep_going)
        else:
            polls = ([sweep_of(n).poll for n in nodes]
                     + [n.poll for n in nodes if hasattr(n, "poll")])
            while keep_going():
                ex.spin_until_future_complete(stop, timeout_sec=0.05)
                for poll in polls:
                    poll()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for n in nodes:
            if hasattr(n, "drain") and rclpy.ok():
                try:
                    n.drain(ex)
                except (KeyboardInterrupt, ExternalShutdownException):
                    pass
        _WAKE.remove(stop)
        release(ex)


def main_for(factories, args=None, should_stop=None) -> int:
    """Console-script body: build the nodes (exit 2 on a bad parameter), spin, shut down."""
    from rclpy.signals import SignalHandlerOptions

    argv = with_sim_time_default(sys.argv if args is None else args)
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    # rcl's RCLError: an argument or parameter file it cannot parse
    except RuntimeError as e:
        print(f"bad ROS arguments, exiting: {str(e).splitlines()[0]}", file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _on_signal)
    nodes = []
    code = 0
    try:
        _ARGV[:] = argv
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
            try:
                close()
            except Exception as e:  # noqa: BLE001 - shutting down: report, never a traceback
                n.get_logger().warning(f"on close: {type(e).__name__}: {e}")
        n.destroy_node()
    rclpy.try_shutdown()
    return code
