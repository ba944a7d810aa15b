"""Success of suites' experts: 40 random starts per task.

    python results/experts.py OUT SUITE [SUITE ...] [--title TITLE]

Each suite at its defaults (horizon, start noise, termination on success); the starts come from
seed 123, which no run uses for its demonstrations (those use demo_seed 0).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from mtirl import registry
from mtirl.rollout import collect


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="the markdown file to write")
    ap.add_argument("suites", nargs="+")
    ap.add_argument("--title", default="Experts")
    args = ap.parse_args()
    lines = [f"# {args.title}: successes from 40 random starts per task", "",
             f"`python results/experts.py {args.out} {' '.join(args.suites)} --title \"{args.title}\"`: "
             "each suite at its defaults (its horizon, success at any step, the episode ends on "
             "success); starts from seed 123.", "",
             "| suite | task | successes | median steps to success | most steps |",
             "|---|---|---:|---:|---:|"]
    for name in args.suites:
        suite = registry.load_suite(name)()
        env = suite.make_env(40, 123)
        try:
            task = torch.as_tensor(env.task_ids, dtype=torch.int64)
            context = torch.nn.functional.one_hot(task, suite.spec.n_tasks).float()
            batch = collect(env, suite.expert(), context, horizon=suite.spec.horizon,
                            terminal="absorbing", deterministic=True, generator=None, seed=123)
        finally:
            env.close()
        for t in suite.spec.tasks:
            mask = batch.task == t.index
            won = batch.length[mask & batch.success]
            lines.append(f"| {name} | {t.name} | {int(batch.success[mask].sum())}/{int(mask.sum())} "
                         f"| {int(won.median()) if len(won) else '-'} "
                         f"| {int(batch.length[mask].max())} |")
            print(lines[-1], flush=True)
    args.out.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
