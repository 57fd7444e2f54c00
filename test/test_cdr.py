"""Our CDR encoders write what rclpy's serializer writes: the same layout, as rclpy's own
deserializer reads it back (rclpy's buffers also carry uninitialised padding and 8 trailing bytes,
so they are not compared byte for byte), and our decoders read what rclpy writes."""
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from fivebar_common import cdr


def _traj(rng, names, n, fields):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    m = JointTrajectory()
    m.header.stamp.sec, m.header.stamp.nanosec = 12, 345_000_000
    m.header.frame_id = "base"
    m.joint_names = list(names)
    arrays = {f: rng.normal(size=(n, len(names))) for f in fields}
    for i in range(n):
        pt = JointTrajectoryPoint()
        for f in fields:
            setattr(pt, f, arrays[f][i].tolist())
        pt.time_from_start.sec, pt.time_from_start.nanosec = divmod(i * 1_000_000, 1_000_000_000)
        m.points.append(pt)
    return m, arrays


@pytest.mark.parametrize("names,n,fields", [
    (("motor_1", "motor_2"), 1, ("positions", "velocities", "effort")),
    (("motor_1", "motor_2"), 200, ("positions", "velocities", "effort")),
    (tuple(f"c{i}" for i in range(25)), 10, ("positions",)),
    (("a", "bb", "ccc", "dddd"), 3, ("positions", "velocities", "accelerations", "effort")),
    (("motor_1", "motor_2", "joint_a", "joint_e"), 100, ("positions", "velocities", "effort")),
    (tuple(f"c{i}" for i in range(17)), 100, ("positions",)),
    (("a",), 7, ("positions", "effort")),
    (("a", "b", "c"), 5, ("velocities", "accelerations")),
])
def test_window_layout_is_rclpys(rng, names, n, fields):
    """Tables (points after the second copied from it) and the same values as per-point rows
    (written point by point) both as rclpy writes the message."""
    m, arrays = _traj(rng, names, n, fields)
    from trajectory_msgs.msg import JointTrajectory
    for given in (arrays, {f: list(a) for f, a in arrays.items()}):
        positions = given.get("positions", np.empty((n, 0)))
        ours = cdr.encode_window(12_345_000_000, "base", names, 1_000_000, positions,
                                 given.get("velocities"), given.get("effort"),
                                 given.get("accelerations"))
        back = deserialize_message(ours, JointTrajectory)
        assert back == m
    stamp, frame, nm, off, f = cdr.decode_window(serialize_message(m))
    assert stamp == 12_345_000_000 and frame == "base" and nm == list(names)
    assert off == [i * 1_000_000 for i in range(n)]
    for k, name in enumerate(("positions", "velocities", "accelerations", "effort")):
        if name in arrays:
            assert np.array_equal(np.array(f[k]), arrays[name])


def test_joint_state_point_clock_layout_is_rclpys():
    from geometry_msgs.msg import PointStamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    js = JointState()
    js.header.stamp.sec, js.header.stamp.nanosec = 3, 7
    js.name = ["motor_1", "motor_2", "joint_a"]
    js.position, js.velocity, js.effort = [1.0, -2.5, 3.25], [0.5, 0.25, -1e-300], [float("nan"),
                                                                                    1.0, 2.0]
    ours = cdr.encode_joint_state(3_000_000_007, js.name, js.position, js.velocity, js.effort)
    back = deserialize_message(ours, JointState)
    assert list(back.name) == js.name and list(back.velocity) == list(js.velocity)
    assert back.header == js.header and list(back.effort)[1:] == [1.0, 2.0]
    stamp, names, pos, vel, eff = cdr.decode_joint_state(serialize_message(js))
    assert stamp == 3_000_000_007 and names == js.name and pos.tolist() == list(js.position)
    pt = PointStamped()
    pt.header.stamp.sec, pt.header.frame_id = 9, "base"
    pt.point.x, pt.point.y = 0.1, -0.2
    assert deserialize_message(cdr.encode_point_stamped(9_000_000_000, "base", 0.1, -0.2),
                               PointStamped) == pt
    c = Clock()
    c.clock.sec, c.clock.nanosec = 1, 500
    assert deserialize_message(cdr.encode_clock(1_000_000_500), Clock) == c
    assert cdr.decode_clock(serialize_message(c)) == 1_000_000_500


