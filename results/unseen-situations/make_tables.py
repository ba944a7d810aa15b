"""Held-out target angles on reacher-ring and held-out goal cells on maze-goals, from the run
folders results/unseen-situations/run.sh (and retrain.sh) fill.

    python results/unseen-situations/make_tables.py RUNS OUT

Writes ``OUT/table.md``: per method, number of training angles K (the label ``<method>-k<K>``)
and seed, the final greedy success on the training tasks and on the held-out tasks (mean over
tasks, and the held-out task count at or above 36/40), with the median over seeds of each held-out
angle, and the retrains on held-out angles (retrain.sh) against their controls;
``OUT/polar-<method>-k<K>.png``: the median over seeds of each held-out angle's greedy
success against the angle (a polar plot, radius = success), the training angles marked; and
``OUT/maze-goals.md`` with one goal-cell map per method (``OUT/maze-goals-<method>.png``). Each
family's files are written only when RUNS holds complete runs of it, so the two can be re-run
apart.
"""

from __future__ import annotations

import json
import re
import statistics
import sys
from collections.abc import Iterator
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

NAME = re.compile(r"(?P<method>.+?)-k(?P<k>\d+)(?:-arc(?P<arc>\d+))?$")
BAR = 36 / 40


def angle(task: str) -> float:
    """``h011`` -> 11 (degrees, as named; the exact angle is (i + 1/2) 360/16)."""
    return float(task[1:])


def complete_runs(runs: Path, suite: str) -> Iterator[tuple[dict, Path]]:
    """The summaries of the complete training runs of `suite` under `runs` (retrains, which name
    a source, are left to retrains()), with their folders."""
    for path in sorted(runs.glob("**/summary.json")):
        s = json.loads(path.read_text())
        if s.get("status") == "complete" and s.get("suite") == suite and "source" not in s:
            yield s, path.parent


def entry(s: dict) -> dict:
    """What the tables read from one run's summary."""
    return {"seed": s["seed"], "train": {n: f["success"] for n, f in s["final"].items()},
            "held": {n: f["success"] for n, f in s["held_out"].items()},
            "first_bar": (s.get("first_bar") or {}).get("iteration"),
            "iterations": s["iterations"], "wall": s["wall_time"]}


def collect(runs: Path) -> dict[tuple[str, int, float], list[dict]]:
    """The complete reacher-ring runs under `runs`, by (method, K, arc) from their label."""
    found: dict[tuple[str, int, float], list[dict]] = {}
    for s, folder in complete_runs(runs, "reacher-ring"):
        m = NAME.match(s.get("label", ""))
        if m is None:
            continue
        config = json.loads((folder / "config.json").read_text())
        arc = float(config.get("suite_config", {}).get("arc", 360.0))
        found.setdefault((m["method"], int(m["k"]), arc), []).append(entry(s) | {
            "held_final_distance": {n: f.get("final_distance") for n, f in s["held_out"].items()},
            "arc": arc})
    return found


def maze_runs(runs: Path) -> dict[str, list[dict]]:
    """The complete maze-goals runs under `runs`, by label (the matrix variant)."""
    found: dict[str, list[dict]] = {}
    for s, _ in complete_runs(runs, "maze-goals"):
        found.setdefault(s.get("label") or s["algo"], []).append(entry(s))
    return found


