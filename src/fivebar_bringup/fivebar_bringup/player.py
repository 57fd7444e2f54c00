"""Playback of an MCAP recording with its recorded timing, like `ros2 bag play`.

Messages are republished raw (the recorded CDR) on their topics with the offered QoS durability
and reliability of the recording, paced by their log times divided by the rate. With
publish_clock, /clock follows the recording's time (at most clock_rate Hz, and before every
message) unless /clock itself was recorded.
"""
from __future__ import annotations

import time

import yaml
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from fivebar_common.ros_interface import set_stamp_ns

from .topic_tools import message_class


def _qos(meta: dict) -> QoSProfile:
    durable = reliable = True
    try:
        profiles = yaml.safe_load(meta.get("offered_qos_profiles", "")) or []
        durable = all(q.get("durability") in ("transient_local",
                                              1) for q in profiles) if profiles else False
        reliable = all(q.get("reliability", 1) in ("reliable",
                                                   1) for q in profiles) if profiles else True
    except (yaml.YAMLError, AttributeError, TypeError, ValueError):
        durable = False
    # a reader may lag 20 s of a 1 kHz stream without a loss
    return QoSProfile(depth=20000,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if durable
                      else DurabilityPolicy.VOLATILE,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT)


class Player(Node):
    def __init__(self, path, rate=1.0, topics=None, publish_clock=False, clock_rate=100.0,
                 loop=False):
        super().__init__("fivebar_player")
        from mcap.reader import make_reader

        self.path, self.rate, self.loop = path, rate, loop
        self._f = open(path, "rb")
        self.reader = make_reader(self._f)
        summary = self.reader.get_summary()
        if summary is None:
            raise ValueError(f"{path} has no summary: run `fivebar mcap recover` on it first")
        self.pubs = {}
        wanted = set("/" + t.lstrip("/") for t in topics) if topics else None
        for cid, ch in summary.channels.items():
            if wanted is not None and ch.topic not in wanted:
                continue
            schema = summary.schemas.get(ch.schema_id)
            cls = message_class(schema.name)
            self.pubs[cid] = self.create_publisher(cls, ch.topic, _qos(ch.metadata))
        self.has_clock = any(ch.topic == "/clock" for cid,
                             ch in summary.channels.items() if cid in self.pubs)
        self.clock_pub = self.create_publisher(Clock, "/clock", QoSProfile(depth=100)) \
            if publish_clock and not self.has_clock else None
        self.clock_period_ns = int(1e9 / clock_rate)
        self.sent = 0

    def wait_for_subscribers(self, timeout=3.0, spin=None, settle=0.5):
        """Wait up to timeout s for a reader on every topic, then settle s more: a reader matches
        the writer a little after the writer matches it, and drops what comes before."""
        end = time.monotonic() + timeout
        matched = None
        while time.monotonic() < end:
            if matched is None and all(p.get_subscription_count() > 0 for p in self.pubs.values()):
                matched = time.monotonic()
            if matched is not None and time.monotonic() - matched >= settle:
                return True
            if spin:
                spin(0.05)
            else:
                time.sleep(0.05)
        return matched is not None

    def play(self, should_stop=lambda: False, spin=None):
        """Publish everything once (or forever with loop); returns the number of messages sent."""
        clock = Clock()
        while True:
            t0_wall = None
            t0_log = None
            last_clock = None
            for schema, channel, message in self.reader.iter_messages(log_time_order=True):
                if message.channel_id not in self.pubs:
                    continue
                if t0_wall is None:
                    t0_wall, t0_log = time.monotonic(), message.log_time
                due = t0_wall + (message.log_time - t0_log) * 1e-9 / self.rate
                while True:
                    now = time.monotonic()
                    if now >= due or should_stop():
                        break
                    if spin:
                        spin(min(0.01, due - now))
                    else:
                        time.sleep(min(0.01, due - now))
                if should_stop():
                    return self.sent
                if self.clock_pub and (last_clock is None or message.log_time - last_clock
                                       >= self.clock_period_ns or message.log_time < last_clock):
                    set_stamp_ns(clock.clock, message.log_time)
                    self.clock_pub.publish(clock)
                    last_clock = message.log_time
                self.pubs[message.channel_id].publish(message.data)
                self.sent += 1
            if not self.loop:
                return self.sent

    def close(self):
        self._f.close()
