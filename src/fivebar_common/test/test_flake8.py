"""Lint of this package (what `colcon test` runs): flake8, pyflakes and pycodestyle at 99 columns,
as ament_flake8 checks a ROS 2 Python package."""
import os
import subprocess
import sys

PACKAGE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")


def test_flake8_finds_nothing():
    r = subprocess.run([sys.executable, "-m", "flake8", "--max-line-length", "99",
                        "--exclude", "build,*.egg-info,__pycache__", "."],
                       cwd=PACKAGE, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and not r.stdout, r.stdout[-5000:] + r.stderr[-2000:]
