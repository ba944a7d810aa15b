"""V(s, c) over the maze and greedy paths, per task, of one trained run (its final checkpoint).

    python results/pointmaze/plot_maps.py RUN_DIR OUT.png [--starts 20]

The value map is the algorithm's V(s, c) on the suite's lattice (the ball at rest), walls grey,
one colour scale per task; the paths are greedy episodes from `starts` random starts (seed 321),
drawn over it in the task's colour, each ending with a dot (filled: success).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from mtirl.rewards import load_run  # noqa: E402
from mtirl.rollout import collect  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--starts", type=int, default=20)
    args = ap.parse_args()
    run = load_run(args.run, need_reward=False)
    suite, algo, spec = run.suite, run.algo, run.suite.spec
    vm, scene = suite.value_map(), suite.scene()
    env = suite.make_env(args.starts, 321)
    positions: list[np.ndarray] = []
    try:
        task = torch.as_tensor(np.asarray(env.task_ids), dtype=torch.int64)
        batch = collect(env, algo.policy(), algo.context(task), horizon=spec.horizon,
                        terminal=run.run_spec.run.terminal, deterministic=True, generator=None,
                        seed=321, positions=positions)
    finally:
        env.close()
    path = np.stack(positions)  # [steps + 1, N, 2]
    x0, y0, x1, y1 = scene.bounds
    fig, axes = plt.subplots(1, spec.n_tasks, figsize=(3.6 * spec.n_tasks, 3.6), squeeze=False)
    for ax, t in zip(axes[0], spec.tasks):
        ctx = algo.context(torch.full((len(vm.obs),), t.index, dtype=torch.int64))
        with torch.no_grad():
            v = algo.value(torch.as_tensor(vm.obs), ctx).numpy().reshape(vm.mask.shape)
        img = np.ma.masked_where(~vm.mask, v)
        cmap = plt.get_cmap("viridis").copy()
        cmap.set_bad((0.6, 0.6, 0.6))
        im = ax.imshow(img, cmap=cmap, extent=(x0, x1, y0, y1), origin="upper")
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03)
        colour = np.asarray(t.color) / 255
        for i in np.flatnonzero((batch.task == t.index).numpy()):
            xy = path[: int(batch.length[i]) + 1, i]
            ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=0.9, alpha=0.8)
            ax.plot(*xy[-1], "o", ms=3.5, color=colour,
                    mfc=colour if bool(batch.success[i]) else "none")
        goal = scene.targets[t.index]
        ax.add_patch(plt.Circle(goal, scene.target_radius, fill=False, color="white", lw=1.2))
        won = int(batch.success[batch.task == t.index].sum())
        ax.set_title(f"{t.name}: V(s, c), {won}/{args.starts} greedy", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"{run.run_spec.algo} on {spec.name}, seed {run.run_spec.seed}, "
                 f"iteration {run.run_spec.run.iterations}", fontsize=10)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)


if __name__ == "__main__":
    main()