def test_the_per_period_encoders_pack_what_the_writer_writes():
    """encode_joint_state, encode_point_stamped and encode_clock pack into a cached layout: their
    bytes are those written field by field with Writer (the digests of joint_states rest on
    them), and rclpy reads them back, for names and frames of every length mod 4 (each padding),
    arrays of unequal and zero length, signed stamps, NaN and denormals."""
    from geometry_msgs.msg import PointStamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    rng = np.random.default_rng(7)
    for names in (["motor_1", "motor_2", "joint_a", "joint_e", "joint_b", "joint_d"], ["a"],
                  ["ab", "abc", "abcd", "é"], []):
        for counts in ((len(names),) * 3, (len(names), 0, len(names)), (0, 0, 0), (3, 1, 2)):
            for stamp in (0, 3_000_000_007, -1_500_000_000, 2**31 * 10**9 - 1):
                p, v, e = (rng.normal(size=c) for c in counts)
                if counts[0]:
                    p[0] = np.nan
                w = cdr.Writer()
                w.header(stamp, "")
                w.strings(names)
                for a in (p, v, e):
                    w.doubles(a)
                ours = cdr.encode_joint_state(stamp, names, p.tolist(), v, tuple(e))
                assert ours == w.bytes(), (names, counts, stamp)
                back = deserialize_message(ours, JointState)
                assert list(back.name) == names and np.array_equal(back.velocity, v)
                assert (back.header.stamp.sec, back.header.stamp.nanosec) == divmod(stamp, 10**9)
    for frame in ("", "b", "ba", "bas", "base", "world_frame"):
        w = cdr.Writer()
        w.header(9_000_000_017, frame)
        w.raw_doubles((0.1, -0.2, 5e-324))
        ours = cdr.encode_point_stamped(9_000_000_017, frame, np.float64(0.1), -0.2, 5e-324)
        assert ours == w.bytes(), frame
        back = deserialize_message(ours, PointStamped)
        assert (back.header.frame_id, back.point.z) == (frame, 5e-324)
    for t in (0, 1_000_000_500, -7):
        w = cdr.Writer()
        w.time(t)
        assert cdr.encode_clock(t) == w.bytes()
        c = deserialize_message(cdr.encode_clock(t), Clock)
        assert (c.clock.sec, c.clock.nanosec) == divmod(t, 10**9)


def test_diagnostics_layout_is_rclpys():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    statuses = [(2, "/ns/joint_sim_node: harmonic "
                 "drives", "fault: ü", "fivebar", {"a": "1", "sim_time": "0.5"}),
                (0, "x", "", "", {})]
    back = deserialize_message(cdr.encode_diagnostics(7_000_000_001, statuses), DiagnosticArray)
    want = DiagnosticArray()
    want.header.stamp.sec, want.header.stamp.nanosec = 7, 1
    want.status = [DiagnosticStatus(level=bytes((lv,)), name=n, message=m, hardware_id=h,
                                    values=[KeyValue(key=k, value=v) for k, v in vals.items()])
                   for lv, n, m, h, vals in statuses]
    assert back == want


@pytest.mark.parametrize("data", [b"", b"\x00\x01\x00\x00", b"\x00\x01\x00\x00" + b"\xff" * 12,
                                  b"\x01\x00\x00\x00abcd"])
def test_garbage_is_a_cdr_error(data):
    with pytest.raises(cdr.CdrError):
        cdr.decode_window(data)


def test_window_points_of_unequal_layouts_decode_point_by_point(rng):
    """A window whose points do not share one layout (a point with more values, an empty field)
    decodes as rclpy wrote it, and window_points names the bad point's field."""
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from fivebar_common.ros_interface import MessageError, window_points
    m = JointTrajectory()
    m.joint_names = ["motor_1", "motor_2"]
    rows = [rng.normal(size=2).tolist() for _ in range(6)]
    for i, row in enumerate(rows):
        pt = JointTrajectoryPoint(positions=row + ([7.0] if i == 4 else []),
                                  velocities=row if i != 2 else [])
        pt.time_from_start.sec, pt.time_from_start.nanosec = i, 5
        m.points.append(pt)
    _, _, _, off, f = cdr.decode_window(serialize_message(m))
    assert off == [i * 1_000_000_000 + 5 for i in range(6)]
    assert [list(p) for p in f[0]] == [row + ([7.0] if i == 4 else [])
                                       for i, row in enumerate(rows)]
    assert [len(v) for v in f[1]] == [2, 2, 0, 2, 2, 2]
    with pytest.raises(MessageError, match="positions has 3 values, need 2"):
        window_points(serialize_message(m), ("motor_1", "motor_2"), ("positions",), 10)


