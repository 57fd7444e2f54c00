#!/usr/bin/env bash
# Set up .venv and run the main job: case D planned, its feedforward computed, then run through
# the whole node suite (planner, dynamics, harmonic-drive joints) in lockstep, recorded to MCAP and
# analysed. Results in out/main/ (or the directory given as $1).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
source scripts/env.sh
out=${1:-out/main}
mkdir -p "$out"
fivebar plan --case D | tee "$out/plan_D.txt"
fivebar feedforward --case D --rate 1000 --csv "$out/feedforward_D.csv" --plot "$out/feedforward_D.png"
fivebar run --case D --record "$out/case_D.mcap" --overwrite | tee "$out/run_D.txt"
fivebar analyze "$out/case_D.mcap" --plot "$out/plots" | tee "$out/analysis_D.txt"
echo "main: results in $out/ (plan, feedforward plot, case_D.mcap, run and analysis reports, plots/)"
