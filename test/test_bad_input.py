"""Bad input to the command line: one line that names the problem, status 2, no traceback, and
nothing started or written."""
import os
import subprocess
import sys

import pytest

BIN = os.path.dirname(sys.executable)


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
    return {k: str(v) for k, v in f.items()}


CASES = [
    (["plan", "--plan-file", "{binary}"], "is not valid YAML"),
    (["plan", "--plan-file", "{letters}"], "crossing_times = ['a'] is invalid"),
    (["plan", "--plan-file", "{scalar}"], "crossing_times = 1.0 is invalid"),
    (["plan", "--duration", "1e-6"], "cannot be met at this duration"),
    (["plan", "--robot", "{top_robot}"], "section 'robot' of"),
    (["plan", "--robot", "{no_robot}"], "holds no robot.* parameter"),
    (["run", "--namespace", "a b"], "--namespace 'a b' is invalid"),
    (["run", "--rate", "0"], "--rate 0.0 is invalid: must be a finite number > 0 and <= 20000"),
    (["run", "--kp", "nan", "1"], "--kp nan is invalid"),
    (["run", "--torque-limit", "-1"], "--torque-limit -1.0 is invalid"),
    (["run", "--params-file", "{garbage}"], "is not valid YAML"),
    (["run", "--params-file", "{top_robot}"], "is not a node section with ros__parameters"),
    (["run", "--record", "{exists}"], "already exists: not overwritten (give --overwrite"),
    (["record", "--output", "{exists}"], "already exists: not overwritten"),
    (["record", "--bag-dir", "/proc/no/such"], "cannot create the bag directory"),
    (["play", "{random}"], "is not a readable MCAP recording"),
    (["play", "{truncated}"], "is not a readable MCAP recording"),
    (["analyze", "{random}"], "is not a readable MCAP file"),
    (["feedforward", "--rate", "1e9"], "gives 2000000000 instants"),
    (["simulate", "--csv", "/nonexistent/x.csv"],
     "--csv /nonexistent/x.csv: /nonexistent is not a writable"),
    (["feedforward", "--plot", "/nonexistent/x.png"], "--plot /nonexistent/x.png"),
    (["analyze", "{exists}", "--plot", "{exists}"], "--plot"),
]


@pytest.mark.parametrize("args,needle", CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_input_is_one_line_and_status_2(files, args, needle):
    before = open(files["exists"], "rb").read()
    r = subprocess.run([os.path.join(BIN, "fivebar"), *[a.format(**files) for a in args]],
                       capture_output=True,
                       text=True, timeout=120, env=dict(os.environ,
                                                        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"))
    out = r.stdout + r.stderr
    assert r.returncode == 2, out[-2000:]
    assert "Traceback" not in out and needle in out, out[-2000:]
    assert "error" in out.splitlines()[-1] or "exit status 2" in out.splitlines()[-1]
    assert open(files["exists"], "rb").read() == before
