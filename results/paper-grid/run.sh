#!/usr/bin/env bash
# Re-run the paper's grid experiments and copy their tables and curves here.
# Usage (from the repository root): bash results/paper-grid/run.sh [JOBS]
set -euo pipefail
jobs=${1:-2}
for exp in exp1 exp2 exp3; do
  mtirl matrix --file results/paper-grid/$exp.toml --jobs "$jobs" --out runs/paper-grid/$exp
  mtirl report runs/paper-grid/$exp
  mkdir -p results/paper-grid/$exp
  cp runs/paper-grid/$exp/table.md runs/paper-grid/$exp/table.csv runs/paper-grid/$exp/curves.png results/paper-grid/$exp/
done
