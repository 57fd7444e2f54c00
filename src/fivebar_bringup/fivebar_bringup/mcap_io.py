"""MCAP files as rosbag2 (Jazzy) writes them, without rosbag2: schemas, channels, metadata.

Schemas: encoding 'ros2msg', data = the root .msg text followed, for every dependency (depth
first, dependencies of a definition in sorted order, each once), by a line of 80 '=', a line
'MSG: pkg/Type' and that definition's .msg text: the .msg files installed under
share/<pkg>/msg/. Channels: message encoding 'cdr', metadata offered_qos_profiles (YAML).
Channels also carry topic_type_hash (RIHS01). A metadata record 'rosbag2' holds the bag
metadata (version 9, YAML) in its key serialized_metadata, as rosbag2's MCAP storage does.
"""
from __future__ import annotations

import os
import re
import struct
import sys

import yaml

PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
              "int32", "uint32", "int64", "uint64", "string", "wstring"}
FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
SEPARATOR = "=" * 80


def share_dir(package: str) -> str:
    from ament_index_python.packages import get_package_share_directory
    if sys.prefix not in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(
            [p for p in (sys.prefix, os.environ.get("AMENT_PREFIX_PATH")) if p])
    return get_package_share_directory(package)


def _split(type_name: str):
    parts = type_name.split("/")
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    if len(parts) == 3:
        return parts
    raise ValueError(f"type name {type_name!r} is not pkg/Type or pkg/msg/Type")


def msg_text(type_name: str) -> str:
    pkg, ns, name = _split(type_name)
    with open(os.path.join(share_dir(pkg), ns, name + ".msg")) as f:
        return f.read()


def dependencies(text: str, package: str):
    deps = set()
    for m in FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in PRIMITIVES:
            continue
        deps.add(t if "/" in t else f"{package}/{t}")
    return sorted(deps)


def message_definition(type_name: str) -> str:
    """The complete ros2msg definition of a type, in rosbag2's layout."""
    seen = set()

    def build(name, depth=50):
        if depth == 0:
            raise ValueError(f"definition of {type_name} nests too deep")
        text = msg_text(name)
        out = text
        for dep in dependencies(text, _split(name)[0]):
            if dep not in seen:
                seen.add(dep)
                out += f"\n{SEPARATOR}\nMSG: {dep}\n" + build(dep, depth - 1)
        return out

    return build(type_name)


# rmw's names of the policies (rmw_qos_*_policy_to_str), indexed by the enum values
HISTORY = ("system_default", "keep_last", "keep_all", "unknown")
RELIABILITY = ("system_default", "reliable", "best_effort", "unknown", "best_available")
DURABILITY = ("system_default", "transient_local", "volatile", "unknown", "best_available")
LIVELINESS = ("system_default", "automatic", "manual_by_node", "manual_by_topic", "unknown",
              "best_available")
INFINITE = {"sec": 9223372036, "nsec": 854775807}       # RMW_DURATION_INFINITE


def _duration(d) -> dict:
    ns = getattr(d, "nanoseconds", 0)
    if ns >= 2 ** 63 - 1 or ns < 0:
        return dict(INFINITE)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _name(names, value) -> str:
    v = int(value)
    return names[v] if 0 <= v < len(names) else "unknown"


