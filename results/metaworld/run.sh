#!/usr/bin/env bash
# The Meta-World results, one training at a time (each steps its environments in two worker
# processes, so two trainings side by side would share the same two cores).
# Usage (from the repository root): bash results/metaworld/run.sh [ITERATIONS] [OUT] [PUSH_SEEDS]
set -euo pipefail
iters=${1:-80}
out=${2:-runs/metaworld}
push_seeds=${3:-0}
for seed in 0 1 2; do
  mtirl run --algo sgail --suite mw-reach2 --seed "$seed" --iterations "$iters" --out "$out"
done
for seed in $push_seeds; do
  mtirl run --algo sgail --suite mw-push2 --seed "$seed" --iterations "$iters" --out "$out"
done
mtirl run --algo sgail --suite mw-mt10 --seed 0 --iterations "${MT10_ITERATIONS:-60}" --out "$out"
for algo in airl infogail; do
  for seed in 0 1 2; do
    mtirl run --algo "$algo" --suite mw-reach2 --seed "$seed" --iterations "$iters" --out "$out"
  done
done
mtirl report "$out"   # rliable table over seeds: $out/table.md, table.csv, curves.png
cp "$out/table.md" results/metaworld/report.md
python results/suite_tables.py "$out" --out results/metaworld --title "Meta-World results"
