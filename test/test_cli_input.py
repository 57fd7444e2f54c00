"""Input to the command line: bad input is one line that names the problem, status 2, no
traceback, nothing started or written; pipes, signals and number forms behave as in any Unix
tool. In-process (`cli.main(argv)`), with two subprocess smoke tests of the installed command."""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from fivebar_bringup.cli import main

BIN = os.path.dirname(sys.executable)
HERE = os.path.dirname(os.path.abspath(__file__))
DRIVES = os.path.join(HERE, "..", "config", "harmonic_drives.yaml")


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    f = {"binary": d / "binary.yaml", "letters": d / "letters.yaml", "scalar": d / "scalar.yaml",
         "garbage": d / "garbage.yaml", "top_robot": d / "top_robot.yaml",
         "no_robot": d / "no_robot.yaml",
         "exists": d / "exists.mcap", "random": d / "random.mcap",
         "truncated": d / "truncated.mcap"}
    f["binary"].write_bytes(bytes(range(128, 256)) * 3)
    f["letters"].write_text("crossing_times: [a]\n")
    f["scalar"].write_text("crossing_times: 1.0\n")
    f["garbage"].write_text("x: [1\n")
    f["top_robot"].write_text("robot:\n  k: 5.0\n")
    f["no_robot"].write_text("/**:\n  ros__parameters:\n    rate: 100.0\n")
    f["exists"].write_bytes(b"keep me")
    f["random"].write_bytes(os.urandom(300))
    f["truncated"].write_bytes(b"\x89MCAP0\r\n" + os.urandom(100))
    # every section form ROS accepts, validated the same way
    for name, text in (
            ("typo", "/**/joint_sim_node:\n  ros__parameters:\n    torque_limt: 1.0\n"),
            ("fifty", "/**/joint_sim_node:\n  ros__parameters:\n    torque_limit: fifty\n"),
            ("unknown", "/**/joint_sim_node:\n  ros__parameters:\n    no_such_param: 1\n"),
            ("robot_lx", "/**/joint_sim_node:\n  ros__parameters:\n    robot.Lx: 1.0\n"),
            ("wild_rate", "/**:\n  ros__parameters:\n    rate: -1000.0\n"),
            ("plain", "joint_sim_node:\n  ros__parameters:\n    torque_limit: fifty\n"),
            ("nested", "/robot1:\n  joint_sim_node:\n    ros__parameters:\n"
                       "      torque_limt: 1.0\n")):
        f[name] = d / f"{name}.yaml"
        f[name].write_text(text)
    return {k: str(v) for k, v in f.items()}


