#!/usr/bin/env bash
# Success against demonstrations per task (1, 4 and 30) for BC, S-GAIL cold and warm started,
# and AIRL, 3 seeds each, one training at a time; then the table and the figure.
# Usage (from the repository root): bash results/demos/run.sh [OUT] [SUITES]
set -euo pipefail
out=${1:-runs/demos}
suites=${2:-reacher2 maze2 mw-push2}
for suite in $suites; do
  case $suite in
    reacher2) iters=60 ;;
    maze2) iters=40 ;;
    *) iters=30 ;;
  esac
  mtirl matrix --file results/demos/demos.toml --suites "$suite" --demos 1,4,30 \
    --iterations "$iters" --jobs 1 --out "$out"
done
mtirl report "$out"
python results/demos/make_table.py "$out" results/demos
