#!/usr/bin/env bash
# The Meta-World results, one training at a time (each steps its environments in two worker
# processes, so two trainings side by side would share the same two cores).
# Usage (from the repository root): bash results/metaworld/run.sh [ITERATIONS] [OUT] [PUSH_SEEDS]
# The tables of README.md's "Current defaults" section: ITERATIONS=120 for mw-reach2 (S-GAIL,
# AIRL, InfoGAIL, seeds 0-2); mw-push2 and mw-mt10 were last run with the earlier defaults.
set -euo pipefail
iters=${1:-120}
out=${2:-runs/metaworld}
push_seeds=${3:-}
for algo in sgail airl infogail; do
  for seed in 0 1 2; do
    mtirl run --algo "$algo" --suite mw-reach2 --seed "$seed" --iterations "$iters" --out "$out"
  done
done
for seed in $push_seeds; do
  mtirl run --algo sgail --suite mw-push2 --seed "$seed" --iterations "${PUSH_ITERATIONS:-80}" --out "$out"
done
if [ -n "${MT10_ITERATIONS:-}" ]; then
  mtirl run --algo sgail --suite mw-mt10 --seed 0 --iterations "$MT10_ITERATIONS" --out "$out"
fi
mtirl report "$out"   # rliable table over seeds: $out/table.md, table.csv, curves.png
cp "$out/table.md" results/metaworld/report.md
python results/suite_tables.py "$out" --out results/metaworld --title "Meta-World results"
