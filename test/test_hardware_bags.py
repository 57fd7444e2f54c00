"""`fivebar analyze` on bags as a bench records them: the recorded case D run rewritten by another
rosbag2 writer (rosbags) with /joint_states only (and maybe /fivebar/plan), wall-clock stamps,
channels missing. The figures must equal those of the full recording."""
import json

import pytest

import hardware_bag
from fivebar_bringup.cli import main

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]

T0 = hardware_bag.WALL_OFFSET_NS
T0_TEXT = f"{T0 // 10**9}.{T0 % 10**9:09d}"
KEYS = ("ee_error_max", "ee_error_rms", "ee_error_end", "goal_distance")


def _analyze(capsys, *args):
    code = main(["analyze", *map(str, args), "--json"])
    captured = capsys.readouterr()
    return code, (json.loads(captured.out) if captured.out.strip() else None), captured.err


@pytest.fixture(scope="module")
def full(case_d_recording):
    from fivebar_bringup.analysis import analyze
    path, _ = case_d_recording
    res = analyze(path)
    res.pop("series")
    return res


@pytest.fixture(scope="module")
def plan_doc(case_d_recording, tmp_path_factory):
    """The recording's plan document, as a file for --plan."""
    from fivebar_bringup.analysis import load
    path, _ = case_d_recording
    _, data, _, _ = load(path)
    f = tmp_path_factory.mktemp("plan") / "plan.json"
    f.write_text(data["fivebar/plan"][0].data)
    return f


def _same(full, res, tol=1e-9):
    for k in KEYS:
        assert abs(res[k] - full[k]) <= tol, (k, res[k], full[k])
    assert res["reached_goal"] == full["reached_goal"] is True
    assert res["assembly_before"] == "left" and res["assembly_after"] == "right"
    assert res["type2_crossings"] == 1 and res["samples"] == full["samples"] == 2001


def test_joint_states_and_plan_with_wall_clock_stamps(case_d_recording, full, tmp_path, capsys):
    bag = tmp_path / "bench"
    hardware_bag.rewrite(case_d_recording[0], bag, topics=("/joint_states", "/fivebar/plan"))
    code, res, _ = _analyze(capsys, bag, "--t-start", T0_TEXT)
    assert code == 0
    _same(full, res)
    assert res["sources"]["C"].startswith("joint_states: link encoders and passive joints")
    assert res["sources"]["plan"] == "the recording's fivebar/plan"
    assert T0_TEXT in res["sources"]["time origin"]
    assert res["sources"]["commands"].startswith("not recorded")
    assert res["peak_applied"] == full["peak_applied"]
    assert res["link_error_max"] == pytest.approx(full["link_error_max"], abs=1e-12)


def test_joint_states_alone_with_a_plan_document_or_a_plan_file(case_d_recording, full,
                                                                plan_doc, tmp_path, capsys):
    """No passive joints: C by forward kinematics, the assembly mode tracked through the
    crossing by continuity; the plan from --plan (the document, or a plan file solved anew)."""
    bag = tmp_path / "bench"
    hardware_bag.rewrite(case_d_recording[0], bag, drop=("joint_b", "joint_d"))
    code, _, err = _analyze(capsys, bag, "--t-start", T0_TEXT)
    assert code == 2 and "holds no fivebar/plan" in err and "--plan FILE" in err
    plan_file = tmp_path / "plan.yaml"
    plan_file.write_text("case: D\n")
    for plan in (plan_doc, plan_file):
        code, res, _ = _analyze(capsys, bag, "--t-start", T0_TEXT, "--plan", plan)
        assert code == 0
        _same(full, res)
        assert res["plan_id"] == full["plan_id"]
        assert "assembly mode tracked by continuity" in res["sources"]["C"]
        assert res["sources"]["plan"] == "--plan"


def test_wall_clock_stamps_without_a_time_origin_say_so(case_d_recording, tmp_path, capsys):
    bag = tmp_path / "bench"
    hardware_bag.rewrite(case_d_recording[0], bag, topics=("/joint_states", "/fivebar/plan"))
    code, _, err = _analyze(capsys, bag)
    assert code == 2 and "wall-clock time: give the plan's start on them as --t-start" in err


