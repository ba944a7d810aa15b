#!/usr/bin/env bash
# The PointMaze results, one training at a time (never two side by side on the two cores).
# Usage (from the repository root): bash results/pointmaze/run.sh [OUT]
# Every run uses the suite's and the algorithm's defaults (150 iterations, 64 episodes per task).
set -euo pipefail
out=${1:-runs/pointmaze}
for seed in 0 1 2; do
  mtirl run --algo sgail --suite maze2 --seed "$seed" --out "$out"
done
mtirl run --algo sgail --suite maze4 --seed 0 --out "$out"
for algo in airl infogail cgail; do
  for seed in 0 1 2; do
    mtirl run --algo "$algo" --suite maze2 --seed "$seed" --out "$out"
  done
done
for seed in ${MAZE4_MORE_SEEDS:-1 2}; do
  mtirl run --algo sgail --suite maze4 --seed "$seed" --out "$out"
done
python results/suite_tables.py "$out" results/pointmaze --title "PointMaze results"
