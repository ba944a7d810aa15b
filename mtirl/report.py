"""Tables and learning curves from a finished matrix folder.

Per (variant, suite, task): final greedy success over seeds as the mean with a 95% stratified-
bootstrap confidence interval and the interquartile mean, from rliable (Agarwal et al. 2021),
plus the same for success from every start where the suite has them, and for the reward-recovery
measures of :mod:`mtirl.reward_metrics` where the runs have them. Curves: success against
iteration and against environment steps, mean over seeds with a 95% bootstrap band (the band
is explained under the figure and in table.md).
"""

from __future__ import annotations

import csv
import json
import warnings
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from mtirl.errors import MtirlError
from mtirl.record import read_metrics

REPS = 2000

REWARD_MEASURES = (
    ("reward_epic", "learned reward: EPIC distance to the true reward (0 best)"),
    ("reward_dard", "learned reward: DARD distance to the true reward (0 best)"),
    ("reward_vi_success", "learned reward: value-iteration policy, every start"),
    ("reward_pearson", "learned reward: Pearson distance, no canonicalisation (0 best)"),
    ("reward_epic__feasible", "learned reward: EPIC, every feasible transition (0 best)"),
    ("reward_epic__all", "learned reward: EPIC, every triple (0 best)"),
    ("reward_dard__feasible", "learned reward: DARD, every feasible transition (0 best)"),
    ("reward_vi_success__zero", "learned reward: value iteration, absorbing state worth 0"),
    ("reward_vi_success__pertask", "learned reward: value iteration, each task's own dynamics"),
    ("reward_vi_success_shifted", "learned reward on the shifted layout: value iteration, every start"),
    ("policy_success_shifted", "the policy itself on the shifted layout, every start"),
)
"""Reward-recovery measures (:mod:`mtirl.reward_metrics`), reported where the runs have them.
The first three are the primary ones: the shared dynamics (either goal ends the episode),
transitions an episode can meet, the absorbing state worth its own reward for ever."""

PRIMARY = ("reward_epic", "reward_dard", "reward_vi_success")
METHOD_CONTROLS = (("wrong_context", "read under another task's context"),
                   ("task_blind", "task-blind (averaged over contexts)"))
CONTROLS = (("constant", "constant -1"), ("constant_pos", "constant +1"),
            ("random", "uniform random"), ("true", "the task's true reward"),
            ("other_task", "the other tasks' true rewards"))
"""The controls :mod:`mtirl.reward_metrics` logs beside every method (its names, with the words
the report uses for them)."""


