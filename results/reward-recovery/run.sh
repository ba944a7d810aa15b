#!/usr/bin/env bash
# The reward-recovery experiment: grid2 with 30 and with 5 demonstrations per task, 5 seeds,
# eight reward learners (see the .toml files), then reacher2 retraining from S-GAIL's rewards;
# then the tables and figures. Finished cells are skipped, so this resumes where it stopped.
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-runs/reward-recovery}
for d in 30 5; do
  mtirl matrix --file results/reward-recovery/grid2-demos$d.toml --jobs 2 --out "$out/grid2-demos$d"
done
python results/reward-recovery/reacher2_retrain.py --out "$out/reacher2"
python results/reward-recovery/make_tables.py --runs "$out"
