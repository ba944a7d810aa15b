#!/usr/bin/env bash
# The warm start on the Meta-World suites, one training at a time, then the tables: S-GAIL warm
# (generator.init=bc, the suites' default now; named here so the command means the same under
# any default) 3 seeds per suite, its cold start for the diagnosis, and behaviour cloning beside
# it. About 25 minutes on this machine.
# Usage (from the repository root): bash results/metaworld/warm-start.sh [OUT]
set -euo pipefail
out=${1:-runs/hard}
for seed in 0 1 2; do
  mtirl run --algo sgail --suite mw-reach2 --seed "$seed" --iterations 50 --set generator.init=bc --out "$out/warm"
  mtirl run --algo sgail --suite mw-push2 --seed "$seed" --iterations 50 --set generator.init=bc --out "$out/warm"
  mtirl run --algo sgail --suite mw-mt10 --seed "$seed" --iterations 30 --set generator.init=bc --out "$out/warm"
done
mtirl run --algo sgail --suite mw-push2 --seed 0 --iterations 20 --set generator.init=none --out "$out/cold"
mtirl run --algo sgail --suite mw-mt10 --seed 0 --iterations 10 --set generator.init=none --set run.eval_every=5 --out "$out/cold"
mtirl run --algo bc --suite mw-push2 --seed 0 --iterations 40 --set steps_per_iteration=50 --out "$out/bc"
mtirl run --algo bc --suite mw-mt10 --seed 0 --iterations 40 --set steps_per_iteration=50 --out "$out/bc"
python results/metaworld/diagnose.py "$out/cold/mw-push2/sgail/seed0" "$out/warm/mw-push2/sgail/seed0"
python results/metaworld/diagnose.py "$out/cold/mw-mt10/sgail/seed0" "$out/warm/mw-mt10/sgail/seed0"
mkdir -p "$out/tables-mw"
for kind in warm cold bc; do
  mkdir -p "$out/tables-mw/$kind"
  for suite in mw-reach2 mw-push2 mw-mt10; do
    [ -d "$out/$kind/$suite" ] && ln -sfn "$(realpath "$out/$kind/$suite")" "$out/tables-mw/$kind/$suite"
  done
done
python results/suite_tables.py "$out/tables-mw/warm" "$out/tables-mw/cold" "$out/tables-mw/bc" \
  --out results/metaworld/warm-start --title "Meta-World: the warm start (generator.init=bc), its cold start and behaviour cloning"