def _runs(folder: Path) -> list[dict[str, Any]]:
    """Every complete run below `folder` (found by its summary.json)."""
    runs = []
    for summary_path in sorted(folder.glob("*/*/seed*/summary.json")):
        try:
            summary = json.loads(summary_path.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if summary.get("status") != "complete":
            continue
        try:
            summary["metrics"] = read_metrics(summary_path.parent / "metrics.jsonl")
        except (OSError, json.JSONDecodeError) as exc:
            warnings.warn(f"left out {summary_path.parent}: its metrics.jsonl cannot be read "
                          f"({type(exc).__name__}: {exc})", stacklevel=2)
            continue
        summary["n_demos"] = _demo_count(summary_path.parent)
        runs.append(summary)
    return runs


def _demo_count(run_dir: Path) -> int | None:
    """The run's demonstrations per task (``run.demos`` of its config.json; None if unreadable)."""
    try:
        demos = json.loads((run_dir / "config.json").read_text())["run"]["demos"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError):
        return None
    return demos if isinstance(demos, int) else None


def _demos_text(rs: list[dict[str, Any]]) -> str:
    """The demonstrations per task of a group of runs: ``30``, or ``4/30`` if they differ."""
    counts = sorted({r.get("n_demos") for r in rs if r.get("n_demos") is not None})
    return "/".join(str(c) for c in counts) or "?"


def _interval(scores: np.ndarray, reps: int = REPS,
              seed: int = 0) -> tuple[float, float, float, float, float]:
    """scores [n_seeds, n_tasks] -> (mean, its CI low, its CI high, IQM, IQM CI low): the mean and
    the interquartile mean (scipy's trim_mean, 25% cut at each end) of every score, and 95%
    percentile intervals of rliable's stratified bootstrap (each task's runs resampled with
    replacement, independently of the other tasks', `reps` times; rliable's
    ``get_interval_estimates`` with its defaults). Vectorised over the resamples, where rliable
    calls scipy once per resample (over a minute for a small matrix's report); seeded, so a
    report is reproducible."""
    from scipy.stats import trim_mean

    x = np.asarray(scores, dtype=np.float64)
    n, k = x.shape
    idx = np.random.default_rng(seed).integers(0, n, size=(reps, n, k))
    boot = x[idx, np.arange(k)].reshape(reps, n * k)  # [reps, n, k]: column j from task j's runs
    lo, hi = np.percentile(boot.mean(1), [2.5, 97.5])
    iqm_lo = np.percentile(trim_mean(boot, 0.25, axis=1), 2.5)
    return float(x.mean()), float(lo), float(hi), float(trim_mean(x.ravel(), 0.25)), float(iqm_lo)


def make_report(folder: Path) -> list[Path]:
    if not Path(folder).is_dir():
        raise MtirlError(f"{folder} does not exist or is not a folder")
    runs = _runs(folder)
    if not runs:
        raise MtirlError(f"{folder} holds no complete runs (looked for */*/seed*/summary.json)")
    groups = _groups(runs)

    rows = []
    for (label, suite), rs in sorted(groups.items()):
        tasks = list(rs[0]["final"])
        trials = rs[0]["eval_trials"]
        measures = (("success", f"greedy, {trials} random starts"),
                    ("success_all_starts", "greedy, every start"),
                    *REWARD_MEASURES)
        for key, what in measures:
            if all(key in r["final"][t] for r in rs for t in tasks):
                if "__" in key:  # another convention of a primary measure: the all-tasks row
                    rows.append(_row(label, suite, tasks, rs, key, what))
                else:
                    rows.extend(_per_task_rows(label, suite, tasks, rs, key, what))
        for key, what in [(f"{m}__{c}", f"{dict(REWARD_MEASURES)[m]}, {words}")
                          for c, words in METHOD_CONTROLS for m in PRIMARY]:
            if all(key in r["final"][t] for r in rs for t in tasks):
                rows.append(_row(label, suite, tasks, rs, key, what))
        bars = [r["first_bar"] for r in rs]
        reached = [b for b in bars if b]
        rows.append({"variant": label, "suite": suite, "task": "all tasks",
                     "measure": f"runs reaching the bar ({rs[0]['success_bar']:.3g} on every task)",
                     "seeds": len(rs), "mean": len(reached) / len(rs), "ci_low": float("nan"),
                     "ci_high": float("nan"), "iqm": float("nan"),
                     "per_seed": " ".join(str(b["iteration"]) if b else "-" for b in bars)})

    rows += _control_rows(groups)
    demos = {key: _demos_text(rs) for key, rs in groups.items()}
    rows = [{"variant": r["variant"], "suite": r["suite"],
             "demos": demos.get((r["variant"], r["suite"]), ""), **r} for r in rows]

    csv_path = folder / "table.csv"
    with csv_path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)

    md = ["| variant | suite | demos | task | measure | seeds | mean [95% CI] | IQM | per seed |",
          "|---|---|---:|---|---|---:|---|---:|---|"]
    for r in rows:
        head = f"| {r['variant']} | {r['suite']} | {r['demos']} | {r['task']} | {r['measure']} "
        if np.isnan(r["ci_low"]):
            md.append(f"{head}| {r['seeds']} "
                      f"| {r['mean']:.0%} | | iterations: {r['per_seed']} |")
        else:
            md.append(f"{head}| {r['seeds']} "
                      f"| {r['mean']:.3f} [{r['ci_low']:.3f}, {r['ci_high']:.3f}] | {r['iqm']:.3f} "
                      f"| {r['per_seed']} |")
    md += ["", TABLE_NOTE, "", f"curves.png: {BAND_TEXT}."]
    md_path = folder / "table.md"
    md_path.write_text("\n".join(md) + "\n")
    curves = _curves(folder, groups)
    return [md_path, csv_path, curves]


def _per_task_rows(label: str, suite: str, tasks: list[str], rs: list[dict[str, Any]], key: str,
                   what: str) -> list[dict[str, Any]]:
    """One row per task and one over all tasks of measure `key` over the runs `rs`."""
    scores = np.array([[r["final"][t][key] for t in tasks] for r in rs])  # [seeds, tasks]
    rows = []
    for i, task in enumerate(tasks + ["all tasks"]):
        s = scores if task == "all tasks" else scores[:, i:i + 1]
        if s.size == 1:  # one number (a fixed control): nothing to resample
            mean = lo = hi = iqm = float(s[0, 0])
        else:
            mean, lo, hi, iqm, _ = _interval(s)
        rows.append({"variant": label, "suite": suite, "task": task, "measure": what,
                     "seeds": len(rs), "mean": mean, "ci_low": lo, "ci_high": hi, "iqm": iqm,
                     "per_seed": " ".join(f"{v:.3f}" for v in s.mean(1))})
    return rows


def _row(label: str, suite: str, tasks: list[str], rs: list[dict[str, Any]], key: str,
         what: str) -> dict[str, Any]:
    """The all-tasks row of measure `key` (the method's controls and the other conventions:
    one row each)."""
    scores = np.array([[r["final"][t][key] for t in tasks] for r in rs])
    mean, lo, hi, iqm, _ = _interval(scores)
    return {"variant": label, "suite": suite, "task": "all tasks", "measure": what,
            "seeds": len(rs), "mean": mean, "ci_low": lo, "ci_high": hi, "iqm": iqm,
            "per_seed": " ".join(f"{v:.3f}" for v in scores.mean(1))}