CASES = [
    (["plan", "--plan-file", "{binary}"], "is not valid YAML"),
    (["plan", "--plan-file", "{letters}"], "crossing_times = ['a'] is invalid"),
    (["plan", "--plan-file", "{scalar}"], "crossing_times = 1.0 is invalid"),
    (["plan", "--duration", "1e-6"], "cannot be met at this duration"),
    (["plan", "--robot", "{top_robot}"], "section 'robot' of"),
    (["plan", "--robot", "{no_robot}"], "holds no robot.* or drive.* parameter"),
    # the goal on the type 2 locus: the law would end at rest on the singularity
    (["plan", "--goal", "-0.0000510312146", "0.244948968785"], "ends at rest"),
    (["plan", "--goal", "-5.10312146e-05", "0.244948968785"], "ends at rest"),
    # C on the base joint A: no contradiction between the distance and the range
    (["plan", "--goal", "-0.2", "0.0"], "type 1 singularity"),
    (["plan", "--start", "-0.2", "0.0"], "is on the base joint of leg 1"),
    (["plan", "--goal", "0.1", "0.345"], "start and goal are the same point"),
    (["run", "--namespace", "a b"], "--namespace 'a b' is invalid"),
    (["run", "--rate", "0"], "--rate 0.0 is invalid: must be a finite number > 0 and <= 20000"),
    (["run", "--kp", "nan", "1"], "--kp nan 1.0 is invalid: must be 2 finite numbers >= 0"),
    (["run", "--kd-link", "-1", "1"], "--kd-link -1.0 1.0 is invalid"),
    (["run", "--params-file", "{typo}"], "unknown parameter 'torque_limt' (in section "
     "'/**/joint_sim_node' of"),
    (["run", "--params-file", "{typo}"], "did you mean 'torque_limit'?"),
    (["run", "--params-file", "{fifty}"], "parameter 'torque_limit' = 'fifty' (in section "
     "'/**/joint_sim_node'"),
    (["run", "--params-file", "{unknown}"], "unknown parameter 'no_such_param'"),
    (["run", "--params-file", "{robot_lx}"], "did you mean 'robot.L4'?"),
    (["run", "--params-file", "{wild_rate}"], "parameter 'rate' = -1000.0 (in section '/**'"),
    (["run", "--params-file", "{plain}"], "parameter 'torque_limit' = 'fifty' (in section "
     "'joint_sim_node'"),
    (["run", "--params-file", "{nested}"], "unknown parameter 'torque_limt' (in section "
     "'/robot1/joint_sim_node'"),
    (["run", "--torque-limit", "-1"], "--torque-limit -1.0 is invalid"),
    (["run", "--params-file", "{garbage}"], "is not valid YAML"),
    (["run", "--params-file", "{top_robot}"], "is not a node section with ros__parameters"),
    (["run", "--record", "{exists}"], "already exists: not overwritten (give --overwrite"),
    (["run", "--record", "/proc/fivebar_x.mcap"], "cannot write /proc/fivebar_x.mcap"),
    (["play", "{random}"], "is not a readable MCAP recording"),
    (["play", "{truncated}"], "is not a readable MCAP recording"),
    (["analyze", "{random}"], "is not a readable MCAP file"),
    (["feedforward", "--rate", "1e9"], "gives 2000000000 instants"),
    (["simulate", "--csv", "/nonexistent/x.csv"],
     "--csv /nonexistent/x.csv: /nonexistent is not a writable"),
    # every period and grid is bounded before anything is allocated (1e-7 s grew to 24 GB)
    (["simulate", "--period", "1e-7"], "--period = 1e-07 is invalid: must be in [5e-05, 1] s"),
    (["simulate", "--period", "2"], "--period = 2.0 is invalid"),
    (["simulate", "--sim-time", "1e9"], "gives 1000000000000 periods: at most 10000000"),
    (["simulate", "--substeps", "0"], "--substeps 0 is invalid: must be in [1, 1000]"),
    (["robustness", "--samples", "100000000"], "--samples 100000000 is invalid"),
    (["plan", "--case", "D", "--duration", "20000", "--crossing-times", "10000",
      "--crossing-speeds", "0.0001", "--minimize", "peak-torque"],
     "a duration of 20000 s gives a search grid of 40000001 instants at 2000 Hz: at most"),
    (["robustness", "--workers", "100000"], "--workers 100000 is invalid"),
    (["robustness", "--identify", "--optimize-law", "-1"],
     "--optimize-law -1 is invalid: must be in [0, 100000] evaluations"),
    (["robustness", "--optimize-law", "50"], "--optimize-law needs --identify"),
    (["robustness", "--excitation", "{garbage}"], "--excitation needs --identify"),
    (["robustness", "--identify", "--excitation", "{no_robot}"],
     "not an excitation file of fivebar plan --excitation --write-plan"),
    (["robustness", "--identify", "--excitation", "/nonexistent/ex.json"],
     "--excitation /nonexistent/ex.json: No such file or directory"),
    (["identify", "{exists}", "--band", "30"], "--band 30.0 is invalid: must be a number in "
     "(0, --cutoff = 25] Hz"),
    (["feedforward", "--plot", "/nonexistent/x.png"], "--plot /nonexistent/x.png"),
    (["analyze", "{exists}", "--plot", "{exists}"], "--plot"),
    (["mcap", "recover", "{truncated}", "-o", "{exists}"],
     "exists: give --overwrite to replace it"),
    (["mcap", "live", "{random}", "-o", "{exists}"], "exists: give --overwrite to replace it"),
    (["mcap", "live", "{random}", "--live-rate", "0"],
     "--live-rate 0.0 is invalid: must be a finite number > 0 and <= 1000"),
    (["mcap", "live", "{random}", "-o", "{random}", "--overwrite"], "is the input"),
    (["mcap", "live", "{random}", "-o", "{exists}x", "--overwrite"], "is not a readable MCAP"),
    (["mcap", "live", "{exists}x", "-o", "{exists}y"], "cannot read"),
]


