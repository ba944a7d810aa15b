"""Tables and curves of a results folder's runs (Meta-World, PointMaze), from the run folders
its ``run.sh`` writes.

    python results/suite_tables.py RUNS [RUNS ...] --out OUT [--title TITLE]

Writes ``table.md`` (per suite, algorithm and seed: final greedy successes per task out of 40,
the best evaluation, the first evaluation at the bar and the first of 3 in a row there, wall
time) and ``curves-<suite>.png`` (greedy success per task against iteration, every seed).
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from mtirl.evaluation import reaches  # noqa: E402

ORDER = ("bc", "sgail", "sgail-warm", "airl", "airl-warm", "infogail", "cgail")
SUITE_ORDER = ("mw-reach2", "mw-push2", "mw-mt10", "maze2", "maze4")


def label_of(run: Path, summary: dict) -> str:
    """The run's label, with ``-warm`` for a warm start (``generator.init=bc``) and
    ``-demos<N>`` where its demonstrations per task are not the default 30."""
    config = json.loads((run / "config.json").read_text())
    label = summary["label"]
    if config["algorithm"].get("generator", {}).get("init") == "bc" and "warm" not in label:
        label += "-warm"
    demos = config["run"]["demos"]
    if demos != 30 and "demos" not in label:
        label += f"-demos{demos}"
    return label


def runs(folder: Path) -> dict[str, dict[str, list[Path]]]:
    """suite -> algorithm -> run folders (complete runs only)."""
    out: dict[str, dict[str, list[Path]]] = {}
    for path in sorted(folder.glob("*/*/seed*/summary.json")):
        s = json.loads(path.read_text())
        if s.get("status") == "complete":
            label = label_of(path.parent, s)
            out.setdefault(s["suite"], {}).setdefault(label, []).append(path.parent)
    return out


def evaluations(run: Path) -> list[dict]:
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    return [r for r in rows if any(k.startswith("eval/") and k.endswith("/success") for k in r)]


def tasks_of(row: dict) -> list[str]:
    return [k.split("/")[1] for k in row if k.startswith("eval/") and k.endswith("/success")]


def bar_points(run: Path, summary: dict, tasks: list[str]) -> tuple[dict | None, dict | None]:
    """The first evaluation with every task at the bar, and the first of `bar_hold` in a row,
    recomputed from metrics.jsonl with :func:`mtirl.evaluation.reaches` (runs made before its
    float32 tolerance counted 38/40 as below a bar of 0.95)."""
    wall = {r["iteration"]: r["wall_time"] for r in
            (json.loads(line) for line in (run / "timing.jsonl").read_text().splitlines())}
    first = held = None
    streak: list[dict] = []
    for r in evaluations(run):
        point = {"iteration": r["iteration"], "env_steps": r["env_steps"],
                 "wall_time": wall[r["iteration"]]}
        if all(reaches(r[f"eval/{t}/success"], summary["success_bar"]) for t in tasks):
            first = first or point
            streak.append(point)
            if held is None and len(streak) >= summary["bar_hold"]:
                held = streak[0]
        else:
            streak = []
    return first, held


def fmt_point(p: dict | None) -> str:
    if not p:
        return "-"
    return f"{p['iteration']} ({p['env_steps']:,} steps, {p['wall_time']:.0f} s)"


def table(suite: str, by_algo: dict[str, list[Path]]) -> list[str]:
    lines = [f"## {suite}", ""]
    first = evaluations(next(iter(by_algo.values()))[0])[-1]
    tasks = tasks_of(first)
    trials = json.loads((next(iter(by_algo.values()))[0] / "summary.json").read_text())["eval_trials"]
    if len(tasks) > 2:
        return lines + many_tasks_table(by_algo, tasks, trials)
    lines += ["| algorithm | seed | final " + " / ".join(tasks) + " | best evaluation (iteration) "
              "| first at the bar | held 3 evaluations from | iterations | env steps | wall (s) |",
              "|---|---:|---|---|---|---|---:|---:|---:|"]
    walls: dict[str, list[float]] = {}
    for algo in sorted(by_algo, key=lambda a: ORDER.index(a) if a in ORDER else 99):
        for run in by_algo[algo]:
            s = json.loads((run / "summary.json").read_text())
            ev = evaluations(run)
            final = " / ".join(f"{round(ev[-1][f'eval/{t}/success'] * trials)}/{trials}" for t in tasks)
            best = max(ev, key=lambda r: min(r[f"eval/{t}/success"] for t in tasks))
            best_txt = (" / ".join(f"{round(best[f'eval/{t}/success'] * trials)}" for t in tasks)
                        + f" ({best['iteration']})")
            first, held = bar_points(run, s, tasks)
            lines.append(f"| {algo} | {s['seed']} | {final} | {best_txt} | {fmt_point(first)} "
                         f"| {fmt_point(held)} | {s['iterations']} | {s['env_steps']:,} "
                         f"| {s['wall_time']:.0f} |")
            walls.setdefault(algo, []).append(s["wall_time"])
    lines += ["", "Median wall time per run: " + ", ".join(
        f"{a} {statistics.median(w):.0f} s" for a, w in walls.items()) + ".", ""]
    return lines


def many_tasks_table(by_algo: dict[str, list[Path]], tasks: list[str], trials: int) -> list[str]:
    lines = ["| algorithm | seed | task | final greedy | final sampled | best greedy (iteration) "
             "| final distance to goal (suite units: m on Meta-World, cells on PointMaze) |",
             "|---|---:|---|---:|---:|---|---:|"]
    for algo in sorted(by_algo, key=lambda a: ORDER.index(a) if a in ORDER else 99):
        for run in by_algo[algo]:
            s = json.loads((run / "summary.json").read_text())
            ev = evaluations(run)
            for t in tasks:
                best = max(ev, key=lambda r: r[f"eval/{t}/success"])
                lines.append(f"| {algo} | {s['seed']} | {t} | "
                             f"{round(ev[-1][f'eval/{t}/success'] * trials)}/{trials} | "
                             f"{round(ev[-1][f'eval/{t}/success_sampled'] * trials)}/{trials} | "
                             f"{round(best[f'eval/{t}/success'] * trials)}/{trials} "
                             f"({best['iteration']}) | {ev[-1][f'eval/{t}/final_distance']:.3f} |")
            good = sum(round(ev[-1][f"eval/{t}/success"] * trials) >= 0.9 * trials for t in tasks)
            lines.append(f"| {algo} | {s['seed']} | **all** | **{good}/{len(tasks)} tasks at "
                         f">= {0.9 * trials:.0f}/{trials}**; {s['iterations']} iterations, "
                         f"{s['env_steps']:,} env steps, {s['wall_time']:.0f} s | | | |")
    return lines + [""]


def curves(suite: str, by_algo: dict[str, list[Path]], out: Path) -> None:
    algos = sorted(by_algo, key=lambda a: ORDER.index(a) if a in ORDER else 99)
    tasks = tasks_of(evaluations(by_algo[algos[0]][0])[-1])
    fig, axes = plt.subplots(1, len(algos), figsize=(5 * len(algos), 3.6), squeeze=False,
                             sharey=True)
    cmap = plt.get_cmap("tab10")
    for ax, algo in zip(axes[0], algos):
        for run in by_algo[algo]:
            ev = evaluations(run)
            seed = json.loads((run / "summary.json").read_text())["seed"]
            for i, t in enumerate(tasks):
                ax.plot([r["iteration"] for r in ev], [r[f"eval/{t}/success"] for r in ev],
                        color=cmap(i), alpha=0.8, lw=1.2, ls=("-", "--", ":")[seed % 3],
                        label=f"{t}, seed {seed}" if len(tasks) <= 2 or seed == 0 else None)
        ax.axhline(0.95, color="grey", lw=0.8, ls=":")
        ax.set_title(f"{algo} on {suite}")
        ax.set_xlabel("iteration")
        ax.set_ylim(-0.02, 1.02)
    axes[0][0].set_ylabel("greedy success (40 random starts)")
    axes[0][-1].legend(fontsize=7, loc="lower right", ncol=2 if len(tasks) > 2 else 1)
    fig.tight_layout()
    fig.savefig(out / f"curves-{suite}.png", dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+", help="the folders run.sh trained into")
    ap.add_argument("--out", type=Path, required=True, help="where table.md and "
                    "curves-<suite>.png go")
    ap.add_argument("--title", default="Results")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    found: dict[str, dict[str, list[Path]]] = {}
    for folder in args.runs:
        for suite, by_algo in runs(folder).items():
            for algo, paths in by_algo.items():
                found.setdefault(suite, {}).setdefault(algo, []).extend(paths)
    if not found:
        raise SystemExit(f"no complete runs under {' '.join(map(str, args.runs))}")
    lines = [f"# {args.title}", "",
             f"From `python results/suite_tables.py {' '.join(map(str, args.runs))} --out {args.out} "
             f"--title \"{args.title}\"`; "
             "greedy evaluation on 40 random starts per task; the bar is 38/40 on every task.", ""]
    for suite in sorted(found, key=lambda s: SUITE_ORDER.index(s) if s in SUITE_ORDER else 99):
        lines += table(suite, found[suite])
        curves(suite, found[suite], args.out)
    (args.out / "table.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
