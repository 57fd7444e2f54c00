#!/usr/bin/env bash
# Set up .venv and run the tests.
#   bash scripts/test.sh          every test (CI, README): offline, ros, slow and soak tiers
#   bash scripts/test.sh --fast   the developer's loop: no node suite, nothing slow (< 2 min)
# Further arguments go to pytest (e.g. -k name, -m ros).
set -euo pipefail
cd "$(dirname "$0")/.."
tier=()
if [ "${1:-}" = "--fast" ]; then
  shift
  tier=(-m "not ros and not slow and not soak")
fi
bash scripts/setup.sh
source scripts/env.sh
set +e
.venv/bin/python -m pytest -q --durations=25 "${tier[@]}" test "$@"
rc=$?
set -e
# 5: pytest selected no test (a -k that matches nothing): a run that tested nothing is no pass
exit $rc