def maze_map(method: str, entries: list[dict], out: Path) -> Path:
    """The Medium maze, each goal cell coloured by its median greedy success over seeds (the
    training cells' and the held-out ones', marked), walls dark."""
    from mtirl_tasks.pointmaze import LAYOUTS

    walls = LAYOUTS["maze-goals"].walls
    grid = np.full(walls.shape, np.nan)
    fig, ax = plt.subplots(figsize=(4.6, 4.4))
    for kind in ("train", "held"):
        for n in entries[0][kind]:
            r, c = int(n[1]), int(n[2])
            grid[r, c] = statistics.median(e[kind][n] for e in entries)
    im = ax.imshow(np.ma.masked_invalid(grid), cmap="viridis", vmin=0, vmax=1)
    ax.imshow(np.ma.masked_where(~walls, walls), cmap="Greys", vmin=0, vmax=1.4)
    for kind in ("train", "held"):
        for n in entries[0][kind]:
            r, c = int(n[1]), int(n[2])
            ax.text(c, r, f"{'T' if kind == 'train' else 'H'}\n{round(40 * grid[r, c])}",
                    ha="center", va="center", fontsize=7,
                    color="white" if grid[r, c] < 0.6 else "black")
    ax.text(3, 3, "start", ha="center", va="center", fontsize=7, color="black")
    ax.set_xticks([])
    ax.set_yticks([])
    seeds = f"{len(entries)} seed{'s' * (len(entries) > 1)}"
    ax.set_title(f"maze-goals, {method}: greedy success of each goal cell\n(T training, H held "
                 f"out; median of {seeds}, out of 40)", fontsize=9)
    fig.colorbar(im, ax=ax, fraction=0.046)
    fig.tight_layout()
    path = out / f"maze-goals-{method}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def retrains(runs: Path) -> list[dict]:
    """The complete reacher-ring retrains under `runs` (``mtirl retrain``'s summaries)."""
    found = []
    for path in sorted(runs.glob("**/retrain/**/summary.json")):
        s = json.loads(path.read_text())
        if s.get("status") != "complete" or s.get("suite") != "reacher-ring" or "source" not in s:
            continue
        config = json.loads((path.parent / "config.json").read_text())
        source = json.loads((Path(s["source"]) / "summary.json").read_text())
        found.append({"source": source.get("label") or source["algo"], "source_seed": source["seed"],
                      "reward": config["algorithm"]["reward"], "seed": s["seed"],
                      "final": {n: f["success"] for n, f in s["final"].items()},
                      "first_bar": (s.get("first_bar") or {}).get("iteration"),
                      "iterations": s["iterations"], "wall": s["wall_time"]})
    return found


def polar(method: str, k: int, arc: float, entries: list[dict], out: Path) -> Path:
    names = sorted(entries[0]["held"], key=angle)
    median = [statistics.median(e["held"][n] for e in entries) for n in names]
    theta = np.deg2rad([(i + 0.5) * 360 / len(names) for i in range(len(names))])
    fig = plt.figure(figsize=(4.6, 4.6))
    ax = fig.add_subplot(projection="polar")
    seeds = f"{len(entries)} seed{'s' * (len(entries) > 1)}"
    ax.plot(np.append(theta, theta[:1]), np.append(median, median[:1]), "o-", color="tab:blue",
            label=f"held-out angles (median of {seeds})")
    train = sorted(entries[0]["train"], key=angle)
    ax.plot(np.deg2rad([angle(n) for n in train]),
            [statistics.median(e["train"][n] for e in entries) for n in train], "k^",
            label="training angles (their success)")
    ax.plot(np.linspace(0, 2 * np.pi, 200), np.full(200, BAR), ":", color="grey",
            label="36/40")
    ax.set_ylim(0, 1.05)
    arc_text = "" if arc >= 360 else f", training arc {arc:g} degrees"
    ax.set_title(f"reacher-ring, {method}, K = {k}{arc_text}: greedy success", fontsize=10)
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, -0.32), fontsize=8, frameon=False)
    fig.tight_layout()
    path = out / f"polar-{method}-k{k}{'' if arc >= 360 else f'-arc{arc:g}'}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def held_at_bar(e: dict) -> int:
    """How many of a run's held-out tasks reached 36/40."""
    return sum(v >= BAR - 1e-6 for v in e["held"].values())


def run_cells(e: dict) -> str:
    """One run's table cells after its labels: training and held-out means, held-out tasks at
    36/40, the first bar, iterations and wall time."""
    held = list(e["held"].values())
    first = e["first_bar"] if e["first_bar"] is not None else "-"
    return (f"{statistics.mean(e['train'].values()):.2f} | {statistics.mean(held):.2f} | "
            f"{held_at_bar(e)}/{len(held)} | {first} | {e['iterations']} | {e['wall']:.0f}")


