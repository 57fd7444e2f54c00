#!/usr/bin/env bash
# Create .venv (if missing) with the pinned requirements and install the five fivebar packages.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-}
if [ -z "$PY" ]; then
  for c in python3.11 python3.12 python3.13 python3; do
    if command -v "$c" >/dev/null 2>&1 && "$c" -c 'import sys; sys.exit(not ((3, 11) <= sys.version_info[:2] <= (3, 13)))'; then
      PY=$c; break
    fi
  done
fi
[ -n "$PY" ] || { echo "setup: need CPython 3.11-3.13 (the ROS 2 Jazzy wheels)" >&2; exit 1; }
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $($PY --version)"
  # without ensurepip's pip (7 s here): uv installs the pinned pip with the requirements
  "$PY" -m venv --without-pip .venv
fi
UV_VERSION=0.13.15
uv=(.venv/bin/uv pip install -q --compile-bytecode --python .venv/bin/python)
stamp=.venv/.requirements.sha
want=$( (cat requirements.txt; echo "uv $UV_VERSION") | sha256sum | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "setup: installing pinned requirements"
  # uv installs them (a pinned wheel, through the interpreter's pip, or the venv's own where
  # that pip is too old for --python) and then the bytecode is compiled (PYTHONDONTWRITEBYTECODE
  # may be set) but not the packages' own test suites, 26 % of the sources that nothing
  # imports: a clean clone's setup 34.8-37.8 -> 28.2 s here; pip instead of uv took 60 s
  if "$PY" -m pip --python .venv/bin/python --version >/dev/null 2>&1; then
    pip=("$PY" -m pip --python .venv/bin/python)
  else
    .venv/bin/python -m ensurepip -q
    pip=(.venv/bin/python -m pip)
  fi
  "${pip[@]}" install -q --disable-pip-version-check "uv==$UV_VERSION"
  .venv/bin/uv pip install -q --python .venv/bin/python "pip==26.3" "setuptools==79.0.1" \
    "wheel==0.48.0" -r requirements.txt
  .venv/bin/python -m compileall -q -j0 -x '/tests/' .venv/lib/python3.*/site-packages >/dev/null
  echo "$want" > "$stamp"
fi
tools=../shared/ros2-tools
if [ -f "$tools/install.sh" ]; then
  tstamp=.venv/.ros2-tools.sha
  twant=$(cat "$tools"/install.sh "$tools"/requirements.txt | sha256sum | cut -d' ' -f1)$(ls "$tools"/wheels | sha256sum | cut -c1-16)
  if [ "$(cat "$tstamp" 2>/dev/null)" != "$twant" ]; then
    echo "setup: installing the ROS 2 command-line tools from $tools"
    bash "$tools/install.sh" .venv >/dev/null
    echo "$twant" > "$tstamp"
  fi
else
  echo "setup: $tools is absent: the tests that use ros2cli and ros2 launch will be skipped"
fi
echo "setup: installing the five fivebar packages into .venv"
"${uv[@]}" --no-deps --no-build-isolation --reinstall ./src/fivebar_common ./src/fivebar_dynamics \
  ./src/fivebar_planner ./src/fivebar_sim ./src/fivebar_bringup
rm -rf src/*/build src/*/*.egg-info
# ros2 run finds executables in <prefix>/lib/<package>/ (what colcon installs): give each console
# script of the packages a copy there (same venv interpreter)
.venv/bin/python - <<'PY'
import importlib.metadata as md, os, shutil, sys
for pkg in ("fivebar_common", "fivebar_dynamics", "fivebar_planner", "fivebar_sim",
            "fivebar_bringup"):
    dest = os.path.join(sys.prefix, "lib", pkg)
    shutil.rmtree(dest, ignore_errors=True)
    for ep in md.distribution(pkg).entry_points.select(group="console_scripts"):
        os.makedirs(dest, exist_ok=True)
        shutil.copy2(os.path.join(sys.prefix, "bin", ep.name), os.path.join(dest, ep.name))
PY
