"""A strict reader of rosbag2 (Jazzy) bag metadata, written from the rules of its source:
rosbag2_storage/yaml.hpp (BagMetadata, TopicMetadata, FileInformation), rosbag2_storage/qos.cpp
(QoS profiles) and rosbag2_storage_mcap/mcap_storage.cpp (the `rosbag2` metadata record, the
channels' offered_qos_profiles and topic_type_hash). Where rosbag2's yaml-cpp decoding would
throw, this raises Rosbag2Error; it is stricter where rosbag2 silently maps an unknown policy name
to "unknown". Test code: it checks our files against rosbag2, it is not used to read them."""
import yaml

HISTORY = {"system_default", "keep_last", "keep_all", "unknown"}
RELIABILITY = {"system_default", "reliable", "best_effort", "best_available", "unknown"}
DURABILITY = {"system_default", "transient_local", "volatile", "best_available", "unknown"}
LIVELINESS = {"system_default", "automatic", "manual_by_topic", "best_available", "unknown"}


class Rosbag2Error(ValueError):
    pass


def _get(node, key, what):
    if not isinstance(node, dict) or key not in node:
        raise Rosbag2Error(f"{what}: no key {key!r} (yaml-cpp: invalid node)")
    return node[key]


def _uint(v, what):
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise Rosbag2Error(f"{what} = {v!r} is not an unsigned integer")
    return v


def _int(v, what):
    if isinstance(v, bool) or not isinstance(v, int):
        raise Rosbag2Error(f"{what} = {v!r} is not an integer")
    return v


def _str(v, what):
    if isinstance(v, (dict, list)) or v is None:
        raise Rosbag2Error(f"{what} = {v!r} is not a scalar")
    return str(v)


def _time(node, what):
    _uint(_get(node, "sec", what), what + ".sec")
    _uint(_get(node, "nsec", what), what + ".nsec")


def qos(node, what="qos"):
    """convert<rclcpp::QoS>::decode: the format is detected per profile from `history`."""
    h = _get(node, "history", what)
    if isinstance(h, int) and not isinstance(h, bool):
        for k in ("reliability", "durability", "liveliness"):
            _int(_get(node, k, what), f"{what}.{k}")
    else:
        for k, names in (("history", HISTORY), ("reliability", RELIABILITY), ("durability",
                                                                              DURABILITY),
                         ("liveliness", LIVELINESS)):
            v = _get(node, k, what)
            if v not in names:
                raise Rosbag2Error(f"{what}.{k} = {v!r} is not one of {sorted(names)}")
    _int(_get(node, "depth", what), what + ".depth")
    for k in ("deadline", "lifespan", "liveliness_lease_duration"):
        _time(_get(node, k, what), f"{what}.{k}")
    if not isinstance(_get(node, "avoid_ros_namespace_conventions", what), bool):
        raise Rosbag2Error(f"{what}.avoid_ros_namespace_conventions is not a bool")


def qos_sequence(node, what):
    """convert<std::vector<rclcpp::QoS>>::decode: a sequence, or the conversion fails."""
    if not isinstance(node, list):
        raise Rosbag2Error(f"{what} is not a YAML sequence (version 9)")
    for i, q in enumerate(node):
        qos(q, f"{what}[{i}]")


def topic_metadata(node, version, what):
    for k in ("name", "type", "serialization_format"):
        _str(_get(node, k, what), f"{what}.{k}")
    q = _get(node, "offered_qos_profiles", what) if version >= 4 else None
    if version >= 9:
        qos_sequence(q, what + ".offered_qos_profiles")
    elif version >= 4:
        # as<std::string>(): a sequence throws
        text = _str(q, what + ".offered_qos_profiles")
        if text:
            for i, p in enumerate(yaml.safe_load(text) or []):
                qos(p, f"{what}.offered_qos_profiles[{i}]")
    if version >= 7:
        _str(_get(node, "type_description_hash", what), what + ".type_description_hash")


def bag_metadata(node):
    """convert<rosbag2_storage::BagMetadata>::decode of a parsed YAML node; returns the version."""
    what = "BagMetadata"
    version = _int(_get(node, "version", what), "version")
    _str(_get(node, "storage_identifier", what), "storage_identifier")
    _uint(_get(_get(node, "duration", what), "nanoseconds", "duration"), "duration.nanoseconds")
    _uint(_get(_get(node, "starting_time", what), "nanoseconds_since_epoch", "starting_time"),
          "starting_time.nanoseconds_since_epoch")
    _uint(_get(node, "message_count", what), "message_count")
    topics = _get(node, "topics_with_message_count", what)
    if not isinstance(topics, list):
        raise Rosbag2Error("topics_with_message_count is not a sequence")
    for i, t in enumerate(topics):
        topic_metadata(_get(t, "topic_metadata", f"topic {i}"), version,
                       f"topics_with_message_count[{i}]")
        _uint(_get(t, "message_count", f"topic {i}"), f"topic {i}.message_count")
    paths = _get(node, "relative_file_paths", what)
    if not isinstance(paths, list):
        raise Rosbag2Error("relative_file_paths is not a sequence")
    for p in paths:
        _str(p, "relative_file_paths[]")
    if version >= 3:
        _str(_get(node, "compression_format", what), "compression_format")
        _str(_get(node, "compression_mode", what), "compression_mode")
    if version >= 5:
        files = _get(node, "files", what)
        if not isinstance(files, list):
            raise Rosbag2Error("files is not a sequence")
        for i, f in enumerate(files):
            _str(_get(f, "path", f"files[{i}]"), f"files[{i}].path")
            _uint(_get(_get(f, "starting_time", f"files[{i}]"), "nanoseconds_since_epoch",
                       "starting_time"), "t")
            _uint(_get(_get(f, "duration", f"files[{i}]"), "nanoseconds", "duration"), "duration")
            _uint(_get(f, "message_count", f"files[{i}]"), f"files[{i}].message_count")
    if version >= 6:
        data = _get(node, "custom_data", what)
        if data is not None and not (isinstance(data, dict) and all(
                not isinstance(v, (dict, list)) for v in data.values())):
            raise Rosbag2Error("custom_data is not a map of strings")
    if version >= 8:
        _str(_get(node, "ros_distro", what), "ros_distro")
    return version


def mcap_file(path):
    """What rosbag2_storage_mcap reads of a file: the `rosbag2` record's serialized_metadata as
    BagMetadata, and each channel's offered_qos_profiles (version 9: a sequence). Returns the
    metadata's version."""
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        r = make_reader(f)
        records = [m for m in r.iter_metadata() if m.name == "rosbag2"]
        if not records:
            raise Rosbag2Error("no metadata record named 'rosbag2'")
        text = records[0].metadata.get("serialized_metadata")
        if text is None:
            raise Rosbag2Error("the 'rosbag2' record has no key 'serialized_metadata'")
        version = bag_metadata(yaml.safe_load(text))
        for ch in r.get_summary().channels.values():
            q = ch.metadata.get("offered_qos_profiles")
            if q is not None:
                qos_sequence(yaml.safe_load(q) or [], f"channel {ch.topic} offered_qos_profiles")
    return version


def metadata_yaml(path):
    """metadata_io: the file's `rosbag2_bagfile_information` node as BagMetadata."""
    with open(path) as f:
        doc = yaml.safe_load(f)
    return bag_metadata(_get(doc, "rosbag2_bagfile_information", "metadata.yaml"))