def against_k(found: dict[tuple[str, int, float], list[dict]], out: Path) -> list[str]:
    """Success against K on the whole circle: per method and K the median over seeds of the
    held-out mean and of the held-out angles at 36/40 (table lines; the figure written)."""
    whole = {key: e for key, e in found.items() if key[2] >= 360}
    methods = sorted({m for m, _, _ in whole})
    ks = sorted({k for _, k, _ in whole})
    lines = ["### Success against the number of training angles K (whole circle)", "",
             "Median over seeds (min-max in brackets) of the held-out mean greedy success and of "
             "the number of the 16 held-out angles at 36/40 or more; the training tasks' mean "
             "beside them.", "",
             "| method | K | seeds | training tasks | held-out tasks | held-out >= 36/40 |",
             "|---|---|---|---|---|---|"]
    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    for method in methods:
        xs, ys, lo, hi = [], [], [], []
        for k in ks:
            entries = whole.get((method, k, 360.0))
            if not entries:
                continue
            train = [statistics.mean(e["train"].values()) for e in entries]
            held = [statistics.mean(e["held"].values()) for e in entries]
            count = [held_at_bar(e) for e in entries]
            lines.append(f"| {method} | {k} | {len(entries)} | {statistics.median(train):.2f} | "
                         f"{statistics.median(held):.2f} ({min(held):.2f}-{max(held):.2f}) | "
                         f"{statistics.median(count):g}/16 ({min(count)}-{max(count)}) |")
            xs.append(k)
            ys.append(statistics.median(held))
            lo.append(min(held))
            hi.append(max(held))
        if xs:
            ax.plot(xs, ys, "o-", label=method)
            ax.fill_between(xs, lo, hi, alpha=0.2)
    ax.axhline(BAR, ls=":", color="grey", label="36/40")
    ax.set_xscale("log", base=2)
    ax.set_xticks(ks, [str(k) for k in ks])
    ax.set_ylim(0, 1.05)
    ax.set_xlabel("training angles K")
    ax.set_ylabel("held-out greedy success")
    ax.set_title("reacher-ring: 16 held-out angles (median of seeds, band min-max)", fontsize=9)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(out / "success-against-k.png", dpi=110)
    plt.close(fig)
    return lines + [""]


