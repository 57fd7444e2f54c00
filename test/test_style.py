"""Style guard: flake8 (pyflakes and pycodestyle, 99 columns as ament_flake8) over the sources,
the tests and the benchmarks."""
import os
import subprocess
import sys

ROOT = os.path.join(os.path.dirname(__file__), "..")


def test_flake8_finds_nothing():
    r = subprocess.run([sys.executable, "-m", "flake8", "src", "test", "bench"], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and not r.stdout, r.stdout[-5000:] + r.stderr[-2000:]
