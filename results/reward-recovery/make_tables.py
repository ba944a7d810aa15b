"""Tables and figures of the reward-recovery experiment from its matrix folders.

    python results/reward-recovery/make_tables.py [--runs runs/reward-recovery]

Reads ``<runs>/grid2-demos30`` and ``<runs>/grid2-demos5`` (as run.sh makes them) and writes:

- ``table.md``: per variant the primary measures (EPIC, DARD, value-iteration success on the
  shared dynamics; mean over seeds and both tasks with a 95% stratified-bootstrap CI, rliable),
  the same reward read under the wrong context and task-blind, transfer, and the fixed controls
  as rows of their own; then the robustness table: every method's mean and rank under each
  convention (EPIC and DARD coverage, the absorbing state's value, shared or per-task dynamics);
- ``measures-demos<k>.png``: the primary measures as bars, the controls as lines;
- ``curves-demos<k>.png``: EPIC, DARD and VI success against iteration, per method, beside the
  method's own controls and the fixed ones;
- ``reward-maps.png``: seed 0's learned reward and the values it induces on the shared dynamics,
  beside the true ones.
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
VARIANTS = ("sgail", "sgail-shaped", "airl", "airl-shaped", "gail", "cgail", "infogail",
            "mce-irl", "mce-irl-state")
TASKS = ("bottom_left", "top_right")
PRIMARY = (("reward_epic", "EPIC (0 best)", False), ("reward_dard", "DARD (0 best)", False),
           ("reward_vi_success", "VI success (1 best)", True))
OTHER = (("reward_vi_success_shifted", "VI success, shifted layout"),
         ("policy_success_shifted", "trained policy, shifted layout"),
         ("success_all_starts", "trained policy, every start"))
CONTROLS = (("constant", "constant -1"), ("constant_pos", "constant +1"),
            ("random", "uniform random"), ("other_task", "the other task's true reward"),
            ("true", "the task's own true reward"))
CONVENTIONS = (
    ("reward_epic", "EPIC, reachable (default)", False),
    ("reward_epic__feasible", "EPIC, feasible", False),
    ("reward_epic__all", "EPIC, every triple", False),
    ("reward_dard", "DARD, reachable (default)", False),
    ("reward_dard__feasible", "DARD, feasible", False),
    ("reward_vi_success", "VI, shared, A worth r(A)/(1-g) (default)", True),
    ("reward_vi_success__zero", "VI, shared, A worth 0", True),
    ("reward_vi_success__pertask", "VI, own dynamics, r(A)/(1-g)", True),
    ("reward_vi_success__pertask_zero", "VI, own dynamics, A worth 0", True),
)


def summaries(folder: Path) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for path in sorted(folder.glob("grid2/*/seed*/summary.json")):
        s = json.loads(path.read_text())
        if s.get("status") == "complete":
            s["folder"] = str(path.parent)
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


def scores_of(rs: list[dict], key: str) -> np.ndarray | None:
    if not all(key in r["final"][t] for r in rs for t in TASKS):
        return None
    return np.array([[r["final"][t][key] for t in TASKS] for r in rs])


def main_table(runs: dict[str, list[dict]]) -> tuple[list[str], dict]:
    heads = [label for _, label, _ in PRIMARY]
    lines = ["| variant | seeds | " + " | ".join(heads) + " | EPIC / DARD / VI, wrong context "
             "| EPIC / DARD / VI, task-blind | " + " | ".join(label for _, label in OTHER) + " |",
             "|---|---|" + "---|" * (len(PRIMARY) + 2 + len(OTHER))]
    stats: dict = {}
    for v in VARIANTS:
        rs = runs.get(v, [])
        if not rs:
            continue
        cells = []
        for key, _, _ in PRIMARY:
            s = scores_of(rs, key)
            if s is None:
                cells.append("-")
                continue
            stats[(v, key)] = interval(s)
            mean, lo, hi = stats[(v, key)]
            cells.append(f"{mean:.3f} [{lo:.3f}, {hi:.3f}]")
        for control in ("wrong_context", "task_blind"):
            got = [scores_of(rs, f"{key}__{control}") for key, _, _ in PRIMARY]
            cells.append(" / ".join("-" if g is None else f"{g.mean():.3f}" for g in got))
            for (key, _, _), g in zip(PRIMARY, got):
                if g is not None:
                    stats[(v, f"{key}__{control}")] = (g.mean(), g.mean(), g.mean())
        for key, _ in OTHER:
            s = scores_of(rs, key)
            cells.append("-" if s is None else f"{s.mean():.3f}")
        lines.append(f"| {v} | {len(rs)} | " + " | ".join(cells) + " |")
    first = next(iter(runs.values()))[:1]
    for control, words in CONTROLS:
        got = [scores_of(first, f"{key}__ctl_{control}") for key, _, _ in PRIMARY]
        for (key, _, _), g in zip(PRIMARY, got):
            if g is not None:
                stats[("control", key, control)] = g.mean()
        lines.append(f"| control: {words} | - | " + " | ".join(
            "-" if g is None else f"{g.mean():.3f}" for g in got)
            + " | | |" + " |" * len(OTHER))
    return lines, stats


def robustness_table(runs: dict[str, list[dict]]) -> list[str]:
    """Each method's mean under each convention, and its rank among the methods (1 = best)."""
    variants = [v for v in VARIANTS if v in runs]
    lines = ["| convention | " + " | ".join(variants) + " | controls: -1 / +1 / random / other "
             "task |", "|---|" + "---|" * (len(variants) + 1)]
    first = next(iter(runs.values()))[:1]
    for key, label, higher in CONVENTIONS:
        means = {}
        for v in variants:
            s = scores_of(runs[v], key)
            if s is not None:
                means[v] = float(s.mean())
        order = sorted(means, key=lambda v: -means[v] if higher else means[v])
        rank = {v: order.index(v) + 1 for v in order}
        ctl = [scores_of(first, f"{key}__ctl_{c}") for c in ("constant", "constant_pos",
                                                            "random", "other_task")]
        lines.append(f"| {label} | " + " | ".join(
            f"{means[v]:.3f} ({rank[v]})" if v in means else "-" for v in variants) + " | "
            + " / ".join("-" if c is None else f"{c.mean():.3f}" for c in ctl) + " |")
    return lines