def qos_profiles(profiles) -> list:
    """Offered QoS profiles in rosbag2's version-9 form: policy names, durations {sec, nsec}."""
    return [{"history": _name(HISTORY, q.history), "depth": int(q.depth),
             "reliability": _name(RELIABILITY, q.reliability), "durability": _name(DURABILITY,
                                                                                   q.durability),
             "deadline": _duration(q.deadline), "lifespan": _duration(q.lifespan),
             "liveliness": _name(LIVELINESS, q.liveliness),
             "liveliness_lease_duration": _duration(q.liveliness_lease_duration),
             "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions)} for q
            in profiles]


def qos_yaml(profiles) -> str:
    """A channel's offered_qos_profiles metadata: the version-9 profiles as a YAML sequence."""
    return yaml.safe_dump(qos_profiles(profiles), sort_keys=False)


def type_hash(infos) -> str:
    """The RIHS01 type hash the publishers offer ('' when unknown or when they disagree)."""
    hashes = set()
    for i in infos:
        th = getattr(i, "topic_type_hash", None)
        if th is not None and getattr(th, "version", 0) == 1:
            hashes.add("RIHS01_" + bytes(th.value).hex())
    return hashes.pop() if len(hashes) == 1 else ""


def bag_metadata(relative_path, start_ns, end_ns, topics, counts, compression=""):
    """rosbag2 BagMetadata (version 9) as rosbag2_storage's YAML encoder writes it:
    topics = {name: (type, qos profiles (qos_profiles()), type hash)}. The MCAP `rosbag2` record
    holds it as it is; metadata.yaml holds it under `rosbag2_bagfile_information`."""
    dur = max(0, end_ns - start_ns)
    total = sum(counts.values())
    return {
        "version": 9, "storage_identifier": "mcap",
        "duration": {"nanoseconds": dur}, "starting_time": {"nanoseconds_since_epoch": start_ns},
        "message_count": total,
        "topics_with_message_count": [
            {"topic_metadata": {"name": n, "type": t, "serialization_format": "cdr",
                                "offered_qos_profiles": q, "type_description_hash": h},
             "message_count": counts.get(n, 0)} for n, (t, q, h) in topics.items()],
        "compression_format": "", "compression_mode": "",
        "relative_file_paths": [relative_path],
        "files": [{"path": relative_path, "starting_time": {"nanoseconds_since_epoch": start_ns},
                   "duration": {"nanoseconds": dur}, "message_count": total}],
        "custom_data": {"recorder": "fivebar", "compression": compression},
        "ros_distro": "jazzy"}


def resolve_mcap(path) -> str:
    """A bare .mcap file as given, or the (first) .mcap file of a rosbag2 bag directory."""
    if os.path.isdir(path):
        meta = os.path.join(path, "metadata.yaml")
        if os.path.isfile(meta):
            with open(meta) as f:
                info = (yaml.safe_load(f) or {}).get("rosbag2_bagfile_information", {})
            files = info.get("relative_file_paths") or []
            if files:
                return os.path.join(path, files[0])
        found = sorted(n for n in os.listdir(path) if n.endswith(".mcap"))
        if found:
            return os.path.join(path, found[0])
    return str(path)


# Recovery of truncated files: walk the records, keep what is whole.

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = (0x01, 0x02, 0x03, 0x04, 0x05,
                                                                     0x06)
OP_METADATA = 0x0C


def _records(buf: bytes, pos: int):
    """(opcode, body) of each whole record from pos; stops at the first torn one."""
    n = len(buf)
    while pos + 9 <= n:
        op = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        end = pos + 9 + length
        if end > n:
            return
        yield op, buf[pos + 9:end]
        pos = end
        if op == OP_FOOTER:
            return


def _str(b, o):
    (ln,) = struct.unpack_from("<I", b, o)
    return b[o + 4:o + 4 + ln].decode(), o + 4 + ln


def _bytes(b, o, wide=False):
    if wide:
        (ln,) = struct.unpack_from("<Q", b, o)
        return b[o + 8:o + 8 + ln], o + 8 + ln
    (ln,) = struct.unpack_from("<I", b, o)
    return b[o + 4:o + 4 + ln], o + 4 + ln


def _map(b, o):
    (ln,) = struct.unpack_from("<I", b, o)
    end = o + 4 + ln
    o += 4
    out = {}
    while o < end:
        k, o = _str(b, o)
        v, o = _str(b, o)
        out[k] = v
    return out, end


def _chunk_records(body: bytes):
    o = 8 + 8 + 8 + 4
    compression, o = _str(body, o)
    data, o = _bytes(body, o, wide=True)
    if compression == "zstd":
        import zstandard
        size = struct.unpack_from("<Q", body, 16)[0]
        data = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    elif compression == "lz4":
        import lz4.frame
        data = lz4.frame.decompress(data)
    elif compression:
        raise ValueError(f"unknown chunk compression {compression!r}")
    return list(_records(data, 0))


def recover(src: str, dst: str, compression: str = "zstd"):
    """Rebuild a valid, indexed MCAP from a (possibly truncated) one; returns message counts."""
    from mcap.writer import CompressionType, Writer

    with open(src, "rb") as f:
        buf = f.read()
    if not buf.startswith(MAGIC):
        raise ValueError(f"{src} is not an MCAP file (no magic)")
    schemas, channels, messages, metadata = {}, {}, [], []
    profile = "ros2"
    torn_chunks = 0

    def take(op, body):
        nonlocal profile
        if op == OP_HEADER:
            profile, _ = _str(body, 0)
        elif op == OP_SCHEMA:
            (sid,) = struct.unpack_from("<H", body, 0)
            name, o = _str(body, 2)
            enc, o = _str(body, o)
            data, o = _bytes(body, o)
            schemas[sid] = (name, enc, bytes(data))
        elif op == OP_CHANNEL:
            cid, sid = struct.unpack_from("<HH", body, 0)
            topic, o = _str(body, 4)
            enc, o = _str(body, o)
            meta, o = _map(body, o)
            channels[cid] = (sid, topic, enc, meta)
        elif op == OP_MESSAGE:
            cid, seq, log_t, pub_t = struct.unpack_from("<HIQQ", body, 0)
            messages.append((cid, seq, log_t, pub_t, bytes(body[22:])))
        elif op == OP_METADATA:
            name, o = _str(body, 0)
            meta, o = _map(body, o)
            metadata.append((name, meta))

    for op, body in _records(buf, len(MAGIC)):
        if op == OP_CHUNK:
            try:
                for op2, body2 in _chunk_records(body):
                    take(op2, body2)
            except Exception:  # noqa: BLE001 - a damaged chunk is dropped, the rest is kept
                torn_chunks += 1
        else:
            take(op, body)
    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE}[compression]
    with open(dst, "wb") as f:
        w = Writer(f, compression=comp)
        w.start(profile=profile, library="fivebar mcap recover")
        sid_map = {sid: w.register_schema(n, e, d) for sid, (n, e, d) in schemas.items()}
        cid_map = {}
        for cid, (sid, topic, enc, meta) in channels.items():
            cid_map[cid] = w.register_channel(topic, enc, sid_map.get(sid, 0), meta)
        counts = {}
        for cid, seq, log_t, pub_t, data in sorted(messages, key=lambda m: m[2]):
            if cid in cid_map:
                w.add_message(cid_map[cid], log_t, data, pub_t, seq)
                counts[channels[cid][1]] = counts.get(channels[cid][1], 0) + 1
        for name, meta in metadata:
            w.add_metadata(name, meta)
        w.finish()
    return counts, torn_chunks
