"""Success of Meta-World's scripted experts in the mtirl suites: 40 random starts per task.

    python results/metaworld/experts.py [OUT]      (default: results/metaworld/experts.md)

Each suite at its defaults (horizon 150, start jitter, termination on success); the starts come
from seed 123, which no run uses for its demonstrations (those use demo_seed 0).
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch

from mtirl import registry
from mtirl.rollout import collect

SUITES = ("mw-reach2", "mw-push2", "mw-mt10")


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent / "experts.md"
    lines = ["# Meta-World experts: successes from 40 random starts per task", "",
             "`python results/metaworld/experts.py`: each suite at its defaults (horizon 150, "
             "success at any step, the episode ends on success); starts from seed 123.", "",
             "| suite | task | successes | median steps to success | most steps |",
             "|---|---|---:|---:|---:|"]
    for name in SUITES:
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
    out.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