def reacher_section(found: dict[tuple[str, int, float], list[dict]], out: Path) -> list[str]:
    """The reacher-ring table, each held-out angle's median, and the polar plots (written)."""
    lines = ["## reacher-ring: held-out target angles", "",
             "Final greedy success on 40 random starts per task: the mean over the K training "
             "angles and over the 16 held-out ones, and how many held-out angles reached 36/40.",
             "",
             "| method | K | arc | seed | training tasks | held-out tasks | held-out >= 36/40 | "
             "first bar (training) | iterations | wall (s) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for (method, k, _), entries in sorted(found.items()):
        for e in sorted(entries, key=lambda e: e["seed"]):
            lines.append(f"| {method} | {k} | {e['arc']:g} | {e['seed']} | {run_cells(e)} |")
    lines += [""] + against_k(found, out)
    lines += ["### Each held-out angle (median over seeds, successes out of 40)", ""]
    for (method, k, arc), entries in sorted(found.items()):
        names = sorted(entries[0]["held"], key=angle)
        arc_text = "" if arc >= 360 else f", arc {arc:g}"
        lines += [f"**{method}, K = {k}{arc_text}** ({len(entries)} seed{'s' * (len(entries) > 1)}): "
                  + ", ".join(f"{n} {round(40 * statistics.median(e['held'][n] for e in entries))}"
                              for n in names), ""]
        polar(method, k, arc, entries, out)
    return lines


def maze_section(mazes: dict[str, list[dict]], out: Path) -> list[str]:
    """maze-goals' table (one row per run) and each method's held-out cells (medians over seeds),
    with one goal-cell map per method."""
    lines = ["## maze-goals: held-out goal cells", "",
             "Final greedy success on 40 random starts per task: the mean over the 12 "
             "training cells and over the 13 held-out ones, and how many held-out cells "
             "reached 36/40.", "",
             "| method | seed | training tasks | held-out tasks | held-out >= 36/40 | "
             "first bar (training) | iterations | wall (s) |", "|---|---|---|---|---|---|---|---|"]
    for method, entries in sorted(mazes.items()):
        for e in sorted(entries, key=lambda e: e["seed"]):
            lines.append(f"| {method} | {e['seed']} | {run_cells(e)} |")
    lines.append("")
    for method, entries in sorted(mazes.items()):
        lines += [f"**{method}** ({len(entries)} seed{'s' * (len(entries) > 1)}), held-out "
                  "cells: " + ", ".join(
                      f"{n} {round(40 * statistics.median(e['held'][n] for e in entries))}"
                      for n in entries[0]["held"]), ""]
        maze_map(method, entries, out)
    return lines


def retrain_section(done: list[dict]) -> list[str]:
    """One row per retrain (retrain.sh), the learned reward beside its two controls."""
    lines = ["## Retraining on a held-out angle", "",
             "A fresh generator, no demonstrations, trained by `mtirl retrain` (retrain.sh) "
             "on the angles named, paid the source run's frozen reward (`learned`), 0 on "
             "every step (`constant`, what the generator reaches by itself) or the suite's "
             "own reward (`true`, the ceiling). Final greedy success out of 40.", "",
             "| source run | angles | reward | seed | final success | first bar | "
             "iterations | wall (s) |", "|---|---|---|---|---|---|---|---|"]
    order = {"learned": 0, "constant": 1, "true": 2}
    for e in sorted(done, key=lambda e: (e["source"], e["source_seed"], sorted(e["final"]),
                                         order.get(e["reward"], 3), e["seed"])):
        lines.append(f"| {e['source']} seed {e['source_seed']} | {', '.join(e['final'])} | "
                     f"{e['reward']} | {e['seed']} | "
                     + ", ".join(f"{n} {round(40 * v)}" for n, v in e["final"].items())
                     + f" | {e['first_bar'] if e['first_bar'] is not None else '-'} | "
                     f"{e['iterations']} | {e['wall']:.0f} |")
    return lines + [""]


def main(runs: Path, out: Path) -> None:
    """Write ``table.md`` (reacher-ring and its retrains) and ``maze-goals.md`` from the runs under
    `runs`; a file whose family has no complete run there is left as it is."""
    found, mazes, done = collect(runs), maze_runs(runs), retrains(runs)
    if not found and not mazes:
        raise SystemExit(f"no complete reacher-ring <method>-k<K> or maze-goals runs under {runs}")
    out.mkdir(parents=True, exist_ok=True)
    source = f"From `python results/unseen-situations/make_tables.py {runs} {out}`."
    if found:
        lines = ["# Held-out tasks: reacher-ring's target angles", "", source, ""]
        lines += reacher_section(found, out) + (retrain_section(done) if done else [])
        (out / "table.md").write_text("\n".join(lines) + "\n")
        print(f"wrote {out / 'table.md'}, {len(found)} polar plots, {len(done)} retrains")
    if mazes:
        lines = ["# Held-out tasks: maze-goals' goal cells", "", source, ""]
        (out / "maze-goals.md").write_text("\n".join(lines + maze_section(mazes, out)) + "\n")
        print(f"wrote {out / 'maze-goals.md'} and {len(mazes)} maze maps")
    for name, what in (("table.md", found), ("maze-goals.md", mazes)):
        if not what:
            print(f"{out / name}: no complete runs of its family under {runs}, left as it is")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit(__doc__)
    main(Path(sys.argv[1]), Path(sys.argv[2]))
