#!/usr/bin/env bash
# Set up .venv and run the main job: case D planned, its feedforward computed and plotted.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
source scripts/env.sh
out=${1:-out/main}
mkdir -p "$out"
fivebar plan --case D | tee "$out/plan_D.txt"
fivebar plan --case D --json > "$out/plan_D.json"
fivebar feedforward --case D --rate 1000 --csv "$out/feedforward_D.csv" --plot "$out/feedforward_D.png"
echo "main: results in $out/ (plan_D.txt, plan_D.json, feedforward_D.csv, feedforward_D.png)"
