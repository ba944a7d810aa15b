#!/usr/bin/env bash
# Does S-GAIL's learned reward teach angles it never saw? A fresh generator (no demonstrations,
# no discriminator) trained on two held-out angles, 11.25 and 326.25 degrees by default (the
# source's own policy reached 39/40 on both), paid the source run's frozen reward; then the two
# controls (0 on every step; the suite's own reward); one training at a time. Usage (from the
# repository root):
#   bash results/unseen-situations/retrain.sh [SOURCE_RUN] [ITERATIONS] [ANGLES]
set -euo pipefail
src=${1:-runs/unseen/reacher-ring/sgail-k8/seed0}
iterations=${2:-80}
angles=${3:-11.25,326.25}
for reward in learned constant true; do
  mtirl retrain "$src" --iterations "$iterations" --set "suite.angles=$angles" \
    --set suite.held_out=0 --set "reward=$reward"
done
python results/unseen-situations/make_tables.py "$(dirname "$(dirname "$(dirname "$src")")")" \
  results/unseen-situations
