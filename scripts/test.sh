#!/usr/bin/env bash
# Set up .venv and run the tests.
#   bash scripts/test.sh          every test (CI, README): offline, ros, slow and soak tiers, in
#                                 two phases: all but `realtime` on parallel workers, then the
#                                 `realtime` tests one at a time, alone on the host
#   bash scripts/test.sh --fast   the developer's loop: no node suite, nothing slow (< 2 min)
# Further arguments go to pytest (e.g. -k name) in each phase; a -m of yours replaces each
# phase's own (pytest keeps the last -m): for a marker selection call pytest directly.
# FIVEBAR_TEST_WORKERS: workers of the parallel phase (default 3: the node tests wait on
# discovery and the wall clock about half of the time on 2 cores).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
source scripts/env.sh
py=(.venv/bin/python -m pytest -q --durations=25)
if [ "${1:-}" = "--fast" ]; then
  shift
  exec "${py[@]}" -m "not ros and not slow and not soak" test "$@"
fi
workers=${FIVEBAR_TEST_WORKERS:-3}
set +e
"${py[@]}" -n "$workers" --dist loadfile -m "not realtime" test "$@"
rc1=$?
"${py[@]}" -m realtime test "$@"
rc2=$?
set -e
# 5: the phase selected no test (a -k that matches only in the other phase); both 5: a run that
# tested nothing is no pass
if [ $rc1 -eq 5 ] && [ $rc2 -eq 5 ]; then exit 5; fi
[ $rc1 -eq 5 ] && rc1=0
[ $rc2 -eq 5 ] && rc2=0
exit $(( rc1 > rc2 ? rc1 : rc2 ))
