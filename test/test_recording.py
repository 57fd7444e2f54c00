"""Recordings: rosbag2-compatible MCAP read by two independent readers, kill -9 and recover,
playback into a live subscriber, analysis against the offline simulation, bad files."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

import rosbag2_rules
from rosutil import BIN, Proc, domain_id, env, wait_for

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]


@pytest.fixture(scope="module")
def recording(case_d_recording):
    return case_d_recording


def _share(pkg):
    from fivebar_bringup.mcap_io import share_dir
    return share_dir(pkg)


def test_two_independent_readers_decode_everything(recording):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    f, run = recording
    with open(f, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert reader.get_header().profile == "ros2"
        n_mcap = {}
        for schema, channel, message, ros in reader.iter_decoded_messages():
            n_mcap[channel.topic] = n_mcap.get(channel.topic, 0) + 1
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert "rosbag2" in meta and "serialized_metadata" in meta["rosbag2"]
    for ch in summary.channels.values():
        assert ch.message_encoding == "cdr" and "offered_qos_profiles" in ch.metadata
        assert summary.schemas[ch.schema_id].encoding == "ros2msg"
        pkg, _, name = summary.schemas[ch.schema_id].name.split("/")
        with open(os.path.join(_share(pkg), "msg", name + ".json")) as fh:
            # rosidl's own hash of the type
            installed = json.load(fh)["type_hashes"][0]["hash_string"]
        assert ch.metadata["topic_type_hash"] == installed
    with AnyReader([Path(f)]) as r:                      # types from the embedded schemas only
        n_rb = {}
        for conn, t, raw in r.messages():
            r.deserialize(raw, conn.msgtype)
            n_rb[conn.topic] = n_rb.get(conn.topic, 0) + 1
    assert n_rb == n_mcap
    # what the suite published over the plan: one state per tick 0..T, a command for every period
    # (in windows: trajectory points at header.stamp + time_from_start)
    from fivebar_common.ros_interface import window_stamps
    with open(f, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        stamps = {}
        for schema, channel, message, ros in reader.iter_decoded_messages(
                topics=["/joint_states", "/fivebar/end_effector", "/fivebar/joint_command"]):
            if channel.topic == "/fivebar/joint_command":
                stamps.setdefault(channel.topic, set()).update(window_stamps(ros))
                continue
            st = ros.header.stamp.sec * 10 ** 9 + ros.header.stamp.nanosec
            stamps.setdefault(channel.topic, set()).add(st)
    end = 2 * 10 ** 9
    assert len([s for s in stamps["/joint_states"] if s
                <= end]) == run["joint_states_count"] == 2001
    assert len([s for s in stamps["/fivebar/end_effector"] if s <= end]) == 2001
    assert len([s for s in stamps["/fivebar/joint_command"] if s < end]) == 2000
    assert n_mcap["/fivebar/plan"] == 1


def test_schemas_are_in_rosbag2_format(recording):
    from mcap.reader import make_reader
    f, _ = recording
    with open(f, "rb") as fh:
        s = make_reader(fh).get_summary()
    by_name = {sc.name: sc.data.decode() for sc in s.schemas.values()}

    def msg(pkg, name):
        return open(os.path.join(_share(pkg), "msg", name + ".msg")).read()

    sep = "\n" + "=" * 80 + "\n"
    want = (msg("sensor_msgs", "JointState") + sep + "MSG: std_msgs/Header\n"
            + msg("std_msgs", "Header")
            + sep + "MSG: builtin_interfaces/Time\n" + msg("builtin_interfaces", "Time"))
    assert by_name["sensor_msgs/msg/JointState"] == want
    assert by_name["rosgraph_msgs/msg/Clock"] == (msg("rosgraph_msgs",
                                                      "Clock") + sep
                                                  + "MSG: builtin_interfaces/Time\n"
                                                  + msg("builtin_interfaces", "Time"))
    pt = by_name["geometry_msgs/msg/PointStamped"]
    assert pt.startswith(msg("geometry_msgs", "PointStamped"))
    for dep in ("geometry_msgs/Point", "std_msgs/Header", "builtin_interfaces/Time"):
        assert pt.count(f"MSG: {dep}\n") == 1
    mk = by_name["visualization_msgs/msg/MarkerArray"]
    assert (mk.count("MSG: visualization_msgs/Marker\n") == 1
            and mk.count("MSG: builtin_interfaces/Time\n") == 1)


def test_analyze_agrees_with_the_offline_simulation(recording, paper, plans):
    from fivebar_bringup.analysis import analyze
    from fivebar_sim.simulate import SimConfig, simulate
    f, _ = recording
    a = analyze(f)
    s = simulate(paper, plans["D"], SimConfig()).summary
    assert a["ee_error_max"] == pytest.approx(s["ee_error_max"], rel=1e-6)
    assert a["ee_error_crossing"] == pytest.approx(s["ee_error_crossing"], rel=1e-6)
    assert a["peak_command"] == pytest.approx(s["peak_tau"], rel=1e-9)
    assert a["link_error_max"] == pytest.approx(s["link_error_max"], rel=1e-3)
    assert (a["assembly_before"], a["assembly_after"]) == (s["assembly_before"],
                                                           s["assembly_after"])
    assert a["energy_balance_rel"] < 1e-4
    assert a["off_command_periods"] == 0        # the feedforward alone: applied as commanded


def test_analyze_cli_json_and_plots(recording, tmp_path):
    f, _ = recording
    r = subprocess.run([os.path.join(BIN, "fivebar"), "analyze", str(f), "--json", "--plot",
                        str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["case"] == "D" and out["reached_goal"]
    for name in ("torques.png", "path.png", "error.png", "linkage.png"):
        assert (tmp_path / name).stat().st_size > 10_000


@pytest.mark.realtime
@pytest.mark.alone
def test_playback_reproduces_messages_and_timing(recording):
    import rclpy
    from geometry_msgs.msg import PointStamped
    from mcap.reader import make_reader

    from fivebar_common.ros_node import QOS_OBSERVE
    f, _ = recording
    with open(f, "rb") as fh:
        rec = [(m.log_time, bytes(m.data)) for s, c,
               m in make_reader(fh).iter_messages(topics=["/fivebar/end_effector"])]
    d = domain_id()
    os.environ.update(env(d))
    rclpy.init()
    try:
        n = rclpy.create_node("play_test")
        got = []
        n.create_subscription(PointStamped, "fivebar/end_effector",
                              lambda b: got.append((time.monotonic(), bytes(b))),
                              QOS_OBSERVE, raw=True)
        play = Proc([os.path.join(BIN, "fivebar"), "play", str(f), "--topics",
                     "/fivebar/end_effector", "--rate", "1.0"], d)
        assert wait_for(lambda: len(got) >= len(rec) or play.p.poll() is not None,
                        timeout=60, spin=lambda: rclpy.spin_once(n, timeout_sec=0.01))
        wait_for(lambda: len(got) >= len(rec), timeout=2,
                 spin=lambda: rclpy.spin_once(n, timeout_sec=0.01))
        play.stop()
        n.destroy_node()
    finally:
        rclpy.try_shutdown()
    assert [b for _, b in got] == [b for _, b in rec]          # content and order
    span_rec = (rec[-1][0] - rec[0][0]) * 1e-9
    span_got = got[-1][0] - got[0][0]
    assert span_got == pytest.approx(span_rec, rel=0.2)
    # and paced, not bursted: the first half of the messages takes about half the time
    half = len(got) // 2
    assert (got[half][0] - got[0][0]) == pytest.approx((rec[half][0] - rec[0][0]) * 1e-9, rel=0.25)


def test_kill_9_then_recover_keeps_all_but_the_last_flush(tmp_path):
    import rclpy
    from std_msgs.msg import String

    from fivebar_common.ros_node import QOS_STREAM
    d = domain_id()
    f = tmp_path / "killed.mcap"
    flush = 0.2
    rec = Proc([sys.executable, "-m", "fivebar_bringup.recorder", "--output", str(f),
                "--flush-interval", str(flush),
                "--topics", "/probe", "--ros-args", "-p", "use_sim_time:=false"], d)
    os.environ.update(env(d))
    rclpy.init()
    sent = []
    try:
        n = rclpy.create_node("kill_test")
        pub = n.create_publisher(String, "probe", QOS_STREAM)
        assert wait_for(lambda: pub.get_subscription_count() > 0, timeout=30,
                        spin=lambda: rclpy.spin_once(n, timeout_sec=0.02))
        t0 = time.monotonic()
        i = 0
        while time.monotonic() - t0 < 2.0:
            pub.publish(String(data=f"m{i}"))
            sent.append(time.monotonic())
            i += 1
            time.sleep(0.002)
        t_kill = time.monotonic()
        os.kill(rec.p.pid, signal.SIGKILL)
        rec.p.wait()
        n.destroy_node()
    finally:
        rclpy.try_shutdown()
    r = subprocess.run([os.path.join(BIN, "fivebar"), "mcap", "recover", str(f), "-o",
                        str(tmp_path / "ok.mcap")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(tmp_path / "ok.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        msgs = [ros.data for s, c, m, ros in reader.iter_decoded_messages()]
    assert msgs == [f"m{k}" for k in range(len(msgs))]       # a prefix, nothing torn or reordered
    before_last_flush = sum(1 for t in sent if t < t_kill - 2.5 * flush)
    assert len(msgs) >= before_last_flush > 100


def test_a_stopped_recorder_takes_what_is_queued(tmp_path):
    """20000 messages in bursts of 500, the recorder stopped (SIGINT) the moment the last is
    published: the file holds all of them in order (the recorder drains its readers before it
    closes; without that, the last burst is lost). The bursts keep what is in flight at the stop
    within what the drain takes on a loaded host (one burst of 20000 failed there twice)."""
    import rclpy
    from std_msgs.msg import String

    from fivebar_common.ros_node import QOS_OBSERVE
    d = domain_id()
    f = tmp_path / "burst.mcap"
    rec = Proc([sys.executable, "-m", "fivebar_bringup.recorder", "--output", str(f),
                "--topics", "/burst", "--ros-args", "-p", "use_sim_time:=false"], d)
    os.environ.update(env(d))
    rclpy.init()
    n_msgs = 20000
    try:
        n = rclpy.create_node("burst_test")
        pub = n.create_publisher(String, "burst", QOS_OBSERVE)
        assert wait_for(lambda: pub.get_subscription_count() > 0, timeout=30,
                        spin=lambda: rclpy.spin_once(n, timeout_sec=0.02))
        time.sleep(0.5)
        for i in range(n_msgs):
            pub.publish(String(data=f"m{i}"))
            if i % 500 == 499 and i < n_msgs - 1:
                time.sleep(0.1)
        out = rec.stop(timeout=30)
        n.destroy_node()
    finally:
        rclpy.try_shutdown()
    assert rec.p.returncode == 0, out[-2000:]
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(f, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        msgs = [ros.data for s, c, m, ros in reader.iter_decoded_messages()]
    assert msgs == [f"m{k}" for k in range(n_msgs)]


def test_bad_files_and_paths(tmp_path):
    r = subprocess.run([os.path.join(BIN, "fivebar"), "analyze", str(tmp_path / "none.mcap")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "cannot read" in r.stderr
    from mcap.writer import Writer
    empty = tmp_path / "other.mcap"
    with open(empty, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2")
        w.finish()
    r = subprocess.run([os.path.join(BIN, "fivebar"), "analyze", str(empty)], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "none of the suite's topics" in r.stderr
    d = domain_id()
    for out, needle, status in ((tmp_path / "no" / "dir" / "x.mcap", "is not a writable directory",
                                 2), ("/dev/full", "No space left", 1)):
        p = subprocess.run([sys.executable, "-m", "fivebar_bringup.recorder", "--output", str(out),
                            "--flush-interval",
                            "0.1", "--ros-args", "-p", "use_sim_time:=false"], capture_output=True,
                           text=True, timeout=30, env=env(d))
        assert p.returncode == status and needle in p.stderr, (out, p.stderr[-1000:])
    r = subprocess.run([os.path.join(BIN, "fivebar"), "record", "--output",
                        str(tmp_path / "no" / "x.mcap")],
                       capture_output=True, text=True, timeout=30, env=env(d))
    assert r.returncode == 2 and "is not a writable directory" in r.stderr


def test_bag_directory_with_metadata_yaml(tmp_path):
    """--bag-dir writes DIR/DIR_0.mcap and a metadata.yaml that rosbag2 readers take."""
    import rclpy
    from rosbags.rosbag2 import Reader
    from std_msgs.msg import String

    from fivebar_common.ros_node import QOS_STREAM
    d = domain_id()
    bag = tmp_path / "bag"
    rec = Proc([sys.executable, "-m", "fivebar_bringup.recorder", "--bag-dir", str(bag),
                "--compression", "lz4",
                "--topics", "/probe", "--ros-args", "-p", "use_sim_time:=false"], d)
    os.environ.update(env(d))
    rclpy.init()
    try:
        n = rclpy.create_node("bag_test")
        pub = n.create_publisher(String, "probe", QOS_STREAM)
        assert wait_for(lambda: pub.get_subscription_count() > 0, timeout=30,
                        spin=lambda: rclpy.spin_once(n, timeout_sec=0.02))
        for i in range(50):
            pub.publish(String(data=str(i)))
            rclpy.spin_once(n, timeout_sec=0.002)
        time.sleep(0.5)
        n.destroy_node()
    finally:
        rclpy.try_shutdown()
    rec.stop()
    assert rosbag2_rules.metadata_yaml(bag / "metadata.yaml") == 9
    assert rosbag2_rules.mcap_file(bag / "bag_0.mcap") == 9
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap" and meta["message_count"] == 50
    assert meta["relative_file_paths"] == ["bag_0.mcap"]
    with Reader(bag) as r:
        assert r.message_count == 50
        assert [c.topic for c in r.connections] == ["/probe"]
    r = subprocess.run([os.path.join(BIN, "fivebar"), "analyze", str(bag)], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "none of the suite's topics" in r.stderr and "/probe" in r.stderr


@pytest.mark.realtime
def test_a_full_disk_stops_the_recording_not_the_run(tmp_path):
    """The recording's file system fills up mid-run (realtime; a filler file takes what is left
    1.2 s after the drives report their first period): the recorder fails and says so, the robot
    finishes its plan, the status is 1, the summary covers what was written, and that can be
    recovered."""
    full = tmp_path / "full"
    full.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(full)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    try:
        rec, log = full / "run.mcap", tmp_path / "run.log"
        d = domain_id()
        with open(log, "w") as err:
            p = subprocess.Popen([os.path.join(BIN, "fivebar"), "run", "--case", "D", "--mode",
                                  "realtime",
                                  "--record", str(rec), "--json", "--domain-id", str(d)],
                                 stdout=subprocess.PIPE, stderr=err, text=True, env=env(d))
            try:
                assert wait_for(lambda: "first period at t = 0" in log.read_text()
                                or p.poll() is not None, 60)
                assert p.poll() is None, log.read_text()[-3000:]
                time.sleep(1.2)     # two flushes (0.5 s) of the plan's start are in the file
                try:                # the recording may have filled the 16 MB itself by now
                    with open(full / "filler", "wb") as f:
                        while True:
                            f.write(b"\0" * 65536)
                            f.flush()
                except OSError:
                    pass
                out, _ = p.communicate(timeout=120)
            finally:
                if p.poll() is None:
                    p.kill()
        text = log.read_text()
        assert p.returncode == 1, text[-3000:]
        # "... the run goes on unrecorded" when the run sees it mid-plan, "as the run ended"
        # when the disk fills at the plan's last flush
        assert "fivebar run: the recorder failed (status 1)" in text, text[-3000:]
        assert "No space left" in text
        assert out.strip(), text[-3000:]
        s = json.loads(out)
        # the summary of what was written: a start of the plan, tracked as lockstep tracks it
        assert s["recorder_failed"] and s["salvaged"], s
        assert float(s["sim"]["sim_time"]) >= 2.0 and s["sim"]["level"] == 0
        assert s["t_first"] == 0.0 and 0.5 <= s["t_last"] <= 2.0, s
        assert s["ee_error_max"] <= 1e-6
        assert f"(up to t = {s['t_last']:.3f} s)" in text
        (full / "filler").unlink(missing_ok=True)
        out = tmp_path / "recovered.mcap"
        r = subprocess.run([os.path.join(BIN, "fivebar"), "mcap", "recover", str(rec), "-o",
                            str(out)], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0 and "recovered" in r.stdout, r.stderr
        assert int(r.stdout.split()[1]) > 0
    finally:
        subprocess.run(["umount", str(full)], capture_output=True)


def test_recordings_pass_rosbag2s_rules(recording, tmp_path):
    """Our recording's metadata record and channels decode by rosbag2 Jazzy's rules (version 9,
    QoS with policy names, infinite durations as rmw writes them); so does a bag written by
    rosbags' own rosbag2 writer; the forms rosbag2 rejects fail."""
    from mcap.reader import make_reader
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    f, _ = recording
    assert rosbag2_rules.mcap_file(f) == 9
    with open(f, "rb") as fh:
        text = next(m for m in make_reader(fh).iter_metadata() if m.name
                    == "rosbag2").metadata["serialized_metadata"]
    ours = yaml.safe_load(text)
    profile = ours["topics_with_message_count"][0]["topic_metadata"]["offered_qos_profiles"][0]
    assert profile["reliability"] == "reliable" and profile["deadline"] == {"sec": 9223372036,
                                                                            "nsec": 854775807}
    ts = get_typestore(Stores.ROS2_JAZZY)
    ref = tmp_path / "reference"
    with Writer(ref, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        msgtype = "std_msgs/msg/String"
        conn = w.add_connection("/chatter", msgtype, typestore=ts)
        w.write(conn, 42, ts.serialize_cdr(ts.types[msgtype](data="hi"), msgtype))
    assert rosbag2_rules.mcap_file(next(ref.glob("*.mcap"))) == 9
    assert rosbag2_rules.metadata_yaml(ref / "metadata.yaml") == 9
    for bad in ({"rosbag2_bagfile_information": ours}, dict(ours, version=8),
                dict(ours, topics_with_message_count=[{"message_count": 1, "topic_metadata": dict(
                    ours["topics_with_message_count"][0]["topic_metadata"],
                    offered_qos_profiles=yaml.safe_dump([profile]))}])):
        with pytest.raises(rosbag2_rules.Rosbag2Error):
            rosbag2_rules.bag_metadata(bad)
