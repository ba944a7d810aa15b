"""Success against demonstrations per task, from the matrix folder results/demos/run.sh fills.

    python results/demos/make_table.py RUNS OUT

Cells are merged with ``OUT/cells.json``: a (suite, method, count) found under RUNS replaces
the kept one, and the file is written back with every cell. Writes ``OUT/table.md`` (per suite,
method and demonstration count: the final greedy success,
the mean over tasks, for each seed, and their mean; the iteration of the first evaluation with
every task at the bar) and ``OUT/success-vs-demos.png`` (one panel per suite: the mean over seeds
against demonstrations per task, a line per method, each seed a dot).
"""

from __future__ import annotations

import json
import re
import statistics
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

METHODS = (("bc", "BC"), ("sgail", "S-GAIL, cold start"), ("sgail-warm", "S-GAIL, warm start"),
           ("airl", "AIRL"))
SUITES = ("reacher2", "maze2", "mw-push2")
NAME = re.compile(r"(?P<method>.+)-demos(?P<demos>\d+)$")


def collect(runs: Path) -> dict[tuple[str, str, int], list[dict]]:
    """(suite, method, demos) -> one entry per complete seed."""
    found: dict[tuple[str, str, int], list[dict]] = {}
    for path in sorted(runs.glob("*/*/seed*/summary.json")):
        s = json.loads(path.read_text())
        m = NAME.match(s.get("label", ""))
        if s.get("status") != "complete" or m is None:
            continue
        finals = [v["success"] for v in s["final"].values()]
        found.setdefault((s["suite"], m["method"], int(m["demos"])), []).append(
            {"seed": s["seed"], "success": statistics.mean(finals), "per_task": finals,
             "first_bar": (s.get("first_bar") or {}).get("iteration"),
             "iterations": s["iterations"], "wall": s["wall_time"]})
    return found


def merged(runs: Path, out: Path) -> tuple[dict[tuple[str, str, int], list[dict]], list[str]]:
    """The cells under `runs`, and for every (suite, method, count) not there the cell kept in
    ``OUT/cells.json`` from an earlier invocation; the suites whose cells were all kept."""
    found = collect(runs)
    path = out / "cells.json"
    kept: dict[tuple[str, str, int], list[dict]] = {}
    if path.exists():
        for row in json.loads(path.read_text()):
            key = (row["suite"], row["method"], int(row["demos"]))
            if key not in found:
                kept[key] = row["seeds"]
    kept_suites = sorted({k[0] for k in kept} - {k[0] for k in found})
    found |= kept
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps([{"suite": s, "method": m, "demos": n, "seeds": rs}
                                for (s, m, n), rs in sorted(found.items())], indent=1) + "\n")
    return found, kept_suites


def main(runs: Path, out: Path) -> None:
    found, kept_suites = merged(runs, out)
    if not found:
        raise SystemExit(f"no complete <method>-demos<N> runs under {runs}")
    out.mkdir(parents=True, exist_ok=True)
    suites = [s for s in SUITES if any(k[0] == s for k in found)]
    lines = ["# Success against demonstrations per task", "",
             f"From `python results/demos/make_table.py {runs} {out}` (runs: `bash "
             "results/demos/run.sh`). Final greedy success on 40 random starts per task, the mean "
             "over the suite's tasks; per seed (0, 1, 2) and their mean. First bar: the first "
             "evaluation with every task at the suite's bar (38/40), per seed (- = never).", ""]
    if kept_suites:
        lines += [f"{', '.join(kept_suites)}: from an earlier invocation on runs no longer under "
                  f"`{runs}` (their cells are kept in `{out}/cells.json`).", ""]
    for suite in suites:
        counts = sorted({k[2] for k in found if k[0] == suite})
        lines += [f"## {suite}", "",
                  "| method | " + " | ".join(f"{n} demo{'s' * (n > 1)} per task" for n in counts)
                  + " | iterations | first bar (" + ", ".join(map(str, counts)) + ") |",
                  "|---|" + "---:|" * len(counts) + "---:|---|"]
        for method, words in METHODS:
            cells, bars, iters = [], [], set()
            for n in counts:
                rs = found.get((suite, method, n), [])
                iters |= {r["iterations"] for r in rs}
                if not rs:
                    cells.append("not run")
                    bars.append("n/a")
                    continue
                per = " ".join(f"{r['success']:.2f}" for r in rs)
                cells.append(f"**{statistics.mean(r['success'] for r in rs):.2f}** ({per})")
                bars.append("/".join("-" if r["first_bar"] is None else str(r["first_bar"])
                                     for r in rs))
            lines.append(f"| {words} | " + " | ".join(cells) + f" | {'/'.join(map(str, sorted(iters)))} "
                         f"| {'; '.join(bars)} |")
        lines.append("")
    (out / "table.md").write_text("\n".join(lines) + "\n")

    fig, axes = plt.subplots(1, len(suites), figsize=(4.6 * len(suites), 3.6), squeeze=False)
    colours = plt.get_cmap("tab10")
    for ax, suite in zip(axes[0], suites):
        for i, (method, words) in enumerate(METHODS):
            points = sorted((n, rs) for (s, m, n), rs in found.items() if s == suite and m == method)
            if not points:
                continue
            xs = [n for n, _ in points]
            # a marker and a line style each: methods that coincide (at 0 or at 1) stay visible
            ax.plot(xs, [statistics.mean(r["success"] for r in rs) for _, rs in points],
                    color=colours(i), marker="osD^"[i], markersize=8 - 1.5 * i,
                    linestyle=("-", "--", "-", ":")[i], linewidth=2.4 - 0.4 * i, label=words)
            for n, rs in points:
                ax.scatter([n * (1 + 0.06 * (i - 1.5))] * len(rs), [r["success"] for r in rs],
                           color=colours(i), s=9, alpha=0.5)
        ax.set_xscale("log")
        ax.set_xticks([n for n in sorted({k[2] for k in found if k[0] == suite})])
        ax.set_xticklabels([str(n) for n in sorted({k[2] for k in found if k[0] == suite})])
        ax.set_ylim(-0.03, 1.03)
        ax.set_title(suite)
        ax.set_xlabel("demonstrations per task")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("final greedy success (mean over tasks)")
    axes[0][-1].legend(fontsize=8, loc="center right")  # clear of the curves at 0 and 1
    fig.suptitle("line: mean over 3 seeds; dots: each seed", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "success-vs-demos.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit(__doc__.splitlines()[2].strip())
    main(Path(sys.argv[1]), Path(sys.argv[2]))
