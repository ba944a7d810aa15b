#!/usr/bin/env bash
# The reward-recovery experiment: grid2 with 30 and with 5 demonstrations per task, 5 seeds,
# nine reward learners (see the .toml files; the measures every 10 iterations, for the curves),
# then retraining on reacher2, maze2 and mw-reach2 from S-GAIL's rewards beside a constant and
# the true reward; then the tables and figures. Finished cells and runs are skipped, so this
# resumes where it stopped.
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-runs/reward-recovery}
for d in 30 5; do
  mtirl matrix --file results/reward-recovery/grid2-demos$d.toml --jobs 2 --out "$out/grid2-demos$d"
done
python results/reward-recovery/retrain.py --out "$out"
python results/reward-recovery/make_tables.py --runs "$out"