@pytest.mark.parametrize("n", [2, 3, 50])
def test_window_of_one_layout_decodes_as_rclpy_wrote_it(rng, n):
    """The one-pass decoding of equal points (negative seconds included) against rclpy."""
    m, arrays = _traj(rng, ("a", "b", "c"), n, ("positions", "effort"))
    for i, pt in enumerate(m.points):
        pt.time_from_start.sec, pt.time_from_start.nanosec = i - 2, 999_999_999 - i
    data = serialize_message(m)
    _, _, _, off, f = cdr.decode_window(data)
    assert off == [(i - 2) * 1_000_000_000 + 999_999_999 - i for i in range(n)]
    assert np.array_equal(np.asarray(f[0]), arrays["positions"])
    assert np.array_equal(np.asarray(f[3]), arrays["effort"])
    assert len(f[1]) == n and all(len(v) == 0 for v in f[1])
    ours = cdr.encode_window(0, "base", ("a", "b", "c"), 1_000_000, arrays["positions"],
                             effort=arrays["effort"])
    assert np.array_equal(np.asarray(cdr.decode_window(ours)[4][3]), arrays["effort"])
    with pytest.raises(cdr.CdrError):
        cdr.decode_window(ours[:-4])


def test_marker_array_layout_is_rclpys(rng):
    """The linkage markers as the drives encode them read back by rclpy as the same message
    built field by field (every other Marker field empty or zero)."""
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import Point
    from std_msgs.msg import ColorRGBA, Header
    from visualization_msgs.msg import Marker, MarkerArray
    pts = rng.normal(size=(5, 3))
    specs = [dict(stamp_ns=3_250_000_000, frame_id="base", ns="fivebar", id=i, type=t,
                  action=Marker.ADD, pose=(0.1, -0.2, 0.3, 0.0, 0.0, 0.6, 0.8),
                  scale=(0.012, 0.5 * i, 0.25), color=(0.2, 0.4, 0.9 - 0.1 * i, 1.0),
                  points=pts[:n]) for i, (t, n) in enumerate(
                      ((Marker.LINE_STRIP, 5), (Marker.SPHERE_LIST, 3), (Marker.LINE_LIST, 0)))]
    want = MarkerArray()
    for s in specs:
        m = Marker(header=Header(stamp=Time(sec=3, nanosec=250_000_000), frame_id="base"),
                   ns="fivebar", id=s["id"], type=s["type"], action=s["action"])
        (m.pose.position.x, m.pose.position.y, m.pose.position.z, m.pose.orientation.x,
         m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w) = s["pose"]
        m.scale.x, m.scale.y, m.scale.z = s["scale"]
        m.color = ColorRGBA(r=s["color"][0], g=s["color"][1], b=s["color"][2], a=s["color"][3])
        m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in s["points"]]
        want.markers.append(m)
    # both through the same float32 colour fields: rclpy's serializer rounds them as ours does
    assert (deserialize_message(cdr.encode_marker_array(specs), MarkerArray)
            == deserialize_message(serialize_message(want), MarkerArray))


def test_window_points_with_optional_joints(rng):
    """The required joints alone, or with every optional one (any order, reordered to required
    then optional); a window with part of the optional joints is refused and told both lists."""
    from fivebar_common.ros_interface import MessageError, window_points
    req, opt = ("motor_1", "motor_2"), ("joint_a", "joint_e")
    m, arrays = _traj(rng, ("joint_e", "motor_1", "joint_a", "motor_2"), 3, ("positions",))
    _, v = window_points(serialize_message(m), req, ("positions",), 10, optional=opt)
    assert np.array_equal(v["positions"], arrays["positions"][:, [1, 3, 2, 0]])
    m, arrays = _traj(rng, ("motor_2", "motor_1"), 3, ("positions",))
    _, v = window_points(serialize_message(m), req, ("positions",), 10, optional=opt)
    assert np.array_equal(v["positions"], arrays["positions"][:, [1, 0]])
    m, _ = _traj(rng, ("motor_1", "motor_2", "joint_a"), 3, ("positions",))
    with pytest.raises(MessageError, match=r"exactly \['motor_1', 'motor_2'\] \(2 names, "
                                           r"optionally with \['joint_a', 'joint_e'\]\)"):
        window_points(serialize_message(m), req, ("positions",), 10, optional=opt)


