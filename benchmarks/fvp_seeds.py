"""TRPO's Fisher-vector product, autograd against analytic (or any setting's two values):
S-GAIL's time to the bar and final success over the same seeds, on each suite, one training at
a time.

    python benchmarks/fvp_seeds.py [--suites grid2,reacher2] [--seeds 0-4] [--out results/bench]
        [--key generator.fvp --values autograd,analytic --name fvp_seeds]

Writes ``NAME.json`` after every run (a crash loses only the run it was in) and ``NAME.md`` at
the end; the first value is the baseline the second is placed against. The two values
alternate seed by seed, so that a slower spell of this shared machine falls on both. A setting
that changes the floating-point path (``generator.fvp=analytic``, ``run.thin_input_grad``:
float32 sums in another order) gives runs that are not bit-identical: the question is whether
the second value's distribution lies within the seeds' spread of the first's.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path
from typing import Any

import torch
from common import machine, train_to_bar

from mtirl.matrix import parse_seeds


def mean_success(final: dict[str, Any]) -> float:
    return statistics.fmean(task["success"] for task in final.values())


def row(run: dict[str, Any]) -> dict[str, Any]:
    fb, held = run["first_bar"], run["bar_held"]
    return {"seed": run["seed"], "wall_time": run["wall_time"],
            "first_bar_iteration": fb["iteration"] if fb else None,
            "first_bar_env_steps": fb["env_steps"] if fb else None,
            "first_bar_wall": fb["wall_time"] if fb else None,
            "held_iteration": held["iteration"] if held else None,
            "held_wall": held["wall_time"] if held else None,
            "update_s": run["phase_seconds"]["update"],
            "final_mean_success": mean_success(run["final"]),
            "final": {t: round(v["success"] * run["eval_trials"]) for t, v in run["final"].items()},
            "eval_trials": run["eval_trials"]}


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {"runs": len(rows)}
    for key in ("first_bar_iteration", "first_bar_wall", "held_iteration", "held_wall",
                "final_mean_success", "update_s", "wall_time"):
        values = [r[key] for r in rows if r[key] is not None]
        out[key] = ({"median": statistics.median(values), "min": min(values),
                     "max": max(values), "n": len(values)} if values else None)
    return out


def placed(a: dict[str, Any] | None, b: dict[str, Any] | None) -> str:
    """Where b's median lies against a's [min, max]: below, within or above."""
    if a is None or b is None:
        return "n/a"
    return "below" if b["median"] < a["min"] else "above" if b["median"] > a["max"] else "within"


def fmt(s: dict[str, Any] | None, digits: int = 0) -> str:
    if s is None:
        return "none"
    return f"{s['median']:.{digits}f} ({s['min']:.{digits}f}-{s['max']:.{digits}f}, n={s['n']})"


def markdown(result: dict[str, Any], command: str) -> str:
    key, (base, new) = result["key"], result["values"]
    lines = [f"# `{key}`: {base} against {new}, S-GAIL with defaults", "",
             f"Command: `{command}`", "",
             "One training at a time, the two settings alternating seed by seed. First: the first "
             "evaluation (every 10 iterations) at which every task is at the suite's bar; held: "
             "the first of 3 in a row. Final: greedy successes at the last evaluation.", ""]
    for suite, by in result["suites"].items():
        lines += [f"## {suite}", "",
                  f"| {key} | seed | first: iteration | first: wall (s) | held: iteration "
                  "| held: wall (s) | update, all iterations (s) | final | total wall (s) |",
                  "|---|---:|---:|---:|---:|---:|---:|---|---:|"]
        for setting in (base, new):
            for r in by.get(setting, []):
                final = " / ".join(f"{n}/{r['eval_trials']}" for n in r["final"].values())
                cell = [setting, str(r["seed"]),
                        str(r["first_bar_iteration"] or "not reached"),
                        f"{r['first_bar_wall']:.1f}" if r["first_bar_wall"] else "",
                        str(r["held_iteration"] or "not held"),
                        f"{r['held_wall']:.1f}" if r["held_wall"] else "",
                        f"{r['update_s']:.1f}", final, f"{r['wall_time']:.1f}"]
                lines.append("| " + " | ".join(cell) + " |")
        s = {k: summarise(by.get(k, [])) for k in (base, new)}
        lines += ["", f"| measure | {base}: median (min-max) | {new}: median (min-max) "
                  f"| {new}'s median against {base}'s range |", "|---|---|---|---|"]
        for measure, digits in (("first_bar_iteration", 0), ("first_bar_wall", 1),
                            ("held_iteration", 0), ("held_wall", 1),
                            ("final_mean_success", 3), ("update_s", 1), ("wall_time", 1)):
            a, b = s[base].get(measure), s[new].get(measure)
            lines.append(f"| {measure} | {fmt(a, digits)} | {fmt(b, digits)} | {placed(a, b)} |")
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suites", default="grid2,reacher2")
    parser.add_argument("--seeds", default="0-4")
    parser.add_argument("--out", type=Path, default=Path("results/bench"))
    parser.add_argument("--key", default="generator.fvp", help="the setting compared")
    parser.add_argument("--values", default="autograd,analytic",
                        help="its two values: the baseline, then the one placed against it")
    parser.add_argument("--name", default="fvp_seeds", help="the output files' name")
    args = parser.parse_args()
    values = args.values.split(",")
    if len(values) != 2 or values[0] == values[1]:
        parser.error("--values takes two different values, comma-separated")
    torch.set_num_threads(1)
    command = ("python benchmarks/fvp_seeds.py"
               f" --suites {args.suites} --seeds {args.seeds} --out {args.out}")
    if (args.key, args.values, args.name) != ("generator.fvp", "autograd,analytic", "fvp_seeds"):
        command += f" --key {args.key} --values {args.values} --name {args.name}"
    args.out.mkdir(parents=True, exist_ok=True)
    result: dict[str, Any] = {"machine": machine(), "command": command, "key": args.key,
                              "values": values, "suites": {}}
    for suite in args.suites.split(","):
        by: dict[str, list[dict[str, Any]]] = {k: [] for k in values}
        result["suites"][suite] = by
        for seed in parse_seeds(args.seeds):
            for setting in values:
                run, = train_to_bar("sgail", suite, [seed], {args.key: setting})
                by[setting].append(row(run))
                (args.out / f"{args.name}.json").write_text(json.dumps(result, indent=1))
    (args.out / f"{args.name}.md").write_text(markdown(result, command))
    print(markdown(result, command))


if __name__ == "__main__":
    main()