def test_missing_channels_are_named(case_d_recording, full, plan_doc, tmp_path, capsys):
    """Without link encoders there is no C: an error naming them; without motor efforts the
    tracking figures stand and the torque figures are reported as not recorded."""
    no_links = tmp_path / "no_links"
    hardware_bag.rewrite(case_d_recording[0], no_links, drop=("joint_a", "joint_e"))
    code, _, err = _analyze(capsys, no_links, "--t-start", T0_TEXT, "--plan", plan_doc)
    assert code == 2 and "no link encoders (joint_a, joint_e)" in err and "motor_1" in err
    no_effort = tmp_path / "no_effort"
    hardware_bag.rewrite(case_d_recording[0], no_effort, drop_effort=True)
    code, res, _ = _analyze(capsys, no_effort, "--t-start", T0_TEXT, "--plan", plan_doc)
    assert code == 0
    _same(full, res)
    assert res["sources"]["applied torque"].startswith("not recorded") and "motor_1" in \
        res["sources"]["applied torque"]
    assert "peak_applied" not in res and "energy_balance_rel" not in res


def test_the_text_report_names_the_sources(case_d_recording, plan_doc, tmp_path, capsys):
    bag = tmp_path / "bench"
    hardware_bag.rewrite(case_d_recording[0], bag, drop=("joint_b", "joint_d"))
    assert main(["analyze", str(bag), "--t-start", T0_TEXT, "--plan", str(plan_doc)]) == 0
    out = capsys.readouterr().out
    assert "  C: joint_states: link encoders (joint_a, joint_e) by forward kinematics" in out
    assert "  plan: --plan" in out and "goal reached" in out


def test_a_second_joint_states_source_in_a_recording_is_reported(case_d_recording, tmp_path,
                                                                 capsys):
    """A foreign publisher on joint_states during a recorded run: its states share the run's
    stamps with other values. The count of stamps stays 2001 and only the digest moved; analyze
    must say so and exit 4, as the run does (before: exit 0, no warning)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    from fivebar_common import cdr
    from fivebar_common.ros_interface import JOINTS
    src, _ = case_d_recording
    dst = tmp_path / "foreign.mcap"
    with open(src, "rb") as f, open(dst, "wb") as g:
        w = Writer(g)
        w.start(profile="ros2")
        schemas, chans, n = {}, {}, 0
        for schema, channel, m in make_reader(f).iter_messages(log_time_order=True):
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in chans:
                chans[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                       schemas[schema.id], channel.metadata)
            w.add_message(chans[channel.id], m.log_time, m.data, m.publish_time)
            if channel.topic == "/joint_states" and n % 100 == 0:
                t = cdr.Reader(m.data).time()
                w.add_message(chans[channel.id], m.log_time, cdr.encode_joint_state(
                    t, JOINTS, [0.5] * 6, [0.0] * 6, [0.0] * 6), m.publish_time)
            n += channel.topic == "/joint_states"
        w.finish()
    code, res, err = _analyze(capsys, dst)
    assert code == 4, err
    assert res["recording_cross_talk"] and "joint_states:" in res["recording_cross_talk"][0]
    assert "a second source" in err
    code, res, _ = _analyze(capsys, src)
    assert code == 0 and res["recording_cross_talk"] == []


def test_the_drives_encoders_quantise_joint_states(tmp_path):
    """`fivebar run` with motor_encoder_counts 2^17 and link_encoder_counts 2^20 (no noise):
    every recorded motor and link angle is a whole number of counts, the rates are the
    readings' differences over 1 ms, and the run still reaches its goal (the drives' servo uses
    the exact state)."""
    import math

    import numpy as np

    from fivebar_bringup.analysis import joint_table, load
    from rosutil import fivebar
    enc = tmp_path / "enc.yaml"
    enc.write_text("/**/joint_sim_node:\n  ros__parameters:\n    motor_encoder_counts: 131072\n"
                   "    link_encoder_counts: 1048576\n")
    rec = tmp_path / "enc.mcap"
    r = fivebar("run", "--case", "D", "--params-file", str(enc), "--record", str(rec), "--json")
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads(r.stdout)["reached_goal"]
    _, data, _, _ = load(rec)
    js, _, _ = joint_table(data["joint_states"])
    keys = sorted(js)
    pos = np.array([js[k][0] for k in keys])
    vel = np.array([js[k][1] for k in keys])
    for cols, counts in (((0, 1), 1 << 17), ((2, 3), 1 << 20)):
        x = pos[:, cols] / (2 * math.pi / counts)
        assert np.max(np.abs(x - np.round(x))) < 1e-6
    dt = np.diff(np.array(keys)) * 1e-9
    assert np.allclose(vel[1:, :4], np.diff(pos[:, :4], axis=0) / dt[:, None], rtol=1e-9,
                       atol=1e-9)