@pytest.mark.parametrize("args,needle", CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_input_is_one_line_and_status_2(files, args, needle, capsys):
    before = open(files["exists"], "rb").read()
    code = main([a.format(**files) for a in args])
    out = capsys.readouterr()
    text = out.out + out.err
    assert code == 2, text[-2000:]
    assert "Traceback" not in text and needle in text, text[-2000:]
    assert "error" in text.splitlines()[-1]
    assert open(files["exists"], "rb").read() == before
    assert not os.path.exists("/proc/fivebar_x.mcap")


@pytest.mark.parametrize("args,needle", [
    (["run", "--rate", "0"], "--rate 0.0 is invalid"),
    (["record", "--output", "{exists}"], "already exists: not overwritten")])
def test_bad_input_smoke_through_the_installed_command(files, args, needle):
    """The same rule through the console script (argv, stderr, exit status of the process)."""
    before = open(files["exists"], "rb").read()
    r = subprocess.run([os.path.join(BIN, "fivebar"), *[a.format(**files) for a in args]],
                       capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"))
    out = r.stdout + r.stderr
    assert r.returncode == 2, out[-2000:]
    assert "Traceback" not in out and needle in out, out[-2000:]
    assert open(files["exists"], "rb").read() == before


def test_a_negative_number_in_exponent_form_is_a_value(capsys):
    """`--goal -1e-1 1.45e-1` is case D's goal, written in exponent form (argparse took
    -5.1e-05 for an option: 'expected 2 arguments')."""
    assert main(["plan", "--case", "D", "--goal", "-1e-1", "1.45e-1", "--json"]) == 0
    ours = json.loads(capsys.readouterr().out)
    assert main(["plan", "--case", "D", "--json"]) == 0
    ref = json.loads(capsys.readouterr().out)
    assert ours["goal"] == [-0.1, 0.145] and ours["coefficients"] == ref["coefficients"]


def test_feedforward_with_a_drive_file_equals_the_model(capsys):
    """`fivebar feedforward --robot FILE` uses the file's drive.* (catalog curve, friction): the
    printed torques are the model's with that drive, not the linear springs'."""
    from fivebar_dynamics.config import load_parameter_file
    from fivebar_dynamics.feedforward import feedforward
    from fivebar_dynamics.params import RobotParams
    from fivebar_planner.plan import build_plan, case_spec
    t = [0.15985, 1.0, 1.7]
    assert main(["feedforward", "--case", "D", "--robot", DRIVES, "--t", *map(str, t),
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    p = RobotParams()
    plan = build_plan(case_spec("D"), p)
    drive = load_parameter_file(DRIVES)[1]
    assert drive is not None and drive.to_dict() != type(drive)().to_dict()
    want = feedforward(p, plan, t, drive=drive)
    linear = feedforward(p, plan, t)
    np.testing.assert_array_equal(np.array(out["tau"]), want.tau[0].T)
    np.testing.assert_array_equal(np.array(out["qa"]), want.qa[0].T)
    assert np.max(np.abs(want.tau - linear.tau)) > 0.1      # N m: the drive matters here


@pytest.fixture(scope="module")
def small_mcap(tmp_path_factory):
    from mcap.writer import Writer
    path = tmp_path_factory.mktemp("rec") / "small.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        sid = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        cid = w.register_channel("/x", "cdr", sid)
        for i in range(10):
            w.add_message(cid, log_time=i, publish_time=i, data=b"\0\1\0\0\2\0\0\0a\0")
        w.finish()
    return str(path)


def test_mcap_recover_replaces_a_file_only_with_overwrite(small_mcap, tmp_path, capsys):
    out = tmp_path / "keep.mcap"
    out.write_bytes(b"a complete recording")
    assert main(["mcap", "recover", small_mcap, "-o", str(out)]) == 2
    assert out.read_bytes() == b"a complete recording"
    assert main(["mcap", "recover", small_mcap, "-o", small_mcap, "--overwrite"]) == 2
    assert main(["mcap", "recover", small_mcap, "-o", str(out), "--overwrite"]) == 0
    assert "recovered 10 messages" in capsys.readouterr().out


def _closed_reader(args):
    """Run `fivebar ARGS` with its stdout a pipe whose reader is gone before it writes (what
    `| head -1` does once it has its line): its exit status and stderr."""
    r, w = os.pipe()
    p = subprocess.Popen([os.path.join(BIN, "fivebar"), *args], stdout=w,
                         stderr=subprocess.PIPE, text=True)
    os.close(w)
    os.close(r)
    err = p.communicate(timeout=120)[1]
    return p.returncode, err


@pytest.mark.parametrize("args", [["plan", "--json"], ["plan", "--case", "B"],
                                  ["feedforward", "--case", "D", "--rate", "100"]])
def test_a_closed_pipe_ends_quietly_with_status_0(args):
    code, err = _closed_reader(args)
    assert code == 0 and "Traceback" not in err and "BrokenPipe" not in err, err


@pytest.mark.ros
def test_sigterm_gives_143_and_sigint_130():
    """A run stopped by a signal ends with 128 + its number (README: exit status)."""
    from rosutil import env, fivebar_cmd
    for sig, want in ((signal.SIGTERM, 143), (signal.SIGINT, 130)):
        d = 100 + (os.getpid() + want) % 133
        p = subprocess.Popen(fivebar_cmd("run", "--case", "D", "--domain-id", str(d)),
                             env=env(d), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
        # the signal once the run has started its nodes (its first line), not while a loaded
        # host still imports it (that early stop is test_faults' test_an_early_stop_...)
        first = p.stderr.readline()
        assert first.startswith("fivebar run: case D"), first
        time.sleep(1.0)
        p.send_signal(sig)
        out, err = p.communicate(timeout=60)
        err = first + err
        assert p.returncode == want, err[-3000:]
        assert f"fivebar run: exit status {want}" in err, err[-3000:]


def test_crossing_figures_only_where_the_samples_reach_the_crossing():
    """A recording that ends before t_s gives no 'at the crossing' error (before: the last
    sample's error, reported as the crossing's)."""
    import numpy as np

    from fivebar_sim import metrics
    t = np.arange(0, 801) * 1e-3                        # 0 .. 0.8 s, t_s = 1 s
    C = np.zeros((len(t), 2))
    out = metrics.tracking(t, C, C + 1e-6, (0.0, 0.0), 1.0)
    assert "ee_error_crossing" not in out and "crossing_time" not in out
    out = metrics.tracking(np.arange(0, 2001) * 1e-3, np.zeros((2001, 2)),
                           np.zeros((2001, 2)) + 1e-6, (0.0, 0.0), 1.0)
    assert out["ee_error_crossing"] == pytest.approx(np.hypot(1e-6, 1e-6))
    cov = metrics.coverage(t, 0.0, 2.0)
    assert not cov["complete"] and cov["samples_expected"] == 2001 and \
        cov["samples_missing"] == 1200
