"""The live view of `fivebar watch --foxglove [PORT]`: a Foxglove WebSocket server (foxglove-sdk)
that serves the robot's topics as they are published, and a page of our own beside it.

- Every topic of the robot (the recorder's choice: under a namespace its own topics and
  /diagnostics) is served as it is on the wire: schema ros2msg, encoding cdr, log time the sim
  time, as in our recordings, so that a live view and the playback of a recording are the same.
  The server broadcasts the sim time (capability time). The sim time is that of the drives'
  newest output taken (the stamp of their joint states, end effector or diagnostics), not
  /clock: a /clock reader would cost the run a callback per tick.
- /fivebar/live (JSON, schema live_series.SCHEMA, at `rate` Hz of sim time): the derived series
  of the joint states, kappa_2, tracking error, the linkage's joints, the torques and the drives'
  status.
- The page (share/fivebar_bringup/web/index.html) on http://HOST:PORT+1/ draws the linkage and the
  error and torque traces from /fivebar/live over the same WebSocket protocol.

An observer only: it takes the topics raw, and only those a client subscribes to; it publishes
nothing on ROS; a client that cannot keep up loses its oldest messages in its own queue
(backlog), never the drives' time. It runs on a thread of its own at the lowest priority
(ViewThread): it takes the CPU that the run leaves.
"""
from __future__ import annotations

import functools
import http.server
import json
import os
import threading

import rclpy

import foxglove
from rclpy.clock import Clock, ClockType
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.task import Future

from fivebar_common import cdr
from fivebar_common.ros_node import release
from fivebar_common.ros_interface import (PASSIVE_OBSERVERS, PROGRESS_TOPIC, SAMPLED_STATES_TOPIC,
                                          stamp_to_ns)
from fivebar_dynamics.plan_document import parse_document

from . import mcap_io
from .live_series import DEFAULT_PORT, LIVE_TOPIC, SCHEMA, LiveSeries, drives_of
from .recorder import offered, reader_qos, robot_topic
from .topic_tools import message_class

# the suite's own topics (type, latched), advertised from the start: a client sees them at once,
# and the SDK's server answers a subscription to a channel advertised while the client is
# connected with "Unknown channel ID" at times (2 of 5 runs here); others are discovered
SUITE_TOPICS = {
    "joint_states": ("sensor_msgs/msg/JointState", False),
    "fivebar/end_effector": ("geometry_msgs/msg/PointStamped", False),
    "fivebar/markers": ("visualization_msgs/msg/MarkerArray", False),
    "/diagnostics": ("diagnostic_msgs/msg/DiagnosticArray", False),
    "fivebar/plan": ("std_msgs/msg/String", True),
    "fivebar/planner_status": ("std_msgs/msg/String", True),
    "fivebar/setpoint": ("trajectory_msgs/msg/JointTrajectory", False),
    "fivebar/joint_command": ("trajectory_msgs/msg/JointTrajectory", False),
    "fivebar/feedforward": ("trajectory_msgs/msg/JointTrajectory", False),
}
# the drives' per-period streams: a reader that takes every message of them, even a bare rclpy
# one, costs lockstep about 40 % of its speed on 2 cores (bench/bench_live.py). In lockstep,
# joint_states is read from the drives' own sample of it (SAMPLED_STATES_TOPIC) where they
# publish one, and otherwise, like the end effector, its latest message is taken every POLL_S of
# wall time; in realtime each message is served
PER_PERIOD = ("joint_states", "fivebar/end_effector")
POLL_S = 0.02
# the drives' streams whose header stamps give the view its sim time (and /diagnostics, where
# it holds the drives' status: it is shared by every robot in the domain)
TIMED_BY = PER_PERIOD
# what /fivebar/live is derived from
DERIVED_FROM = ("joint_states", "fivebar/plan", "/diagnostics")
EACH, SAMPLED, POLLED = "each", "sampled", "polled"
BACKLOG = 1 << 17           # messages per client: two minutes of joint states at 1 kHz
NICE = 19                   # the view's thread (and the server's, which it starts): the lowest


def page_dir() -> str:
    return os.path.join(mcap_io.share_dir("fivebar_bringup"), "web")


