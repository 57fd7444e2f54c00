#!/usr/bin/env bash
# Set up .venv and run the tests.
#   bash scripts/test.sh          every test (CI, README): offline, ros, slow and soak tiers, in
#                                 two phases: the node-suite tests but `realtime`, `soak` and
#                                 `compute` on parallel workers; then the `realtime` tests one at
#                                 a time, and beside them the offline tests, the soak and the
#                                 `compute` ones (no wall clock in their verdicts) in the
#                                 SCHED_IDLE class, which runs only on what the realtime ones
#                                 leave idle; the realtime tests marked `alone` last, once that
#                                 lane has ended (the two CPUs of a VM may share a core: even an
#                                 idle-class neighbour slows a 1 kHz Python loop)
#   bash scripts/test.sh --fast   the developer's loop: no node suite, nothing slow (< 2 min)
# Further arguments go to pytest (e.g. -k name) in each lane; a -m of yours replaces each
# lane's own (pytest keeps the last -m): for a marker selection call pytest directly.
# FIVEBAR_TEST_WORKERS: workers of the first phase (default 3: the node tests wait on
# discovery and the wall clock about half of the time on 2 cores).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
source scripts/env.sh
# one BLAS thread per process: the lanes run several workers on 2 cores, and OpenBLAS's threads
# spin while they wait (the identification study's test: 36.9 -> 16.2 core-s, 20.2 -> 16.2 s
# alone; the node processes get the same from fivebar run: cli/domains.py SERIAL_BLAS)
export OPENBLAS_NUM_THREADS=${OPENBLAS_NUM_THREADS:-1}
py=(.venv/bin/python -m pytest -q --durations=25)
if [ "${1:-}" = "--fast" ]; then
  shift
  exec "${py[@]}" -m "not ros and not slow and not soak" test "$@"
fi
workers=${FIVEBAR_TEST_WORKERS:-3}
if chrt --idle 0 true 2>/dev/null; then idle=(chrt --idle 0); else idle=(nice -n 19); fi
offline_log=$(mktemp)
browser_log=$(mktemp)
trap 'rm -f "$offline_log" "$browser_log"' EXIT
# the live page test's browser (apt, npm) installed beside the first phase, not on the realtime
# lane's path (test/browser.py; the test waits for it)
"${idle[@]}" .venv/bin/python test/browser.py >"$browser_log" 2>&1 &
browser=$!
set +e
"${py[@]}" -n "$workers" --dist loadfile --no-loadscope-reorder -m "ros and not realtime and not soak and not compute" test "$@"
rc1=$?
# the two lanes that run side by side take disjoint test domains (test/rosutil.py)
FIVEBAR_TEST_DOMAINS=50-99 "${idle[@]}" "${py[@]}" -n 2 --dist loadfile \
  -m "(not ros or soak or compute) and not realtime" test "$@" >"$offline_log" 2>&1 &
offline=$!
FIVEBAR_TEST_DOMAINS=1-49 "${py[@]}" -m "realtime and not alone" test "$@"
rc2=$?
wait $offline
rc3=$?
echo "--- the offline tests, the soak and the compute ones (beside the realtime ones, in ${idle[*]}):"
cat "$offline_log"
wait $browser
echo "--- $(cat "$browser_log")"
echo "--- the realtime tests that run alone:"
"${py[@]}" -m "realtime and alone" test "$@"
rc4=$?
set -e
# 5: the lane selected no test (a -k that matches only in another); all 5: a run that tested
# nothing is no pass
rcs=($rc1 $rc2 $rc3 $rc4)
if [ "${rcs[*]}" = "5 5 5 5" ]; then exit 5; fi
worst=0
for rc in "${rcs[@]}"; do
  [ "$rc" -eq 5 ] && rc=0
  [ "$rc" -gt "$worst" ] && worst=$rc
done
exit $worst
