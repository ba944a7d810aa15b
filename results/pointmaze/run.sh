#!/usr/bin/env bash
# The PointMaze results, one training at a time (never two side by side on the two cores).
# Usage (from the repository root): bash results/pointmaze/run.sh [OUT] [MAZE4_ITERATIONS]
# Every run uses the suite's and the algorithm's defaults (64 episodes per task per iteration,
# 150 iterations on maze2); maze4 runs MAZE4_ITERATIONS (default 60) iterations of its defaults,
# then the full 150.
# Every run is the cold start (generator.init=none, the defaults before the warm start that these
# suites now default to; warm-start.sh has those runs).
# --resume keeps finished runs and continues interrupted ones.
set -euo pipefail
out=${1:-runs/pointmaze}
maze4_iterations=${2:-60}
for algo in sgail airl infogail cgail; do
  for seed in 0 1 2; do
    mtirl run --algo "$algo" --suite maze2 --seed "$seed" --set generator.init=none --out "$out" --resume
  done
done
for seed in ${MAZE4_SEEDS:-0}; do
  mtirl run --algo sgail --suite maze4 --seed "$seed" --iterations "$maze4_iterations" --set generator.init=none --out "$out" --resume
done
# and once at its defaults (150 iterations), in a folder of its own
mtirl run --algo sgail --suite maze4 --seed 0 --set generator.init=none --out "$out-maze4-150" --resume
python results/suite_tables.py "$out" "$out-maze4-150" --out results/pointmaze --title "PointMaze results"
