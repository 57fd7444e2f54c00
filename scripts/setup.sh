#!/usr/bin/env bash
# Create .venv (if missing) with the pinned requirements and install the three fivebar packages.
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
  "$PY" -m venv .venv
fi
stamp=.venv/.requirements.sha
want=$(sha256sum requirements.txt | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "setup: installing pinned requirements"
  .venv/bin/python -m pip install -q --disable-pip-version-check "pip==26.3" "setuptools==84.2.1" "wheel==0.48.0"
  .venv/bin/python -m pip install -q --disable-pip-version-check -r requirements.txt
  echo "$want" > "$stamp"
fi
echo "setup: installing fivebar_dynamics, fivebar_planner, fivebar_sim into .venv"
.venv/bin/python -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation \
  --force-reinstall ./src/fivebar_dynamics ./src/fivebar_planner ./src/fivebar_sim
rm -rf src/*/build src/*/*.egg-info
