"""fivebar recorder: the suite's topics to MCAP, as rosbag2 (Jazzy) writes them.

    python -m fivebar_bringup.recorder --output run.mcap [--topics T ...] [--regex R]
        [--bag-dir DIR] [--compression zstd|lz4|none] [--flush-interval 0.5] [--ros-args ...]

Topics are discovered as they appear (every 0.25 s) and taken raw (the CDR as published); log
time is the recorder's clock (sim time under use_sim_time). The open chunk is written out every
flush interval, so a killed recorder loses at most that much (`fivebar mcap recover` rebuilds the
index of such a file). SIGINT or SIGTERM finish the file cleanly, after taking the messages still
queued in its readers. A write error (disk full, bad path) ends the recorder with a message and
exit status 1, never a truncated "success".
"""
from __future__ import annotations

import argparse
import os
import re
import sys
import time

import yaml
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from fivebar_common import cdr
from fivebar_common.ros_interface import PROGRESS_STREAMS, PROGRESS_TOPIC, SAMPLED_STATES_TOPIC
from fivebar_common.ros_node import QOS_OBSERVE, main_for, sweep_of

from . import mcap_io
from .topic_tools import message_class


class RecorderError(RuntimeError):
    pass


def parse_args(argv):
    ap = argparse.ArgumentParser(prog="fivebar recorder", description=__doc__.split("\n")[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--output", help="a bare .mcap file")
    g.add_argument("--bag-dir", help="a rosbag2 directory: DIR/DIR_0.mcap and DIR/metadata.yaml")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing output")
    ap.add_argument("--topics", nargs="+", help="record only these topics")
    ap.add_argument("--regex", help="record only topics matching this regular expression")
    ap.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")
    ap.add_argument("--flush-interval", type=float, default=0.5,
                    help="s of wall time (default 0.5)")
    ap.add_argument("--chunk-size", type=int, default=1 << 20, help="bytes (default 1 MiB)")
    ap.add_argument("--last", metavar="TOPIC",
                    help="subscribe to this topic only once every topic of --first is recorded (a "
                    "lockstep sim waiting for its subscribers then misses nothing)")
    ap.add_argument("--first", nargs="+", default=[], metavar="TOPIC")
    return ap.parse_args(argv)


def check_output(opts):
    """RecorderError unless the output may be written: an existing file or a bag directory that
    is not empty is only replaced with --overwrite (as rosbag2 refuses an existing bag)."""
    target = opts.bag_dir or opts.output
    if opts.bag_dir and os.path.exists(target) and not os.path.isdir(target):
        raise RecorderError(f"--bag-dir {target} exists and is not a directory")
    if opts.output and os.path.isdir(target):
        raise RecorderError(f"--output {target} is a directory "
                            f"(for a bag directory use --bag-dir)")
    exists = os.path.isfile(target) if opts.output else (os.path.isdir(target)
                                                         and bool(os.listdir(target)))
    if exists and not opts.overwrite:
        raise RecorderError(f"{target} already exists: not overwritten "
                            f"(give --overwrite to replace it)")
    parent = os.path.dirname(os.path.abspath(target))
    if opts.output and not os.access(parent, os.W_OK):
        raise RecorderError(f"cannot write {target}: {parent} is not a writable directory")
    if opts.output and not os.path.exists(target):
        try:            # a real probe: /proc or a read-only mount pass os.access as root
            os.close(os.open(target, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
            os.unlink(target)
        except OSError as e:
            raise RecorderError(f"cannot write {target}: {e.strerror}") from None


def robot_topic(topic: str, ns: str) -> bool:
    """A topic of the robot under namespace ns ("/": the root): under a namespace, only its own
    topics and /diagnostics; never /parameter_events or /rosout."""
    if ns != "/" and not topic.startswith(ns.rstrip("/") + "/") and topic != "/diagnostics":
        return False
    return topic not in ("/parameter_events", "/rosout")


def offered(infos) -> tuple:
    """(durable, reliable): whether every publisher (rclpy's TopicEndpointInfo) offers transient
    local durability, and reliability."""
    return (all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos),
            all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos))


def reader_qos(durable: bool, reliable: bool) -> QoSProfile:
    """An observer's reader that matches such publishers and keeps QOS_OBSERVE's depth."""
    return QoSProfile(depth=QOS_OBSERVE.depth,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if durable
                      else DurabilityPolicy.VOLATILE,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT)


class Recorder(Node):
    def __init__(self, opts, **kw):
        super().__init__("fivebar_recorder", **kw)
        from mcap.writer import CompressionType, Writer

        self.opts = opts
        check_output(opts)
        if opts.bag_dir:
            try:
                os.makedirs(opts.bag_dir, exist_ok=True)
            except OSError as e:
                raise RecorderError(f"cannot create the bag directory "
                                    f"{opts.bag_dir}: {e.strerror}") from None
            base = os.path.basename(os.path.normpath(opts.bag_dir))
            self.rel = f"{base}_0.mcap"
            self.path = os.path.join(opts.bag_dir, self.rel)
        else:
            self.path = opts.output
            self.rel = os.path.basename(self.path)
        try:
            self.f = open(self.path, "wb")
        except OSError as e:
            raise RecorderError(f"cannot open {self.path} for writing: {e.strerror}") from None
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}
        self.w = Writer(self.f, chunk_size=opts.chunk_size, compression=comp[opts.compression])
        self.regex = re.compile(opts.regex) if opts.regex else None
        self.wanted = set(self.resolve_topic_name(t) for t in opts.topics) if opts.topics else None
        self.channels = {}
        self.schemas = {}
        self.counts = {}
        self.first_ns = None
        self.last_ns = 0
        self.failed = None
        self.wall0 = time.monotonic()
        self.cpu0 = time.process_time()
        self._guard(lambda: self.w.start(profile="ros2", library="fivebar recorder"))
        from std_msgs.msg import Header
        self._progress = self.create_publisher(Header, PROGRESS_TOPIC, 10)
        self._progress_msg = Header(frame_id=self.get_fully_qualified_name())
        self._last = {}
        # (period s, duty, next due): run by poll() from the spinning loop, not by executor
        # timers (see Sweep.poll: a continued process's executor may dispatch nothing for long)
        now = time.monotonic()
        self._duties = [[0.25, self.discover, now], [opts.flush_interval, self.flush, now],
                        [0.1, self.report_progress, now]]
        self._sweep = sweep_of(self)
        self.discover()
        self.get_logger().info(f"recording to {self.path} ({opts.compression}, flush every "
                               f"{opts.flush_interval:g} s)")

    def poll(self):
        """The periodic duties that are due: discovery, flush, progress."""
        now = time.monotonic()
        for duty in self._duties:
            if now >= duty[2]:
                duty[2] = now + duty[0]
                duty[1]()

    def _guard(self, fn):
        if self.failed:
            return
        try:
            fn()
        except OSError as e:
            self._fail(e)

    def _fail(self, e: OSError):
        self.failed = f"writing {self.path} failed: {e.strerror or e}"
        self.get_logger().error(self.failed)
        raise SystemExit(1)

    def selected(self, topic):
        if self.wanted is not None and topic not in self.wanted:
            return False
        if self.regex is not None and not self.regex.search(topic):
            return False
        if topic.endswith(("/" + PROGRESS_TOPIC, "/" + SAMPLED_STATES_TOPIC)):
            return self.wanted is not None      # flow control; joint_states again
        if self.wanted is not None:
            return True
        return robot_topic(topic, self.get_namespace())

    def report_progress(self):
        """The oldest of the last stamps taken on the recorded PROGRESS_STREAMS, for the drives'
        flow control in lockstep and the run's wait at the plan's end."""
        if self._last:
            ns = min(cdr.Reader(data).time() for data in self._last.values())
            self._progress_msg.stamp.sec, self._progress_msg.stamp.nanosec = divmod(ns, 10 ** 9)
            self._progress.publish(self._progress_msg)

    def discover(self):
        last = self.opts.last and self.resolve_topic_name(self.opts.last)
        first = {self.resolve_topic_name(t) for t in self.opts.first}
        for topic, types in sorted(self.get_topic_names_and_types(), key=lambda tt: tt[0] == last):
            if topic in self.channels or not self.selected(topic) or not types:
                continue
            if topic == last and not first <= set(self.channels):
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            tname = types[0]
            try:
                cls = message_class(tname)
                if tname not in self.schemas:
                    definition = mcap_io.message_definition(tname)
                    self.schemas[tname] = self.w.register_schema(tname, "ros2msg",
                                                                 definition.encode())
            except (ImportError, AttributeError, OSError, ValueError) as e:
                self.get_logger().warning(f"not recording {topic} [{tname}]: {e}", once=True)
                continue
            profiles = mcap_io.qos_profiles([i.qos_profile for i in infos])
            th = mcap_io.type_hash(infos)
            cid = self.w.register_channel(topic, "cdr", self.schemas[tname],
                                          {"offered_qos_profiles": yaml.safe_dump(profiles,
                                                                                  sort_keys=False),
                                           "topic_type_hash": th})
            self.channels[topic] = (cid, tname, profiles, th)
            qos = reader_qos(*offered(infos))
            cb = self._writer_for(topic, cid)
            self.create_subscription(cls, topic, cb, qos, raw=True)

    def _writer_for(self, topic, cid):
        # the clock's time point read directly: Clock.now() builds a Time object per message,
        # 2 of the 3.3 us it takes here
        clock = self.get_clock().handle
        counts = self.counts
        counts[topic] = 0
        add = self.w.add_message
        stream = any(topic.endswith("/" + s) for s in PROGRESS_STREAMS)

        def cb(data):
            if self.failed:
                return
            if stream:
                self._last[topic] = data
            with clock:
                t = clock.get_now().nanoseconds
            if self.first_ns is None:
                self.first_ns = t
            self.last_ns = t
            counts[topic] += 1
            try:
                add(cid, t, data, t, counts[topic])
            except OSError as e:
                self._fail(e)
        return cb

    def flush(self):
        self._guard(self.w.flush)

    def drain(self, ex, quiet_s=0.3, max_s=3.0):
        """On stop: take the messages still queued in the readers (a recorder that lags a fast
        run by some thousand messages would lose them), until none came for quiet_s, at most
        max_s."""
        end = time.monotonic() + max_s
        seen, since = sum(self.counts.values()), time.monotonic()
        while time.monotonic() < end and not self.failed:
            ex.spin_once(timeout_sec=0.05)
            n = sum(self.counts.values())
            if n != seen:
                seen, since = n, time.monotonic()
            elif time.monotonic() - since >= quiet_s:
                break

    def close(self):
        if self.failed:
            self.f.close()
            return
        start = self.first_ns or 0
        topics = {t: (tn, q, h) for t, (_, tn, q, h) in self.channels.items()}
        meta = mcap_io.bag_metadata(self.rel, start, self.last_ns, topics, self.counts,
                                    self.opts.compression)
        try:
            text = yaml.safe_dump(meta, sort_keys=False)
            self.w.add_metadata("rosbag2", {"serialized_metadata": text})
            self.w.finish()
            self.f.close()
            if self.opts.bag_dir:
                with open(os.path.join(self.opts.bag_dir, "metadata.yaml"), "w") as f:
                    yaml.safe_dump({"rosbag2_bagfile_information": meta}, f, sort_keys=False)
        except OSError as e:
            self.failed = f"writing {self.path} failed: {e.strerror or e}"
            self.get_logger().error(self.failed)
            return
        total = sum(self.counts.values())
        wall = time.monotonic() - self.wall0
        cpu = time.process_time() - self.cpu0
        self.get_logger().info(f"wrote {total} messages on {len(self.channels)} topics to "
                               f"{self.path}; recorder CPU {cpu:.3f} s over {wall:.3f} s "
                               f"({100 * cpu / wall:.1f}% of one core)"
                               + (f"; {self._sweep.count} taken by the sweep"
                                  if self._sweep.count else ""))


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        ours, ros = argv[:i], argv[i:]
    else:
        ours, ros = argv, []
    opts = parse_args(ours)
    holder = []

    def make():
        try:
            r = Recorder(opts)
        except RecorderError as e:
            print(f"fivebar recorder: error: {e}", file=sys.stderr)
            raise SystemExit(2)
        holder.append(r)
        return r

    try:
        code = main_for([make], ["fivebar_recorder", *ros])
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else 1
    if holder and holder[0].failed:
        print(f"fivebar recorder: error: {holder[0].failed}", file=sys.stderr)
        code = 1
    sys.exit(code)


if __name__ == "__main__":
    main()
