"""Retraining from the learned reward on reacher2, which has no table: S-GAIL and shaped S-GAIL
are trained (5 seeds), their rewards frozen, and a fresh generator trained on each reward alone
(``mtirl retrain``); true success of both, per target.

    python results/reward-recovery/reacher2_retrain.py [--out runs/reward-recovery/reacher2]

Writes ``reacher2-retrain.md`` and ``reacher2-retrain.json`` beside this file. Runs that are
finished are not run again.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ITERATIONS = 100
"""Iterations of the source runs and of the retraining (the source reaches 38/40 by about 50)."""
SEEDS = range(5)
VARIANTS = {"sgail": [], "sgail-shaped": ["--set", "reward_form=shaped"]}


def mtirl(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "mtirl.cli", *args], check=True,
                   stdout=subprocess.DEVNULL)


def source(out: Path, variant: str, seed: int) -> Path:
    return out / variant / "reacher2" / "sgail" / f"seed{seed}"


def one(out: Path, variant: str, seed: int) -> dict:
    src = source(out, variant, seed)
    if not (src / "summary.json").exists() or json.loads(
            (src / "summary.json").read_text()).get("status") != "complete":
        mtirl("run", "--algo", "sgail", "--suite", "reacher2", "--seed", str(seed),
              "--iterations", str(ITERATIONS), "--out", str(out / variant), "--force",
              *VARIANTS[variant])
    dst = src / "retrain" / "reacher2" / "seed0"
    if not (dst / "summary.json").exists() or json.loads(
            (dst / "summary.json").read_text()).get("status") != "complete":
        mtirl("retrain", str(src), "--iterations", str(ITERATIONS), "--force")
    a = json.loads((src / "summary.json").read_text())
    b = json.loads((dst / "summary.json").read_text())
    return {"variant": variant, "seed": seed,
            "source": {t: v["success"] for t, v in a["final"].items()},
            "retrained": {t: v["success"] for t, v in b["final"].items()}}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", type=Path, default=Path("runs/reward-recovery/reacher2"))
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    jobs = [(v, s) for v in VARIANTS for s in SEEDS]
    with cf.ThreadPoolExecutor(args.jobs) as pool:  # each job is its own mtirl process
        results = list(pool.map(lambda j: one(args.out, *j), jobs))
    md = ["# reacher2: a fresh generator trained on the frozen learned reward", "",
          f"Made by `python results/reward-recovery/reacher2_retrain.py`. Source runs: `mtirl run "
          f"--algo sgail --suite reacher2 --iterations {ITERATIONS}` (shaped: `--set "
          f"reward_form=shaped`), seeds 0-4; retraining: `mtirl retrain RUN --iterations "
          f"{ITERATIONS}` (a new policy and value function, the run's generator settings, the "
          "reward alone: f for S-GAIL, g for the shaped form). Greedy success out of 40 random "
          "starts per target, final evaluation.", "",
          "| variant | target | source policy: mean (per seed) | retrained on the reward: mean "
          "(per seed) |", "|---|---|---|---|"]
    for v in VARIANTS:
        rs = [r for r in results if r["variant"] == v]
        for t in rs[0]["source"]:
            src = np.array([r["source"][t] for r in rs])
            ret = np.array([r["retrained"][t] for r in rs])
            md.append(f"| {v} | {t} | {src.mean():.3f} ({' '.join(f'{x:.2f}' for x in src)}) | "
                      f"{ret.mean():.3f} ({' '.join(f'{x:.2f}' for x in ret)}) |")
    (HERE / "reacher2-retrain.md").write_text("\n".join(md) + "\n")
    (HERE / "reacher2-retrain.json").write_text(json.dumps(results, indent=2) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
