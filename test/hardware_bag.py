"""Bags as a bench records them: our recording rewritten by another rosbag2 writer (rosbags),
with only some topics, wall-clock stamps and optionally channels removed from joint_states."""
import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

WALL_OFFSET_NS = 1_765_900_000_123_456_789      # a wall-clock instant (2025-12-16), ns


def rewrite(src, dst, topics=("/joint_states",), offset_ns=WALL_OFFSET_NS, drop=(),
            drop_effort=False):
    """Write `dst` (a rosbag2 bag directory, MCAP storage, by rosbags) with the messages of
    `topics` from `src`, every header stamp and log time moved by offset_ns; joint states lose
    the joints named in `drop`, and their effort array with drop_effort. Returns the count."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    factory, n = DecoderFactory(), 0
    with open(src, "rb") as f, Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            if channel.topic not in topics:
                continue
            typ = schema.name
            if channel.topic not in conns:
                conns[channel.topic] = w.add_connection(channel.topic, typ, typestore=ts)
            m = factory.decoder_for("cdr", schema)(message.data)
            cls = ts.types[typ]
            if typ == "sensor_msgs/msg/JointState":
                keep = [i for i, name in enumerate(m.name) if name not in drop]
                ns = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec + offset_ns
                stamp = ts.types["builtin_interfaces/msg/Time"](
                    sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
                header = ts.types["std_msgs/msg/Header"](stamp=stamp, frame_id=m.header.frame_id)
                out = cls(header=header, name=[m.name[i] for i in keep],
                          position=np.array([m.position[i] for i in keep], dtype=float),
                          velocity=np.array([m.velocity[i] for i in keep], dtype=float),
                          effort=(np.zeros(0) if drop_effort else
                                  np.array([m.effort[i] for i in keep], dtype=float)))
            elif typ == "std_msgs/msg/String":
                out = cls(data=m.data)
            else:
                raise ValueError(f"no rewrite for {typ}")
            w.write(conns[channel.topic], message.log_time + offset_ns,
                    ts.serialize_cdr(out, typ))
            n += 1
    return n


def write_joint_states(dst, t, q_a, q_d, tau, offset_ns=WALL_OFFSET_NS, effort=True,
                       rates=None):
    """A bag (rosbags, MCAP) of joint_states alone from arrays: motor and link positions and
    the motor efforts (none with effort=False), stamped t + offset (wall clock); rates: (N, 4)
    motor and link rates (default: none)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    typ = "sensor_msgs/msg/JointState"
    cls, Time, Header = (ts.types[typ], ts.types["builtin_interfaces/msg/Time"],
                         ts.types["std_msgs/msg/Header"])
    names = ["motor_1", "motor_2", "joint_a", "joint_e"]
    with Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/joint_states", typ, typestore=ts)
        for k in range(len(t)):
            ns = int(round(t[k] * 1e9)) + offset_ns
            m = cls(header=Header(stamp=Time(sec=ns // 1_000_000_000,
                                             nanosec=ns % 1_000_000_000), frame_id=""),
                    name=names, position=np.array([*q_a[k], *q_d[k]], dtype=float),
                    velocity=np.zeros(0) if rates is None else np.asarray(rates[k], float),
                    effort=(np.array([*tau[k], 0.0, 0.0]) if effort else np.zeros(0)))
            w.write(conn, ns, ts.serialize_cdr(m, typ))
