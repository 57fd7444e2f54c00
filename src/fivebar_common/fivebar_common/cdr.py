"""CDR (XCDR1, little endian) encoding of the few standard messages on the suite's hot paths.

rclpy converts every nested message field by field in Python; a command window of 200 points costs
milliseconds that way. These encoders write the same bytes as rclpy's serialize_message (tested)
straight from numpy arrays, for Publisher.publish(bytes) and raw subscriptions. No rclpy here.

Layout rules: a 4-byte encapsulation header (00 01 00 00), then each primitive aligned to its
size relative to the end of that header; strings are uint32 length (with the NUL) + bytes + NUL;
sequences are a uint32 count then the elements.
"""
from __future__ import annotations

import functools
import struct
from typing import NamedTuple

import numpy as np

HEADER = b"\x00\x01\x00\x00"
_TIME = struct.Struct("<iI")         # builtin_interfaces/Time: sec (signed), nanosec


class CdrError(ValueError):
    """Bytes that are not a valid encoding of the expected type."""


class Writer:
    def __init__(self):
        self.b = bytearray(HEADER)

    def _align(self, n):
        pad = (-(len(self.b) - 4)) % n
        if pad:
            self.b += b"\x00" * pad

    def u32(self, v):
        self._align(4)
        self.b += struct.pack("<I", v)

    def i32(self, v):
        self._align(4)
        self.b += struct.pack("<i", v)

    def string(self, s: str):
        data = s.encode()
        self.u32(len(data) + 1)
        self.b += data + b"\x00"

    def strings(self, names):
        self.u32(len(names))
        for n in names:
            self.string(n)

    def time(self, ns: int):
        self._align(4)
        self.b += _TIME.pack(*divmod(int(ns), 1_000_000_000))

    def doubles(self, a):
        a = np.ascontiguousarray(a, dtype="<f8")
        self.u32(a.size)
        if a.size:
            self._align(8)
            self.b += a.tobytes()

    def floats(self, a):
        """float32 values in place (a fixed-size field), each aligned to 4."""
        self._align(4)
        self.b += np.ascontiguousarray(a, dtype="<f4").tobytes()

    def raw_doubles(self, a):
        self._align(8)
        self.b += np.ascontiguousarray(a, dtype="<f8").tobytes()

    def header(self, stamp_ns: int, frame_id: str):
        self.time(stamp_ns)
        self.string(frame_id)

    def bytes(self) -> bytes:
        return bytes(self.b)


class Reader:
    def __init__(self, data):
        self.m = memoryview(data)
        if len(self.m) < 4 or bytes(self.m[:2]) != b"\x00\x01":
            raise CdrError("not little-endian CDR")
        self.o = 4

    def _align(self, n):
        self.o += (-(self.o - 4)) % n

    def _take(self, n):
        if self.o + n > len(self.m):
            raise CdrError("message ends early")
        s = self.m[self.o:self.o + n]
        self.o += n
        return s

    def u32(self):
        self._align(4)
        return struct.unpack("<I", self._take(4))[0]

    def time(self):
        sec, nsec = self.stamp()
        return sec * 1_000_000_000 + nsec

    def stamp(self):
        """builtin_interfaces/Time as (sec, nanosec)."""
        self._align(4)
        return _TIME.unpack(self._take(8))

    def string(self):
        n = self.u32()
        if n == 0:
            return ""
        s = bytes(self._take(n))
        return s[:-1].decode(errors="replace")

    def strings(self, limit=100_000):
        n = self.u32()
        if n > limit:
            raise CdrError(f"{n} strings: too many")
        return [self.string() for _ in range(n)]

    def doubles(self, limit=10_000_000):
        n = self.u32()
        if n > limit:
            raise CdrError(f"{n} doubles: too many")
        if n == 0:
            return np.empty(0)
        self._align(8)
        return np.frombuffer(self._take(8 * n), dtype="<f8")


