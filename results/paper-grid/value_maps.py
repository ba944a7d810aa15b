"""Value maps V(s, c) of finished grid2 runs, one row per variant, one column per task.

    python results/paper-grid/value_maps.py runs/paper-grid/exp1 results/paper-grid/exp1/value_maps.png \
        --variants sgail-erc infogail infogail-airl-erc --seed 0

For latent-code methods the column shows the code assigned to that task at the final evaluation.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch
from mtirl_tasks.grid2 import GOALS, PUDDLES

from mtirl import registry
from mtirl.api import AlgorithmContext
from mtirl.config import from_dict


def load(run: Path):
    cfg = json.loads((run / "config.json").read_text())
    summary = json.loads((run / "summary.json").read_text())
    suite_cls = registry.load_suite(cfg["suite"])
    suite = suite_cls(from_dict(suite_cls.Config, cfg["suite_config"]))
    cls = registry.load_algorithm(cfg["algo"])
    algo = cls(AlgorithmContext(suite.spec, cfg["seed"], cfg["run"]["iterations"]),
               from_dict(cls.Config, cfg["algorithm"]))
    algo.load_state_dict(torch.load(run / "checkpoint.pt", weights_only=True)["algorithm"])
    return suite, algo, summary


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("matrix", type=Path)
    p.add_argument("out", type=Path)
    p.add_argument("--variants", nargs="+", required=True)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    fig, axes = plt.subplots(len(args.variants), 2, figsize=(7, 3.3 * len(args.variants)),
                             squeeze=False)
    for row, variant in enumerate(args.variants):
        suite, algo, summary = load(args.matrix / "grid2" / variant / f"seed{args.seed}")
        vmap = suite.value_map()
        obs = torch.as_tensor(vmap.obs)
        for col, task in enumerate(suite.spec.tasks):
            if algo.n_codes is None:
                ctx = algo.context(torch.full((len(obs),), task.index))
                what = f"c = {task.name}"
            else:
                code = int(summary["final"][task.name]["code"])
                ctx = algo.code_context(torch.full((len(obs),), code))
                what = f"code {code} (assigned to {task.name})"
            v = algo.value(obs, ctx).numpy().reshape(vmap.mask.shape)
            v = np.where(vmap.mask, v, np.nan)
            ax = axes[row, col]
            im = ax.imshow(v, cmap="viridis", extent=(-0.5, 10.5, -0.5, 10.5))
            for x, y in PUDDLES:
                ax.add_patch(plt.Rectangle((x - 0.5, y - 0.5), 1, 1, color="black"))
            for t, (gx, gy) in zip(suite.spec.tasks, GOALS):
                ax.plot(gx, gy, "*", ms=14, color=np.array(t.color) / 255, mec="white")
            ax.set_title(f"{variant}: {what}", fontsize=9)
            ax.set_xticks([])
            ax.set_yticks([])
            fig.colorbar(im, ax=ax, fraction=0.046)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)


if __name__ == "__main__":
    main()
