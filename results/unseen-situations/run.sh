#!/usr/bin/env bash
# reacher-ring: success on 16 held-out target angles against the number of training angles K,
# for S-GAIL, cGAIL and BC, and S-GAIL and BC with K = 8 on a 90-degree arc (extrapolation), 3
# seeds each, one training at a time; then maze-goals; then the tables and the plots.
# Usage (from the repository root): bash results/unseen-situations/run.sh [OUT]
set -euo pipefail
out=${1:-runs/unseen}
mtirl matrix --file results/unseen-situations/unseen.toml --suites reacher-ring \
  --iterations 100 --jobs 1 --out "$out"
# the second family: maze-goals, S-GAIL and BC
mtirl matrix --file results/unseen-situations/maze-goals.toml --suites maze-goals \
  --iterations 20 --jobs 1 --out "$out"
python results/unseen-situations/make_tables.py "$out" results/unseen-situations
