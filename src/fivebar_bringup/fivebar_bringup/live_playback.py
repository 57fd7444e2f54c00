"""`fivebar mcap live`: a copy of a recording with the live view's derived series added, so that
the shipped Foxglove layout shows in playback what it shows live (the tracking error, kappa_2,
the joints and torques of /fivebar/live are no ROS topic: a recording does not hold them).

The copy holds every record of the recording unchanged (schemas, channels, messages with their
log and publish times and sequence numbers, metadata) plus one channel, /fivebar/live (or
/NS/fivebar/live), JSON with live_series.SCHEMA, sampled from the recorded joint states every
1/rate of their stamps, as the live view samples them; each sample is logged at its joint
state's log time. The recorded plan gives C_plan and the robot (the first plan from the first
sample on, a later one from its arrival); the drives' diagnostics their level and message.
The copy is for Foxglove: rosbag2 does not read the JSON channel.
"""
from __future__ import annotations

import json
import os

from fivebar_common.ros_interface import MessageError
from fivebar_dynamics.plan_document import parse_document

from .analysis import AnalysisError, _suffix, open_recording
from .live_series import LIVE_TOPIC, SCHEMA, LiveSeries, drives_of


def add_live(src, dst: str, rate: float = 50.0, namespace=None, progress=None) -> dict:
    """Write src (a file, or a bag directory's file) with /fivebar/live added into dst; returns
    {"topic", "samples", "messages", "plans_refused"} (a recorded plan that is no valid
    document is skipped and counted); progress(n) every 100000 messages. AnalysisError where
    src holds no joint states (or several robots' and no namespace)."""
    from mcap.writer import CompressionType, Writer
    from mcap_ros2.decoder import DecoderFactory

    factory = DecoderFactory()
    with open_recording(src) as (reader, summary):
        header = reader.get_header()
        if summary is None:
            raise AnalysisError(f"{src} has no summary (index): a killed recording? `fivebar "
                                f"mcap recover` rebuilds it")
        topics = {c.topic: c for c in summary.channels.values()}
        js = _suffix(topics, "joint_states", namespace)
        if js is None:
            raise AnalysisError(f"{src} holds no joint_states" + (
                f" of namespace {namespace}" if namespace else "") + ": nothing to derive from")
        prefix = js[: -len("joint_states")]
        plan = _suffix(topics, "fivebar/plan", namespace)
        diag = _suffix(topics, "diagnostics", namespace)
        own = prefix.rstrip("/")
        series = LiveSeries()
        if plan is not None:            # the first plan from the start (live: once it arrives)
            for schema, _, m in reader.iter_messages(topics=[plan], log_time_order=True):
                try:
                    series.set_plan(parse_document(factory.decoder_for("cdr", schema)(
                        m.data).data))
                    break
                except MessageError:
                    continue
        every_ns = int(round(1e9 / rate))
        samples = messages = refused = 0
        try:
            with open(dst, "wb") as g:
                w = Writer(g, compression=CompressionType.ZSTD)
                w.start(profile=header.profile, library="fivebar mcap live")
                sid = {s.id: w.register_schema(s.name, s.encoding, s.data)
                       for s in summary.schemas.values()}
                cid = {c.id: w.register_channel(c.topic, c.message_encoding,
                                                sid.get(c.schema_id, 0), dict(c.metadata))
                       for c in summary.channels.values()}
                live = w.register_channel(prefix + LIVE_TOPIC, "json", w.register_schema(
                    LIVE_TOPIC, "jsonschema", json.dumps(SCHEMA).encode()))
                decoders = {}
                for schema, ch, m in reader.iter_messages(log_time_order=True):
                    w.add_message(cid[ch.id], m.log_time, m.data, m.publish_time, m.sequence)
                    messages += 1
                    if progress is not None and messages % 100_000 == 0:
                        progress(messages)
                    if ch.topic == js:
                        s = series.from_joint_state_cdr(m.data, every_ns)
                        if s is not None:
                            w.add_message(live, m.log_time, json.dumps(s).encode(), m.log_time,
                                          samples)
                            samples += 1
                    elif ch.topic in (plan, diag):
                        if schema.id not in decoders:
                            decoders[schema.id] = factory.decoder_for("cdr", schema)
                        msg = decoders[schema.id](m.data)
                        if ch.topic == plan:
                            try:
                                series.set_plan(parse_document(msg.data))
                            except MessageError:
                                refused += 1
                        else:
                            drives = drives_of(msg.status, own)
                            if drives is not None:
                                series.drives = drives[0]
                for md in reader.iter_metadata():
                    w.add_metadata(md.name, dict(md.metadata))
                w.finish()
        except BaseException as e:
            if os.path.exists(dst):
                os.remove(dst)              # no half copy
            if isinstance(e, Exception) and not isinstance(e, (AnalysisError, OSError)):
                raise AnalysisError(f"{src} cannot be read to its end ({e}); for a killed "
                                    f"recording try `fivebar mcap recover` first") from None
            raise
    return {"topic": prefix + LIVE_TOPIC, "samples": samples, "messages": messages,
            "plans_refused": refused}
