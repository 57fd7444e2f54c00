"""The five packages as a ROS user builds and tests them: `colcon build` into an install space
that holds each node's executable where `ros2 run` looks and the installed config, and
`colcon test` running each package's own tests (its lint)."""
import os
import subprocess
import sys

import pytest

SRC = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "src")
PACKAGES = ("fivebar_bringup", "fivebar_common", "fivebar_dynamics", "fivebar_planner",
            "fivebar_sim")
COLCON = os.path.join(os.path.dirname(sys.executable), "colcon")

pytestmark = [pytest.mark.slow]


def colcon(tmp, *args, timeout=600):
    return subprocess.run([COLCON, "--log-base", str(tmp / "log"), *args, "--base-paths", SRC,
                           "--build-base", str(tmp / "build"), "--install-base",
                           str(tmp / "install")],
                          cwd=tmp, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("colcon")
    r = colcon(tmp, "build")
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-4000:]
    return tmp


def test_colcon_build_installs_the_five_packages(built):
    r = subprocess.run([COLCON, "list", "--names-only", "--base-paths", SRC], capture_output=True,
                       text=True, timeout=120)
    assert tuple(sorted(r.stdout.split())) == PACKAGES
    inst = built / "install"
    for pkg, exe in (("fivebar_sim", "joint_sim_node"), ("fivebar_dynamics", "dynamics_node"),
                     ("fivebar_planner", "planner_node"), ("fivebar_bringup", "fivebar"),
                     ("fivebar_bringup", "recorder")):
        assert os.access(inst / pkg / "lib" / pkg / exe, os.X_OK), (pkg, exe)
    share = inst / "fivebar_bringup" / "share" / "fivebar_bringup"
    for f in ("config/fivebar.yaml", "config/suite.yaml", "launch/fivebar.launch.py"):
        assert (share / f).is_file(), f
    for pkg in PACKAGES:
        assert (inst / pkg / "share" / "ament_index" / "resource_index" / "packages"
                / pkg).is_file()


def test_colcon_test_runs_each_packages_tests(built):
    r = colcon(built, "test")
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-4000:]
    res = subprocess.run([COLCON, "test-result", "--test-result-base", str(built / "build"),
                          "--all"], capture_output=True, text=True, timeout=120)
    # one lint test per package, none failed
    assert res.returncode == 0, res.stdout[-4000:]
    assert "5 tests, 0 errors, 0 failures, 0 skipped" in res.stdout, res.stdout[-4000:]
