#!/usr/bin/env bash
# The warm start on maze4 (generator.init=bc, the maze suites' default now; named here so the
# command means the same under any default): S-GAIL, 3 seeds of 50 iterations, one training at a
# time, then the table and curves. About 18 minutes on this machine.
# Usage (from the repository root): bash results/pointmaze/warm-start.sh [OUT]
set -euo pipefail
out=${1:-runs/hard}
for seed in 0 1 2; do
  mtirl run --algo sgail --suite maze4 --seed "$seed" --iterations 50 --set generator.init=bc --out "$out/warm"
done
mkdir -p "$out/tables-maze/warm"
ln -sfn "$(realpath "$out/warm/maze4")" "$out/tables-maze/warm/maze4"
python results/suite_tables.py "$out/tables-maze/warm" --out results/pointmaze/warm-start \
  --title "maze4: the warm start (generator.init=bc)"
