"""Where a reacher-ring run misses: greedy success on each training and held-out angle, split by
the shoulder angle the episode started from (30-degree sectors), beside the expert's.

    python results/unseen-situations/start_sectors.py RUN_DIR [RUN_DIR ...] [--starts 100]

Each RUN_DIR is a finished reacher-ring run (``mtirl run`` or ``mtirl matrix``); its policy is
rebuilt from ``checkpoint.pt`` and rolled out greedily from `starts` random starts per angle (the
same starts for the policy and the expert). Prints one markdown table per run.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from mtirl.rewards import load_run
from mtirl.rollout import collect

SECTORS = np.arange(-180, 181, 30)
"""Edges (degrees) of the start sectors (reacher2 starts the shoulder in [-172, 74.5] degrees, so
its runs have no starts in the last three; ``-`` marks a sector without starts)."""


def sectors(run_dir: str, starts: int, seed: int) -> list[str]:
    run = load_run(run_dir, need_reward=False)
    suite, algo = run.suite, run.algo
    if run.run_spec.suite != "reacher-ring":
        raise SystemExit(f"error: {run_dir} is a {run.run_spec.suite} run, not reacher-ring")
    lo, hi = SECTORS[:-1], SECTORS[1:]
    lines = [f"{run_dir} (iteration {run.iteration}), {starts} starts per angle", "",
             "| angle | who | all | " + " | ".join(f"[{a}, {b})" for a, b in zip(lo, hi)) + " |",
             "|---|---|---:|" + "---:|" * len(lo)]
    for env, tasks in ((suite.make_env(starts, seed), suite.spec.tasks),
                       (suite.make_held_out_env(starts, seed), suite.spec.held_out)):
        task = torch.as_tensor(np.asarray(env.task_ids), dtype=torch.int64)
        obs, _ = env.reset(seed=seed)
        q1 = np.degrees(np.arctan2(obs[:, 2], obs[:, 0]))
        success = {}
        for who, policy in (("policy", algo.policy()), ("expert", suite.expert())):
            batch = collect(env, policy, algo.context(task), horizon=suite.spec.horizon,
                            terminal=run.run_spec.run.terminal, deterministic=True,
                            generator=torch.Generator().manual_seed(0), seed=seed)
            success[who] = batch.success.numpy()
        env.close()
        for t in tasks:
            mask = task.numpy() == t.index
            for who in ("policy", "expert"):
                s, q = success[who][mask], q1[mask]
                cells = []
                for a, b in zip(lo, hi):
                    inside = (q >= a) & (q < b)
                    cells.append(f"{s[inside].mean():.2f}" if inside.any() else "-")
                lines.append(f"| {t.name} | {who} | {s.mean():.2f} | " + " | ".join(cells) + " |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--starts", type=int, default=100, help="random starts per angle")
    parser.add_argument("--seed", type=int, default=777, help="the starts' seed")
    args = parser.parse_args()
    for run_dir in args.runs:
        print("\n".join(sectors(run_dir, args.starts, args.seed)) + "\n", flush=True)


if __name__ == "__main__":
    main()