def _control_rows(groups: dict[tuple[str, str], list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Per suite, the fixed controls' primary measures (the same in every run of the suite: a
    function of its table alone), as rows of their own, ``control: <name>``."""
    rows = []
    for suite in sorted({s for _, s in groups}):
        rs = next(rs for (_, s), rs in sorted(groups.items()) if s == suite)
        tasks = list(rs[0]["final"])
        for name, words in CONTROLS:
            for m in PRIMARY:
                key = f"{m}__ctl_{name}"
                if all(key in rs[0]["final"][t] for t in tasks):
                    rows.extend(_per_task_rows(f"control: {words}", suite, tasks, rs[:1], key,
                                               dict(REWARD_MEASURES)[m]))
    return rows


TABLE_NOTE = ("mean [95% CI]: the mean over seeds of the final greedy success with rliable's 95% "
              "stratified-bootstrap confidence interval; IQM: the interquartile mean over seeds.")
BAND_TEXT = ("line = mean greedy success over seeds; shaded band = 95% bootstrap confidence "
             "interval of that mean over seeds (none with a single seed)")
"""What the curves' line and band are; printed under the figure and in table.md."""


def compact_number(x: float, _pos: Any = None) -> str:
    """A tick label short enough not to run into its neighbours: 500, 1.5k, 120k, 1.2M, 3B.

    `_pos` lets matplotlib's ``FuncFormatter`` call it directly."""
    exp = 0
    while exp < 3 and abs(x) >= 1000 ** (exp + 1):
        exp += 1
    text = f"{x / 1000 ** exp:.3g}"
    if abs(float(text)) >= 1000 and exp < 3:  # 999,999 rounds to 1000k: say 1M
        exp += 1
        text = f"{x / 1000 ** exp:.3g}"
    return text + ("", "k", "M", "B")[exp]


def _groups(runs: list[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    groups: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in runs:
        groups[(r.get("label", r["algo"]), r["suite"])].append(r)
    return groups


def curves_figure(folder: Path) -> Any:
    """The learning-curve ``matplotlib.figure.Figure`` of a matrix folder (not saved)."""
    runs = _runs(folder)
    if not runs:
        raise MtirlError(f"{folder} holds no complete runs (looked for */*/seed*/summary.json)")
    return _figure(_groups(runs))


def _curves(folder: Path, groups: dict[tuple[str, str], list[dict[str, Any]]]) -> Path:
    import matplotlib.pyplot as plt

    fig = _figure(groups)
    path = folder / "curves.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _figure(groups: dict[tuple[str, str], list[dict[str, Any]]]) -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    suites = sorted({s for _, s in groups})
    tasks_of = {s: list(next(rs for (_, su), rs in groups.items() if su == s)[0]["final"]) for s in suites}
    ncols = max(len(t) for t in tasks_of.values())
    fig, axes = plt.subplots(2 * len(suites), ncols, figsize=(5 * ncols, 3.6 * 2 * len(suites)),
                             squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    labels = sorted({lab for lab, _ in groups})
    for si, suite in enumerate(suites):
        for (label, su), rs in sorted(groups.items()):
            if su != suite:
                continue
            colour = colours[labels.index(label) % len(colours)]
            for ti, task in enumerate(tasks_of[suite]):
                key = f"eval/{task}/success"
                series = [[(row["iteration"], row["env_steps"], row[key])
                           for row in r["metrics"] if key in row] for r in rs]
                n = min(len(s) for s in series)
                arr = np.array([s[:n] for s in series])  # [seeds, points, 3]
                its, steps, succ = arr[0, :, 0], arr[:, :, 1].mean(0), arr[:, :, 2]
                band = np.array([_interval(succ[:, j:j + 1], reps=300)[:3] for j in range(n)])
                for row_i, x in ((2 * si, its), (2 * si + 1, steps)):
                    if row_i == 2 * si + 1 and steps.max() == 0:
                        continue  # learns from the demonstrations alone: no environment steps
                    ax = axes[row_i, ti]
                    ax.plot(x, band[:, 0], color=colour, label=label)
                    ax.fill_between(x, band[:, 1], band[:, 2], color=colour, alpha=0.2)
        for ti, task in enumerate(tasks_of[suite]):
            for row_i, xlabel in ((2 * si, "iteration"), (2 * si + 1, "environment steps")):
                ax = axes[row_i, ti]
                ax.set_title(f"{suite}: {task}")
                ax.set_xlabel(xlabel)
                ax.set_ylabel("greedy success")
                ax.set_ylim(-0.02, 1.02)
                ax.grid(alpha=0.3)
                if row_i == 2 * si + 1:
                    ax.xaxis.set_major_locator(MaxNLocator(nbins=5))
                    ax.xaxis.set_major_formatter(FuncFormatter(compact_number))
                else:
                    ax.xaxis.set_major_locator(MaxNLocator(nbins=6, integer=True))
        axes[2 * si, 0].legend(fontsize=8, loc="lower right")
    height = fig.get_figheight()
    fig.text(0.5, 0.12 / height, BAND_TEXT, ha="center", va="bottom", fontsize=9)
    # leave room at the bottom for that caption
    fig.tight_layout(rect=(0, 0.45 / height, 1, 1))
    return fig