def encode_window(stamp_ns: int, frame_id: str, names, period_ns: int, positions, velocities=None,
                  effort=None, accelerations=None) -> bytes:
    """trajectory_msgs/JointTrajectory: point i at stamp + i period, one row of each array per
    point (None: an empty field)."""
    w = Writer()
    w.header(stamp_ns, frame_id)
    w.strings(names)
    n = len(positions)
    w.u32(n)
    fields = (positions, velocities, accelerations, effort)
    for i in range(min(n, 2)):
        layout = _point(w, fields, i, period_ns)
    if n > 2 and _tables(fields, n, layout[1]):
        _copies(w, fields, n, period_ns, layout)
    else:
        for i in range(2, n):
            _point(w, fields, i, period_ns)
    return w.bytes()


_EMPTY = np.empty(0)


def _point(w, fields, i, period_ns):
    """Point i written field by field: (its start, [(offset, count) of each field's doubles
    from that start], offset of time_from_start)."""
    start, blocks = len(w.b), []
    for a in fields:
        v = _EMPTY if a is None else a[i]
        w.doubles(v)
        m = len(v)
        blocks.append((len(w.b) - start - 8 * m, m))
    w.time(i * period_ns)
    return start, blocks, len(w.b) - start - 8


def _tables(fields, n, blocks) -> bool:
    """Every field None or an (n, count) table of the written point's counts."""
    return all(a is None or (isinstance(a, np.ndarray) and a.shape == (n, m))
               for a, (_, m) in zip(fields, blocks))


def _copies(w, fields, n, period_ns, layout):
    """Points 2 to n - 1 as copies of point 1 (the last written, its layout) with their values
    and times put in. A point ends 8-aligned after its last non-empty sequence, then come only
    empty ones (4 bytes each) and the time: with the same counts, every point ends at the same
    offset modulo 8, so from point 1 on each starts there and has point 1's padding."""
    start, blocks, t_off = layout
    buf = np.tile(np.frombuffer(bytes(w.b[start:]), np.uint8), (n - 2, 1))
    for a, (off, m) in zip(fields, blocks):
        if m:
            buf[:, off:off + 8 * m] = np.ascontiguousarray(a[2:], "<f8").view(np.uint8)
    sec, nsec = np.divmod(np.arange(2, n, dtype=np.int64) * period_ns, 1_000_000_000)
    t = np.empty((n - 2, 2), "<u4")
    t[:, 0] = sec.astype("<i4").view("<u4")
    t[:, 1] = nsec
    buf[:, t_off:t_off + 8] = t.view(np.uint8)
    w.b += buf.tobytes()


def decode_window(data, limit_points=1_000_000):
    """(stamp_ns, frame_id, names, offsets_ns, [positions, velocities, accelerations, effort]) of a
    JointTrajectory. Each field is an array (points, values) when every point has the first one's
    layout (the streamed windows: decoded in one pass), else a list of per-point arrays."""
    r = Reader(data)
    stamp = r.time()
    frame = r.string()
    names = r.strings()
    n = r.u32()
    if n > limit_points:
        raise CdrError(f"{n} points: too many")
    fields = [[], [], [], []]
    offsets = []
    for i in range(n):
        for f in fields:
            f.append(r.doubles())
        offsets.append(r.time())
        if i == 0 and n >= 3:
            # the first point's padding depends on where it starts; the others share one layout
            at = r.o
            rest = _regular_points(r, n - 1)
            if rest is not None and all(len(f[0]) == a.shape[1] for f, a in zip(fields, rest[1])):
                return (stamp, frame, names, offsets + rest[0],
                        [np.vstack((f[0][None, :], a)) for f, a in zip(fields, rest[1])])
            r.o = at
    return stamp, frame, names, offsets, fields


