#!/usr/bin/env bash
# Set up .venv and run every test of the suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
source scripts/env.sh
exec .venv/bin/python -m pytest -q test "$@"
