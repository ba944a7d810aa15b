"""Tables and figures of the reward-recovery experiment from its matrix folders.

    python results/reward-recovery/make_tables.py [--runs runs/reward-recovery]

Reads ``<runs>/grid2-demos30`` and ``<runs>/grid2-demos5`` (as run.sh makes them), writes
``table.md`` (every measure per variant: mean over seeds and both tasks with a 95% stratified-
bootstrap confidence interval, rliable), ``measures-demos<k>.png`` (the same as bars) and
``reward-maps.png`` (seed 0's learned reward and the values it induces, beside the true ones).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
VARIANTS = ("sgail", "sgail-shaped", "airl", "airl-shaped", "gail", "cgail", "infogail", "mce-irl")
MEASURES = (
    ("reward_epic", "EPIC distance (0 best)", False),
    ("reward_pearson", "Pearson distance (0 best)", False),
    ("reward_vi_success", "reward's VI policy, every start", True),
    ("reward_vi_success_shifted", "reward's VI policy, shifted layout", True),
    ("policy_success_shifted", "trained policy, shifted layout", True),
    ("success_all_starts", "trained policy, every start", True),
)
TASKS = ("bottom_left", "top_right")


def summaries(folder: Path) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for path in sorted(folder.glob("grid2/*/seed*/summary.json")):
        s = json.loads(path.read_text())
        if s.get("status") == "complete":
            out.setdefault(s["label"], []).append(s)
    return out


def interval(scores: np.ndarray) -> tuple[float, float, float]:
    """scores [seeds, tasks] -> mean and its 95% stratified-bootstrap CI (rliable, seeded)."""
    from rliable import library as rly
    from rliable import metrics

    np.random.seed(0)
    point, ci = rly.get_interval_estimates({"x": scores}, lambda x: np.array(
        [metrics.aggregate_mean(x)]), reps=2000)
    return float(point["x"][0]), float(ci["x"][0, 0]), float(ci["x"][1, 0])


def table(runs: dict[str, list[dict]]) -> tuple[list[str], dict]:
    lines = ["| variant | seeds | " + " | ".join(m[1] for m in MEASURES) + " |",
             "|---|---|" + "---|" * len(MEASURES)]
    stats: dict = {}
    for v in VARIANTS:
        rs = runs.get(v, [])
        if not rs:
            continue
        cells = []
        for key, _, _ in MEASURES:
            if not all(key in r["final"][t] for r in rs for t in TASKS):
                cells.append("-")
                continue
            scores = np.array([[r["final"][t][key] for t in TASKS] for r in rs])
            mean, lo, hi = interval(scores)
            stats[(v, key)] = (mean, lo, hi)
            cells.append(f"{mean:.3f} [{lo:.3f}, {hi:.3f}]")
        lines.append(f"| {v} | {len(rs)} | " + " | ".join(cells) + " |")
    return lines, stats


def bars(stats: dict, title: str, path: Path) -> None:
    fig, axes = plt.subplots(1, len(MEASURES), figsize=(3.1 * len(MEASURES), 3.6), sharey=False)
    variants = [v for v in VARIANTS if any(k[0] == v for k in stats)]
    colours = plt.get_cmap("tab10")(np.arange(len(variants)))
    for ax, (key, label, _) in zip(axes, MEASURES):
        for i, v in enumerate(variants):
            if (v, key) not in stats:
                continue
            mean, lo, hi = stats[(v, key)]
            ax.bar(i, mean, color=colours[i], yerr=[[mean - lo], [hi - mean]], capsize=3)
        ax.set_xticks(range(len(variants)), variants, rotation=60, ha="right", fontsize=8)
        ax.set_title(label, fontsize=9)
        ax.set_ylim(0, 1.05)
    fig.suptitle(title + "  (bars: mean over 5 seeds x 2 tasks; whiskers: 95% stratified-"
                 "bootstrap CI)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def reward_maps(folder: Path, path: Path) -> None:
    """Seed 0 of every variant: the learned reward per cell (mean over the four moves, on the
    task's own transitions) and the optimal value it induces, beside the true ones."""
    from mtirl_tasks.grid2 import SIZE, Grid2

    from mtirl.reward_metrics import learned_reward, on_transitions, true_reward
    from mtirl.rewards import load_run
    from mtirl.tabular_solvers import value_iteration

    found = [(v, folder / "grid2" / v / "seed0") for v in VARIANTS]
    found = [(v, p) for v, p in found if (p / "checkpoint.pt").exists()]
    table = Grid2().tabular()
    real = ~table.absorbing
    cell = np.argmax(table.obs[real], -1)  # the one-hot index x * 11 + y of each real state
    cols = 1 + len(found)
    fig, axes = plt.subplots(2 * len(TASKS), cols, figsize=(1.9 * cols, 7.8), squeeze=False)
    for col, (name, run) in enumerate([("true reward", None)] + found):
        loaded = load_run(run) if run is not None else None
        for t, task in enumerate(TASKS):
            r = (true_reward(table, t) if loaded is None else
                 learned_reward(loaded.algo, table, t, loaded.assignment))
            r_sa = on_transitions(r, table, t)
            q = value_iteration(r_sa, table.next_state[t], 0.95)
            for row, (values, what) in enumerate(((r_sa.mean(-1), "r(s)"), (q.max(-1), "V*(s)"))):
                img = np.full((SIZE, SIZE), np.nan)
                img[SIZE - 1 - cell % SIZE, cell // SIZE] = values[real]  # y up
                ax = axes[2 * t + row, col]
                ax.imshow(img, cmap="viridis")
                ax.set_xticks([])
                ax.set_yticks([])
                if col == 0:
                    ax.set_ylabel(f"{task}\n{what}", fontsize=8)
                if t == 0 and row == 0:
                    ax.set_title(name, fontsize=8)
    fig.suptitle("grid2, 30 demonstrations, seed 0: learned reward per cell (mean over moves) and "
                 "the optimal value it induces (gamma 0.95); each map scaled on its own, "
                 "puddles white", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=Path, default=Path("runs/reward-recovery"))
    args = parser.parse_args()
    md = ["# Reward recovery: tables", "",
          "Made by `python results/reward-recovery/make_tables.py` from the matrices of `run.sh`. "
          "Each cell: mean over 5 seeds and both tasks, [95% stratified-bootstrap CI] (rliable, "
          "2000 resamples). Final evaluation of each run (iteration 149).", ""]
    for demos in (30, 5):
        runs = summaries(args.runs / f"grid2-demos{demos}")
        if not runs:
            continue
        lines, stats = table(runs)
        md += [f"## grid2, {demos} demonstrations per task", ""] + lines + [""]
        bars(stats, f"grid2, {demos} demonstrations per task", HERE / f"measures-demos{demos}.png")
    (HERE / "table.md").write_text("\n".join(md) + "\n")
    if (args.runs / "grid2-demos30").exists():
        reward_maps(args.runs / "grid2-demos30", HERE / "reward-maps.png")


if __name__ == "__main__":
    main()