def test_command_periods_keep_the_points_on_the_grid(rng):
    """A joint_command window at 1 ms steps from t = 12.345 s on a 2 ms period grid: the points at
    12.346, 12.348, 12.350 s are periods 6173..6175 with their values (links after motors); the
    other three come back as their stamps, left out."""
    from fivebar_common.ros_interface import command_periods
    fields = ("positions", "velocities", "effort")
    m, arrays = _traj(rng, ("joint_e", "motor_1", "joint_a", "motor_2"), 6, fields)
    k, v, off = command_periods(serialize_message(m), 2_000_000, 10)
    assert k.tolist() == [6173, 6174, 6175]
    assert off == [12_345_000_000, 12_347_000_000, 12_349_000_000]
    for f in fields:
        assert np.array_equal(v[f], arrays[f][1::2][:, [1, 3, 2, 0]])
    m, arrays = _traj(rng, ("motor_1", "motor_2"), 3, fields)
    k, v, off = command_periods(serialize_message(m), 1_000_000, 10)
    assert k.tolist() == [12345, 12346, 12347] and off == []
    assert np.array_equal(v["effort"], arrays["effort"])


def test_a_recording_is_read_as_the_generic_decoder_reads_it_in_log_time_order(tmp_path):
    """analysis.load decodes the per-period types with cdr's value decoders and reads the file in
    its own order: each stream comes out as mcap_ros2's generic decoder reads it in log-time order
    (ties in the file's order), from a file written out of that order over many chunks; a
    trajectory window with ragged points takes the slow path and decodes the same."""
    from geometry_msgs.msg import PointStamped
    from mcap.reader import make_reader
    from mcap.writer import Writer
    from mcap_ros2.decoder import DecoderFactory
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from fivebar_bringup import analysis, mcap_io
    rng = np.random.default_rng(3)
    topics = {"/joint_states": "sensor_msgs/msg/JointState",
              "/fivebar/end_effector": "geometry_msgs/msg/PointStamped",
              "/clock": "rosgraph_msgs/msg/Clock",
              "/fivebar/joint_command": "trajectory_msgs/msg/JointTrajectory"}
    log_times = rng.permutation(np.repeat(np.arange(60), 2)).tolist()      # ties in pairs
    path = tmp_path / "shuffled.mcap"
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=2048)
        w.start("ros2", "test")
        ch = {t: w.register_channel(t, "cdr", w.register_schema(
            typ, "ros2msg", mcap_io.message_definition(typ).encode()))
            for t, typ in topics.items()}
        for i, lt in enumerate(log_times):
            js = JointState(name=["motor_1", "motor_2", "joint_a", "joint_e"][: 2 + i % 3],
                            position=rng.normal(size=2 + i % 3).tolist(),
                            velocity=rng.normal(size=i % 2 * (2 + i % 3)).tolist())
            js.header.stamp.sec, js.header.stamp.nanosec = i, 7 * i
            js.header.frame_id = "b" * (i % 4)
            ee = PointStamped()
            ee.header.stamp.sec, ee.header.frame_id = -i, "base"
            ee.point.x, ee.point.y, ee.point.z = rng.normal(size=3).tolist()
            ck = Clock()
            ck.clock.sec, ck.clock.nanosec = i, 999_999_999 - i
            win = _traj(rng, ["motor_1", "motor_2"], i % 5, ("positions", "effort"))[0]
            if i % 7 == 0 and win.points:
                win.points[0].velocities = [1.0]
            for t, m in zip(topics, (js, ee, ck, win)):
                w.add_message(ch[t], log_time=lt, data=serialize_message(m), publish_time=lt)
        w.finish()
    names, data, stats, _ = analysis.load(str(path))
    generic, dec = DecoderFactory(), {}
    want = {t: [] for t in topics}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            d = dec.setdefault(channel.id, generic.decoder_for("cdr", schema))
            want[channel.topic].append(d(message.data))

    def fields(m):
        if hasattr(m, "sec"):
            return (int(m.sec), int(m.nanosec))
        if hasattr(m, "x") and hasattr(m, "z"):
            return (m.x, m.y, m.z)
        if isinstance(m, (str, int, float)):
            return m
        if isinstance(m, (list, tuple)) and not hasattr(m, "_fields"):
            return [fields(v) for v in m]
        keys = m._fields if hasattr(m, "_fields") else m.__slots__
        return {k: fields(getattr(m, k)) for k in keys if k != "_type"}

    key = {"/joint_states": "joint_states", "/fivebar/end_effector": "fivebar/end_effector",
           "/clock": "clock", "/fivebar/joint_command": "fivebar/joint_command"}
    for t in topics:
        got = data[key[t]]
        assert [fields(m) for m in got] == [fields(m) for m in want[t]], t
        assert stats[t] == sorted(log_times)
    assert [m.header.stamp.sec for m in data["joint_states"]] == np.argsort(
        log_times, kind="stable").tolist()
    assert type(data["joint_states"][0]).__name__ == "JointStateValue"