def _regular_points(r, n):
    """(offsets_ns, fields) of n points that all share the first point's layout, read as one
    array of fixed-size records; None (the reader where it was) when they do not."""
    o0 = r.o
    counts, starts = [], []
    try:
        for _ in range(4):
            lpos = r.o + (-(r.o - 4)) % 4
            c = r.u32()
            r.o = lpos
            r.doubles()
            counts.append(c)
            starts.append((lpos - o0, r.o - 8 * c - o0))
        tpos = r.o + (-(r.o - 4)) % 4 - o0
        r.time()
    except CdrError:
        r.o = o0
        return None
    size = r.o - o0
    r.o = o0
    if size % 8 or o0 + n * size > len(r.m):
        return None
    rec = np.frombuffer(r.m, dtype=np.uint8, count=n * size, offset=o0).reshape(n, size)
    for lpos, _ in starts:
        if not (rec[:, lpos:lpos + 4] == rec[0, lpos:lpos + 4]).all():
            return None
    fields = []
    for c, (_, dpos) in zip(counts, starts):
        block = np.ascontiguousarray(rec[:, dpos:dpos + 8 * c])
        fields.append(block.view("<f8").reshape(n, c))
    t = np.ascontiguousarray(rec[:, tpos:tpos + 8]).view("<u4").reshape(n, 2).astype(np.int64)
    sec = np.where(t[:, 0] >= 1 << 31, t[:, 0] - (1 << 32), t[:, 0])
    r.o = o0 + n * size
    return (sec * 1_000_000_000 + t[:, 1]).tolist(), fields


def _put_time(b: bytearray, offset: int, ns: int):
    _TIME.pack_into(b, offset, *divmod(int(ns), 1_000_000_000))


@functools.lru_cache(maxsize=64)
def _joint_state_layout(names: tuple, counts: tuple):
    """A JointState with these names and array lengths, its stamp and values zero, as Writer
    lays it out; and where each array's values go (the drives publish one every period: packing
    into this costs a fifth of writing it afresh)."""
    w = Writer()
    w.header(0, "")
    w.strings(names)
    places = []
    for c in counts:
        w.u32(c)
        if c:
            w._align(8)
        places.append((len(w.b), struct.Struct(f"<{c}d")))
        w.b += bytes(8 * c)
    return bytes(w.b), tuple(places)


def encode_joint_state(stamp_ns: int, names, position, velocity, effort) -> bytes:
    arrays = (position, velocity, effort)
    template, places = _joint_state_layout(tuple(names), tuple(len(a) for a in arrays))
    b = bytearray(template)
    _put_time(b, 4, stamp_ns)
    for (offset, values), a in zip(places, arrays):
        values.pack_into(b, offset, *a)
    return bytes(b)


def decode_joint_state(data):
    """(stamp_ns, names, position, velocity, effort)."""
    r = Reader(data)
    stamp = r.time()
    r.string()
    names = r.strings()
    return stamp, names, r.doubles(), r.doubles(), r.doubles()


_XYZ = struct.Struct("<3d")


@functools.lru_cache(maxsize=64)
def _point_stamped_layout(frame_id: str):
    """A PointStamped in frame_id, stamp and point zero, and where its point goes."""
    w = Writer()
    w.header(0, frame_id)
    w._align(8)
    return bytes(w.b) + bytes(24), len(w.b)


def encode_point_stamped(stamp_ns: int, frame_id: str, x: float, y: float,
                         z: float = 0.0) -> bytes:
    template, offset = _point_stamped_layout(frame_id)
    b = bytearray(template)
    _put_time(b, 4, stamp_ns)
    _XYZ.pack_into(b, offset, x, y, z)
    return bytes(b)


def encode_clock(t_ns: int) -> bytes:
    w = Writer()
    w.time(t_ns)
    return w.bytes()


def decode_clock(data) -> int:
    return Reader(data).time()


def encode_diagnostics(stamp_ns: int, statuses) -> bytes:
    """diagnostic_msgs/DiagnosticArray of (level, name, message, hardware_id, {key: value})
    statuses. (rclpy's conversion of message objects keeps about one object per distinct string
    it publishes: a slow leak for diagnostics whose values change every time.)"""
    w = Writer()
    w.header(stamp_ns, "")
    w.u32(len(statuses))
    for level, name, message, hardware_id, values in statuses:
        w.b += bytes(level[:1]) if isinstance(level, (bytes, bytearray)) else bytes((int(level),))
        w.string(name)
        w.string(message)
        w.string(hardware_id)
        w.u32(len(values))
        for k, v in values.items():
            w.string(k)
            w.string(v)
    return w.bytes()


