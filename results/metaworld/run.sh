#!/usr/bin/env bash
# The Meta-World results, one training at a time (each steps its environments in two worker
# processes, so two trainings side by side would share the same two cores).
# Usage (from the repository root): bash results/metaworld/run.sh [ITERATIONS] [OUT] [PUSH_SEEDS]
# Every run is the cold start (generator.init=none, the defaults before the warm start that these
# suites now default to; warm-start.sh has those runs).
# The tables of README.md's "Current defaults" section: ITERATIONS=120 for mw-reach2 (S-GAIL,
# AIRL, InfoGAIL, seeds 0-2) and mw-push2 (PUSH_SEEDS="0"), MT10_ITERATIONS=30 for mw-mt10
# (seed 0): about 2.5 hours in all on this machine, one after another.
set -euo pipefail
iters=${1:-120}
out=${2:-runs/metaworld}
push_seeds=${3:-0}
for algo in sgail airl infogail; do
  for seed in 0 1 2; do
    mtirl run --algo "$algo" --suite mw-reach2 --seed "$seed" --iterations "$iters" --set generator.init=none --out "$out"
  done
done
for seed in $push_seeds; do
  mtirl run --algo sgail --suite mw-push2 --seed "$seed" --iterations "${PUSH_ITERATIONS:-$iters}" --set generator.init=none --out "$out"
done
mtirl run --algo sgail --suite mw-mt10 --seed 0 --iterations "${MT10_ITERATIONS:-30}" --set generator.init=none --out "$out"
python results/suite_tables.py "$out" --out results/metaworld \
  --title "Meta-World results, current defaults (positions in decimetres, log pi = -H in the absorbing state)"