class _Wants:
    """The channels the clients subscribe to, counted (foxglove's ServerListener: its callbacks
    come on the server's threads; the node reads them on its own)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.count = {}
        self.changed = False

    def on_subscribe(self, client, channel):
        with self.lock:
            self.count[channel.topic] = self.count.get(channel.topic, 0) + 1
            self.changed = True

    def on_unsubscribe(self, client, channel):
        with self.lock:
            self.count[channel.topic] = max(0, self.count.get(channel.topic, 0) - 1)
            self.changed = True

    def topics(self) -> set:
        with self.lock:
            self.changed = False
            return {t for t, n in self.count.items() if n > 0}


class _Page(http.server.SimpleHTTPRequestHandler):
    def log_message(self, fmt, *args):
        pass            # a page load is not news for the run's log


class LiveView(Node):
    """The Foxglove server's node: advertises the robot's topics (discovered every 0.25 s) and
    reads each while a client subscribes to it."""

    def __init__(self, namespace="", host="127.0.0.1", port=DEFAULT_PORT, page_port=None,
                 rate=50.0, mode=None):
        """mode: the drives' (lockstep or realtime; None: as their diagnostics say)."""
        super().__init__(PASSIVE_OBSERVERS[0], namespace=namespace)
        self.ns = self.get_namespace()
        self.now_ns = 0             # the sim time: the drives' newest output taken (TIMED_BY)
        self.timed_by = {self.resolve_topic_name(t) for t in TIMED_BY}
        self.wants = _Wants()
        self.server = foxglove.start_server(
            name=f"fivebar {self.ns}", host=host, port=port, server_listener=self.wants,
            capabilities=[foxglove.Capability.Time], supported_encodings=["cdr", "json"],
            message_backlog_size=BACKLOG)
        self.port = self.server.port
        self.live = foxglove.Channel(
            self.resolve_topic_name(LIVE_TOPIC), message_encoding="json",
            schema=foxglove.Schema(name="fivebar/live", encoding="jsonschema",
                                   data=json.dumps(SCHEMA).encode()))
        self.series = LiveSeries()
        self.every_ns = int(round(1e9 / rate))
        self.schemas = {}
        self.readers = {}           # topic served -> how to read it
        self.subs = {}              # topic -> (how: EACH, SAMPLED or POLLED; its reader)
        self.mode = mode
        self.per_period = {self.resolve_topic_name(t) for t in PER_PERIOD}
        self.js_topic = self.resolve_topic_name("joint_states")
        self.sampled_topic = self.resolve_topic_name(SAMPLED_STATES_TOPIC)
        self.sampled = False        # the drives publish their sample of joint_states
        # the readers that are polled: on a node of their own, outside the executor
        self.poller = Node(PASSIVE_OBSERVERS[1], namespace=namespace)
        self.derived_from = {self.resolve_topic_name(t) for t in DERIVED_FROM}
        self.page = self.page_url = None
        if page_port is not None:
            handler = functools.partial(_Page, directory=page_dir())
            try:
                self.page = http.server.ThreadingHTTPServer((host, page_port), handler)
            except OSError:
                self.server.stop()
                raise
            threading.Thread(target=self.page.serve_forever, daemon=True,
                             name="live page").start()
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.25, self.discover, clock=wall)
        self.create_timer(0.05, self._tick, clock=wall)
        self.create_timer(POLL_S, self._poll, clock=wall)
        for name, (tname, latched) in SUITE_TOPICS.items():
            self._serve(self.resolve_topic_name(name), tname, latched)
        self.discover()
        where = f"ws://{host}:{self.port}"
        page = ""
        if self.page is not None:
            pport = self.page.server_port
            adjacent = pport == self.port + 1
            self.page_url = f"http://{host}:{pport}/" + ("" if adjacent else f"?ws={where}")
            page = f", page {self.page_url}"
        self.get_logger().info(f"live view on {where} (Foxglove: open connection, Foxglove "
                               f"WebSocket){page}")

    def _tick(self):
        """Every 50 ms of wall time: the sim time to the clients; the readers that their
        subscriptions ask for."""
        if self.now_ns:
            self.server.broadcast_time(self.now_ns)
        if self.wants.changed:
            self._follow()

    def discover(self):
        """Serve each topic of the robot not served yet (its publishers' QoS: latched topics
        are read transient local, best-effort ones best effort)."""
        sampled = bool(self.get_publishers_info_by_topic(self.sampled_topic))
        if sampled != self.sampled:
            self.sampled = sampled
            self._follow()
        for topic, types in self.get_topic_names_and_types():
            if topic in self.readers or not types or not robot_topic(topic, self.ns):
                continue
            if topic == self.sampled_topic:
                continue        # joint_states' own channel serves it
            if topic.endswith("/" + PROGRESS_TOPIC) or topic == "/clock":
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if infos:
                self._serve(topic, types[0], *offered(infos))

    def _serve(self, topic, tname, durable, reliable=True):
        try:
            cls = message_class(tname)
            definition = self.schemas.get(tname) or mcap_io.message_definition(tname)
        except (ImportError, AttributeError, OSError, ValueError) as e:
            self.get_logger().warning(f"not serving {topic} [{tname}]: {e}", once=True)
            return
        self.schemas[tname] = definition
        ch = foxglove.Channel(topic, message_encoding="cdr", schema=foxglove.Schema(
            name=tname, encoding="ros2msg", data=definition.encode()))
        self.readers[topic] = (cls, self._server_for(topic, tname, ch),
                               reader_qos(durable, reliable))
        self._follow()

    def _follow(self):
        """Read a topic while some client subscribes to its channel (or to /fivebar/live, for
        those it derives from), and /diagnostics always (the drives' mode): no reader is kept
        that nobody watches. In lockstep the per-period streams are sampled or polled
        (PER_PERIOD)."""
        wanted = self.wants.topics() | {"/diagnostics"}
        if self.live.topic in wanted:
            wanted |= set(self.derived_from)
        for topic, (cls, cb, qos) in self.readers.items():
            how = self._how(topic)
            old = self.subs.get(topic)
            if old is not None and (topic not in wanted or old[0] != how):
                (self.poller if old[0] == POLLED else self).destroy_subscription(old[1])
                del self.subs[topic]
            if topic in wanted and topic not in self.subs:
                if how == POLLED:
                    latest = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
                    sub = self.poller.create_subscription(cls, topic, cb, latest, raw=True)
                elif how == SAMPLED:
                    every = QoSProfile(depth=qos.depth, reliability=ReliabilityPolicy.BEST_EFFORT)
                    sub = self.create_subscription(cls, self.sampled_topic, cb, every, raw=True)
                else:
                    sub = self.create_subscription(cls, topic, cb, qos, raw=True)
                self.subs[topic] = (how, sub)

    def _how(self, topic) -> str:
        """How a topic is read: EACH message; in lockstep, a per-period stream from the drives'
        SAMPLED joint states, or POLLED."""
        if topic not in self.per_period or self.mode != "lockstep":
            return EACH
        return SAMPLED if topic == self.js_topic and self.sampled else POLLED

    def _poll(self):
        """The latest message of each polled reader, if a new one came."""
        for how, sub in list(self.subs.values()):
            if how == POLLED:
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, True)
                if got is not None:
                    sub.callback(got[0])

    def _server_for(self, topic, tname, ch):
        derived = self._derived(topic, tname)
        timed = topic in self.timed_by

        def cb(data):
            if timed:
                try:
                    self.now_ns = max(self.now_ns, cdr.Reader(data).time())
                except cdr.CdrError:
                    pass            # served as it came; the series says what is wrong with it
            ch.log(data, log_time=self.now_ns)
            if derived is not None:
                try:
                    derived(data)
                except (cdr.CdrError, ValueError, KeyError, TypeError) as e:
                    self.get_logger().warning(f"{topic}: not taken for {LIVE_TOPIC}: {e}",
                                              once=True)
        return cb

    def _derived(self, topic, tname):
        """The feed of /fivebar/live that a topic gives, if any."""
        feeds = {("joint_states", "sensor_msgs/msg/JointState"): self._on_js,
                 ("fivebar/plan", "std_msgs/msg/String"): self._on_plan,
                 ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"): self._on_diag}
        return next((f for (name, t), f in feeds.items()
                     if t == tname and self.resolve_topic_name(name) == topic), None)

    def _on_js(self, data):
        """A sample of /fivebar/live every 1/rate of sim time, from the joint state due."""
        s = self.series.from_joint_state_cdr(data, self.every_ns)
        if s is not None:
            self.live.log(s, log_time=self.now_ns)

    def _on_plan(self, data):
        from rclpy.serialization import deserialize_message
        from std_msgs.msg import String
        self.series.set_plan(parse_document(deserialize_message(data, String).data))
        self.get_logger().info(f"live view: following plan {self.series.plan_id}")

    def _on_diag(self, data):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.serialization import deserialize_message
        own = "" if self.ns == "/" else self.ns.rstrip("/")
        msg = deserialize_message(data, DiagnosticArray)
        drives = drives_of(msg.status, own)
        if drives is not None:
            self.now_ns = max(self.now_ns, stamp_to_ns(msg.header.stamp))
            self.series.drives, mode = drives
            if mode in ("lockstep", "realtime") and mode != self.mode:
                self.mode = mode
                self._follow()

    def close(self):
        """Stop serving: the page, then the WebSocket server."""
        if self.page is not None:
            self.page.shutdown()
            self.page.server_close()
        self.server.stop()
        self.poller.destroy_node()


class ViewThread:
    """A LiveView on a thread of its own, in its own executor, at nice NICE: on a host the run
    keeps busy (lockstep), the view takes the CPU that the suite leaves and its wake-ups do not
    preempt the suite's processes. The foxglove server's threads and the page's, started while
    the view is built, inherit the priority. make() builds the view; its error is raised here."""

    def __init__(self, make):
        self.view = self.error = None
        self.ready, self.stop = threading.Event(), threading.Event()
        self.thread = threading.Thread(target=self._run, args=(make,), daemon=True,
                                       name="live view")
        self.thread.start()
        self.ready.wait()
        if self.error is not None:
            raise self.error

    def _run(self, make):
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), NICE)
        except OSError:
            pass                # as it is: a priority is a preference, not a condition
        try:
            self.view = make()
        except BaseException as e:  # noqa: BLE001 - raised by the constructor's thread
            self.error = e
            self.ready.set()
            return
        ex = EventsExecutor()
        ex.add_node(self.view)
        self.ready.set()
        try:
            while not self.stop.is_set() and rclpy.ok():
                ex.spin_until_future_complete(Future(), timeout_sec=0.1)
        finally:
            release(ex)

    def close(self):
        """Stop the thread, then the server and the page, then the node."""
        self.stop.set()
        self.thread.join(10)
        self.view.close()
        self.view.destroy_node()