def _marker(w, m):
    """visualization_msgs/Marker (Jazzy) from a dict: header stamp_ns and frame_id, ns, id, type,
    action, pose (7 doubles: position, orientation x y z w), scale (3), color (4 floats), points
    (n x 3); every other field empty or zero."""
    w.header(m["stamp_ns"], m["frame_id"])
    w.string(m["ns"])
    w.i32(m["id"])
    w.i32(m["type"])
    w.i32(m["action"])
    w.raw_doubles(m["pose"])
    w.raw_doubles(m["scale"])
    w.floats(m["color"])
    w.time(0)                           # lifetime: 0 = forever
    w.b += b"\x00"                      # frame_locked
    pts = np.ascontiguousarray(m["points"], dtype="<f8").reshape(-1, 3)
    w.u32(len(pts))
    if len(pts):
        w._align(8)
        w.b += pts.tobytes()
    w.u32(0)                            # colors
    w.string("")                        # texture_resource
    w.header(0, "")                     # texture: sensor_msgs/CompressedImage header,
    w.string("")                        # format,
    w.u32(0)                            # data
    w.u32(0)                            # uv_coordinates
    w.string("")                        # text
    w.string("")                        # mesh_resource
    w.string("")                        # mesh_file: filename,
    w.u32(0)                            # data
    w.b += b"\x00"                      # mesh_use_embedded_materials


def encode_marker_array(markers) -> bytes:
    """visualization_msgs/MarkerArray of marker dicts (see _marker)."""
    w = Writer()
    w.u32(len(markers))
    for m in markers:
        _marker(w, m)
    return w.bytes()


# Decoded values of the per-period messages, with the fields of the ROS types that the analysis
# reads (a recording's generic decoder takes about 100 us per message in Python; these, a tenth)

class Stamp(NamedTuple):
    sec: int
    nanosec: int


class Header(NamedTuple):
    stamp: Stamp
    frame_id: str


class Point(NamedTuple):
    x: float
    y: float
    z: float


class PointStampedValue(NamedTuple):
    header: Header
    point: Point


class JointStateValue(NamedTuple):
    header: Header
    name: list
    position: list
    velocity: list
    effort: list


class ClockValue(NamedTuple):
    clock: Stamp


class TrajectoryPointValue(NamedTuple):
    positions: list
    velocities: list
    accelerations: list
    effort: list
    time_from_start: Stamp


class JointTrajectoryValue(NamedTuple):
    header: Header
    joint_names: list
    points: list


def _header(r: Reader) -> Header:
    return Header(Stamp(*r.stamp()), r.string())


def _point_stamped_value(data) -> PointStampedValue:
    r = Reader(data)
    h = _header(r)
    r._align(8)
    return PointStampedValue(h, Point(*_XYZ.unpack(r._take(24))))


def _joint_state_value(data) -> JointStateValue:
    r = Reader(data)
    return JointStateValue(_header(r), r.strings(), r.doubles().tolist(), r.doubles().tolist(),
                           r.doubles().tolist())


def _clock_value(data) -> ClockValue:
    return ClockValue(Stamp(*Reader(data).stamp()))


def _joint_trajectory_value(data) -> JointTrajectoryValue:
    stamp, frame, names, offsets, fields = decode_window(data)
    rows = [f.tolist() if isinstance(f, np.ndarray) else [a.tolist() for a in f] for f in fields]
    points = [TrajectoryPointValue(p, v, a, e, Stamp(*divmod(off, 1_000_000_000)))
              for p, v, a, e, off in zip(*rows, offsets)]
    return JointTrajectoryValue(Header(Stamp(*divmod(stamp, 1_000_000_000)), frame), names,
                                points)


# by the schema name of a recording's channel; CdrError where the bytes are not the type's
# little-endian CDR (the caller then takes its generic decoder)
VALUE_DECODERS = {"sensor_msgs/msg/JointState": _joint_state_value,
                  "geometry_msgs/msg/PointStamped": _point_stamped_value,
                  "rosgraph_msgs/msg/Clock": _clock_value,
                  "trajectory_msgs/msg/JointTrajectory": _joint_trajectory_value}
