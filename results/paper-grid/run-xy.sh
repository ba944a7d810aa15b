#!/usr/bin/env bash
# Experiments 1 and 2 again with the authors' network input, (x, y) / 10.
# Usage (from the repository root): bash results/paper-grid/run-xy.sh [JOBS]
set -euo pipefail
jobs=${1:-2}
for exp in exp1-xy exp2-xy; do
  mtirl matrix --file results/paper-grid/$exp.toml --jobs "$jobs" --out runs/paper-grid/$exp
  mtirl report runs/paper-grid/$exp
  mkdir -p results/paper-grid/$exp
  cp runs/paper-grid/$exp/table.md runs/paper-grid/$exp/table.csv runs/paper-grid/$exp/curves.png results/paper-grid/$exp/
done
