"""`fivebar topic list|echo|hz`: ros2-topic-like inspection through the rclpy graph API."""
from __future__ import annotations

import array
import importlib
import math
import sys
import time

import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from fivebar_common.ros_node import release


def message_class(type_name: str):
    """'pkg/msg/Type' -> the Python message class."""
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def to_yaml(msg, indent=0) -> str:
    """A message as `ros2 topic echo` prints it (YAML block style)."""
    lines = []
    pad = "  " * indent
    for field in msg.get_fields_and_field_types():
        v = getattr(msg, field)
        if hasattr(v, "get_fields_and_field_types"):
            lines.append(f"{pad}{field}:")
            lines.append(to_yaml(v, indent + 1))
        elif isinstance(v, (list, tuple, array.array)) or type(v).__name__ == "ndarray":
            seq = list(v)
            if not seq:
                lines.append(f"{pad}{field}: []")
                continue
            lines.append(f"{pad}{field}:")
            for item in seq:
                if hasattr(item, "get_fields_and_field_types"):
                    sub = to_yaml(item, indent + 1).split("\n")
                    lines.append(f"{pad}- {sub[0].strip()}")
                    lines += [f"{pad}  {s.strip() and s[2 * (indent + 1):]}" for s in sub[1:]]
                else:
                    lines.append(f"{pad}- {_scalar(item)}")
        else:
            lines.append(f"{pad}{field}: {_scalar(v)}")
    return "\n".join(lines)


def _scalar(v):
    if isinstance(v, str):
        return repr(v) if (v == "" or v.strip() != v or ":" in v or v[:1] in "{[\"'") else v
    if isinstance(v, float):
        if math.isnan(v):
            return ".nan"
        if math.isinf(v):
            return ".inf" if v > 0 else "-.inf"
        return repr(v)
    if isinstance(v, bytes):
        return str(int.from_bytes(v, "little"))
    if isinstance(v, bool):
        return "true" if v else "false"
    return str(v)


def _node(wait):
    rclpy.init(args=["fivebar_topic"])
    node = rclpy.create_node(f"fivebar_topic_{int(time.time() * 1000) % 100000}")
    end = time.monotonic() + wait
    from rclpy.experimental import EventsExecutor
    ex = EventsExecutor()
    ex.add_node(node)
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    return node, ex


def _types(node):
    return dict(node.get_topic_names_and_types())


def _resolve(node, ex, topic, wait):
    """The topic's full name and type, waiting up to `wait` s more for its discovery."""
    name = topic if topic.startswith("/") else "/" + topic
    end = time.monotonic() + wait
    types = _types(node)
    while name not in types and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
        types = _types(node)
    if name not in types:
        raise SystemExit(f"fivebar topic: topic {name} is not published (known: "
                         f"{', '.join(sorted(types)) or 'none'})")
    return name, types[name][0]


def _qos_for(node, ex, name, wait=3.0):
    """Match the publishers: transient local if they all offer it (latched topics). Waits until
    the publishers' endpoints (and their QoS) are discovered."""
    end = time.monotonic() + wait
    known = (DurabilityPolicy.TRANSIENT_LOCAL, DurabilityPolicy.VOLATILE)
    infos = node.get_publishers_info_by_topic(name)
    while (not infos or any(i.qos_profile.durability not in known for i
                            in infos)) and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
        infos = node.get_publishers_info_by_topic(name)
    durable = infos and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i
                            in infos)
    reliable = infos and all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i
                             in infos)
    return QoSProfile(depth=100,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if durable
                      else DurabilityPolicy.VOLATILE,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT)


def run(args) -> int:
    node, ex = _node(args.wait)
    try:
        if args.topic_cmd == "list":
            for name, types in sorted(_types(node).items()):
                print(f"{name} [{', '.join(types)}]" if args.show_types else name)
            return 0
        name, tname = _resolve(node, ex, args.topic, max(5.0, 2 * args.wait))
        cls = message_class(tname)
        state = {"n": 0, "times": [], "reports": 0, "last_report": time.monotonic()}
        if args.topic_cmd == "echo":
            def cb(msg):
                print(to_yaml(msg))
                print("---", flush=True)
                state["n"] += 1
            limit = 1 if args.once else args.count
        else:
            def cb(msg):
                state["times"].append(time.monotonic())
                del state["times"][:-args.window]
            limit = None
        node.create_subscription(cls, name, cb, _qos_for(node, ex, name))
        while rclpy.ok():
            ex.spin_once(timeout_sec=0.05)
            if limit is not None and state["n"] >= limit:
                break
            if args.topic_cmd == "hz" and time.monotonic() - state["last_report"] >= 1.0:
                state["last_report"] = time.monotonic()
                _report_hz(state["times"])
                state["reports"] += 1
                if args.count and state["reports"] >= args.count:
                    break
        return 0
    except KeyboardInterrupt:
        return 0
    finally:
        release(ex)
        node.destroy_node()
        rclpy.try_shutdown()


def _report_hz(times):
    if len(times) < 2:
        print("no new messages")
        return
    d = [b - a for a, b in zip(times, times[1:])]
    mean = sum(d) / len(d)
    std = math.sqrt(sum((x - mean) ** 2 for x in d) / len(d))
    print(f"average rate: {1.0 / mean:.3f}\n\tmin: {min(d):.3f}s max: {max(d):.3f}s std dev: "
          f"{std:.5f}s window: {len(times)}", flush=True)
    sys.stdout.flush()