def bars(stats: dict, title: str, path: Path) -> None:
    fig, axes = plt.subplots(1, len(PRIMARY), figsize=(4.6 * len(PRIMARY), 3.9))
    variants = [v for v in VARIANTS if any(k[0] == v for k in stats)]
    colours = plt.get_cmap("tab10")(np.arange(len(variants)) % 10)
    for ax, (key, label, higher) in zip(axes, PRIMARY):
        for i, v in enumerate(variants):
            if (v, key) not in stats:
                continue
            mean, lo, hi = stats[(v, key)]
            ax.bar(i, mean, color=colours[i], yerr=[[mean - lo], [hi - mean]], capsize=3)
            if (v, f"{key}__wrong_context") in stats:
                ax.plot([i - 0.4, i + 0.4], [stats[(v, f"{key}__wrong_context")][0]] * 2,
                        color="black", lw=1.2, ls=":")
        styles = {"constant": "--", "random": "-.", "other_task": ":"}
        for control, ls in styles.items():
            if ("control", key, control) in stats:
                ax.axhline(stats[("control", key, control)], color="grey", ls=ls, lw=1,
                           label=f"control: {dict(CONTROLS)[control]}")
        ax.set_xticks(range(len(variants)), variants, rotation=60, ha="right", fontsize=8)
        ax.set_title(label, fontsize=9)
        # every distance lies between about 0.5 and the controls' 0.71: zoom in on them
        ax.set_ylim((0, 1.05) if higher else (0.4, 0.8))
    axes[-1].legend(fontsize=7, loc="upper right")
    fig.suptitle(title + " (bars: mean over 5 seeds x 2 tasks, whiskers: 95% stratified-bootstrap "
                 "CI; black dotted: the same reward read under the other task's context)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def curves(runs: dict[str, list[dict]], title: str, path: Path) -> None:
    """Per method (rows) EPIC, DARD and VI success (columns) against iteration: the method's own
    (mean over seeds and tasks, band = min to max over seeds), under the wrong context, task-
    blind, and the fixed controls as horizontal lines."""
    from mtirl.record import read_metrics

    variants = [v for v in VARIANTS if v in runs]
    fig, axes = plt.subplots(len(variants), len(PRIMARY), figsize=(4.2 * len(PRIMARY),
                                                                   1.9 * len(variants)),
                             squeeze=False, sharex=True)
    first = runs[variants[0]][:1]
    for row, v in enumerate(variants):
        series = [read_metrics(Path(r["folder"]) / "metrics.jsonl") for r in runs[v]]
        for col, (key, label, higher) in enumerate(PRIMARY):
            ax = axes[row, col]
            for suffix, colour, what in (("", "C0", "learned"),
                                         ("__wrong_context", "C3", "wrong context"),
                                         ("__task_blind", "C2", "task-blind")):
                keys = [f"eval/{t}/{key}{suffix}" for t in TASKS]
                pts = [[(m["iteration"], np.mean([m[k] for k in keys])) for m in rows
                        if all(k in m for k in keys)] for rows in series]
                n = min(len(p) for p in pts)
                if n == 0:
                    continue
                arr = np.array([p[:n] for p in pts])  # [seeds, points, 2]
                its, ys = arr[0, :, 0], arr[:, :, 1]
                ax.plot(its, ys.mean(0), color=colour, lw=1.4 if not suffix else 1.0,
                        label=what)
                if not suffix:
                    ax.fill_between(its, ys.min(0), ys.max(0), color=colour, alpha=0.2)
            for control, ls in (("constant", "--"), ("random", "-."), ("other_task", ":")):
                s = scores_of(first, f"{key}__ctl_{control}")
                if s is not None:
                    ax.axhline(s.mean(), color="grey", ls=ls, lw=0.9,
                               label=f"control: {dict(CONTROLS)[control]}")
            # the distances of every learned reward lie between about 0.5 and the controls' 0.71
            ax.set_ylim((-0.02, 1.02) if higher else (0.45, 0.75))
            ax.grid(alpha=0.3)
            if row == 0:
                ax.set_title(label, fontsize=9)
            if col == 0:
                ax.set_ylabel(v, fontsize=8)
            if row == len(variants) - 1:
                ax.set_xlabel("iteration", fontsize=8)
            ax.tick_params(labelsize=7)
    axes[0, -1].legend(fontsize=6, loc="center right")
    fig.suptitle(title + ": mean over seeds and both tasks (band: the seeds' range), the same "
                 "reward under the other task's context and task-blind, and the fixed controls",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def reward_maps(folder: Path, path: Path) -> None:
    """Seed 0 of every variant: the learned reward per cell (mean over the four moves, on the
    shared dynamics) and the optimal value it induces there, beside the true ones."""
    from mtirl_tasks.grid2 import SIZE, Grid2

    from mtirl.reward_metrics import learned_reward, on_transitions, true_reward
    from mtirl.rewards import load_run
    from mtirl.tabular_solvers import value_iteration

    found = [(v, folder / "grid2" / v / "seed0") for v in VARIANTS]
    found = [(v, p) for v, p in found if (p / "checkpoint.pt").exists()]
    table = Grid2().tabular()
    shared = table.shared_next_state()
    real = ~table.absorbing
    cell = np.argmax(table.obs[real], -1)  # the one-hot index x * 11 + y of each real state
    cols = 1 + len(found)
    fig, axes = plt.subplots(2 * len(TASKS), cols, figsize=(1.9 * cols, 7.8), squeeze=False)
    for col, (name, run) in enumerate([("true reward", None)] + found):
        loaded = load_run(run) if run is not None else None
        for t, task in enumerate(TASKS):
            r = (true_reward(table, t) if loaded is None else
                 learned_reward(loaded.algo, table, t, loaded.assignment))
            r_sa = on_transitions(r, table, t, shared)
            q = value_iteration(r_sa, shared, 0.95)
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
                 "the optimal value it induces on the shared dynamics (gamma 0.95); each map "
                 "scaled on its own, puddles white", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=Path, default=Path("runs/reward-recovery"))
    args = parser.parse_args()
    md = ["# Reward recovery: tables", "",
          "Made by `python results/reward-recovery/make_tables.py` from the matrices of `run.sh`. "
          "Primary measures (shared dynamics: either goal ends the episode; coverage: the "
          "transitions an episode can meet; the absorbing state worth r(A)/(1 - gamma)): mean "
          "over 5 seeds and both tasks, [95% stratified-bootstrap CI] (rliable, 2000 "
          "resamples). Final evaluation of each run (iteration 149). The controls are computed "
          "by the same code on the same table (they do not depend on the run).", ""]
    for demos in (30, 5):
        runs = summaries(args.runs / f"grid2-demos{demos}")
        if not runs:
            continue
        lines, stats = main_table(runs)
        md += [f"## grid2, {demos} demonstrations per task", ""] + lines + [""]
        md += [f"### Robustness: each method's mean (rank) under each convention, {demos} "
               "demonstrations", ""] + robustness_table(runs) + [""]
        bars(stats, f"grid2, {demos} demonstrations per task", HERE / f"measures-demos{demos}.png")
        curves(runs, f"grid2, {demos} demonstrations per task", HERE / f"curves-demos{demos}.png")
    (HERE / "table.md").write_text("\n".join(md) + "\n")
    if (args.runs / "grid2-demos30").exists():
        reward_maps(args.runs / "grid2-demos30", HERE / "reward-maps.png")


if __name__ == "__main__":
    main()
