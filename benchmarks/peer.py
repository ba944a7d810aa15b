"""mtirl against HumanCompatibleAI's imitation library: wall time and environment steps to the
success bar on one grid2 task and one reacher2 task, with the same demonstrations.

    python benchmarks/peer.py [--seeds 0-4] [--peer grid2:airl:0-4 ...] [--out results/bench]

Builds the peer's own virtual environment first (benchmarks/peer_imitation/setup_venv.sh), then,
one training at a time, never side by side:

- the peer's AIRL and GAIL (seeds per suite from ``--peer SUITE:ALGO:SEEDS``; by default 5 seeds
  of the strongest peer on each suite - AIRL on the grid, GAIL on the reacher - and fewer of the
  other, whose runs fail or spend the whole budget) through the single-task gymnasium ids
  (``mtirl/Grid2TopRight-v0``, ``mtirl/Reacher2Red-v0``), with imitation's documented example
  hyper-parameters (preset ``docs`` of benchmarks/peer_imitation/worker.py), greedy evaluation on
  40 random starts after every PPO round, stopping once the bar is held for 3 evaluations or the
  budget is spent;
- mtirl's ``sgail`` and ``airl`` with defaults on the whole suite (both tasks at once), from
  which the same task's time to the bar and both tasks' time to the bar are read.

Ratios: S-GAIL's median time to hold the bar on both tasks over the peer's AIRL's and over the
best peer's (the peer algorithm with the lowest median among those that held the bar in every
run) median on one task, and the slowest S-GAIL seed over the same peer medians.

Bars: 39/40 on the grid, 38/40 on the reacher. Times are training wall time (the peer's
evaluation time excluded; mtirl's included, which only favours the peer). Writes ``peer.json``
and ``peer.md``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import torch
from common import machine, split_variant
from mtirl_tasks.grid2 import Grid2
from mtirl_tasks.reacher2 import Reacher2

from mtirl.demos import get_demos
from mtirl.evaluation import reaches
from mtirl.matrix import parse_seeds
from mtirl.record import read_metrics
from mtirl.runner import execute, resolve

ROOT = Path(__file__).resolve().parent.parent
PEER = ROOT / "benchmarks" / "peer_imitation"
PEER_PYTHON = ROOT / ".bench" / "imitation-venv" / "bin" / "python"

CASES = [
    # suite, task name, task index, gymnasium id, bar, peer budget (env steps), mtirl iterations
    {"suite": "grid2", "task": "top_right", "index": 1, "env_id": "mtirl/Grid2TopRight-v0",
     "bar": 0.975, "budget": 393_216, "iterations": 100},
    {"suite": "reacher2", "task": "red", "index": 0, "env_id": "mtirl/Reacher2Red-v0",
     "bar": 0.95, "budget": 327_680, "iterations": 80},
]
PEER_DEFAULT = ["grid2:airl:0-4", "grid2:gail:0", "reacher2:gail:0-4", "reacher2:airl:0-1"]
MTIRL_DEFAULT = ["sgail", "sgail+run.update_threads=0", "airl"]
ROUND = 16_384  # one PPO round of the documented example: 8 envs x 2048 steps
HOLD = 3


def peer_run(case: dict[str, Any], algo: str, seed: int, demos: Path, out: Path) -> dict[str, Any]:
    result = out / f"peer-{algo}-{case['suite']}-seed{seed}.json"
    cmd = [str(PEER_PYTHON), str(PEER / "worker.py"), "--algo", algo, "--env-id", case["env_id"],
           "--demos", str(demos), "--task", str(case["index"]),
           "--budget-steps", str(case["budget"]), "--eval-every-steps", str(ROUND),
           "--eval-trials", "40", "--bar", str(case["bar"]), "--hold", str(HOLD),
           "--seed", str(seed), "--preset", "docs", "--out", str(result)]
    print(" ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)
    r = json.loads(result.read_text())
    held, first = r["held"], r["first_bar"]
    return {"side": "imitation", "algo": algo, "seed": seed,
            # the peer's wall_time is its training time: its evaluations are not in it
            "held": {"env_steps": held["env_steps"], "wall_time": held["train_wall"]} if held else None,
            "first": {"env_steps": first["env_steps"], "wall_time": first["train_wall"]} if first else None,
            "best_success": r["best_success"], "env_steps": r["total_env_steps"],
            "wall_time": r["train_wall_s"], "throughput": r["steps_per_second"],
            "hyper_parameters": r["preset"], "versions": r["versions"]}


def _held(points: list[dict[str, Any]], ok) -> tuple[dict | None, dict | None]:
    """(first evaluation at the bar, first of HOLD in a row at the bar)."""
    first = held = None
    streak: list[dict] = []
    for p in points:
        if ok(p):
            first = first or p
            streak.append(p)
            if held is None and len(streak) >= HOLD:
                held = streak[0]
        else:
            streak = []
    return first, held


def mtirl_run(case: dict[str, Any], variant: str, seed: int, out: Path) -> dict[str, Any]:
    """`variant` is an algorithm name, optionally with ``+key=value`` overrides."""
    algo, sets = split_variant(variant)
    spec = resolve(algo, case["suite"], seed, {"run.iterations": str(case["iterations"])} | sets)
    out = out / variant.replace("+", "_").replace("=", "-")
    summary = execute(spec, out)
    folder = Path(summary["run_dir"])
    timing = read_metrics(folder / "timing.jsonl")
    wall = {r["iteration"]: r["wall_time"] for r in timing}
    # training wall time as the peer's is measured: without the evaluations (and recording) so far
    evals = itertools.accumulate(r["evaluate_and_record_s"] for r in timing)
    train = {r["iteration"]: r["wall_time"] - e for r, e in zip(timing, evals)}
    points = [{"iteration": r["iteration"], "env_steps": r["env_steps"],
               "wall_time": wall[r["iteration"]], "train_wall": train[r["iteration"]],
               **{k: v for k, v in r.items() if k.startswith("eval/")}}
              for r in read_metrics(folder / "metrics.jsonl") if f"eval/{case['task']}/success" in r]
    bar = spec.run.success_bar
    names = list(summary["final"])
    one = _held(points, lambda p: reaches(p[f"eval/{case['task']}/success"], bar))
    both = _held(points, lambda p: all(reaches(p[f"eval/{n}/success"], bar) for n in names))

    def cut(p):
        return {"env_steps": p["env_steps"], "wall_time": p["wall_time"],
                "train_wall": p["train_wall"], "iteration": p["iteration"]} if p else None

    best = max(p[f"eval/{case['task']}/success"] for p in points)
    print(f"mtirl {variant} on {case['suite']} seed {seed}: task held {cut(one[1])}, "
          f"both held {cut(both[1])}", flush=True)
    label = algo + "".join(f" [{k}={v}]" for k, v in sets.items())
    return {"side": "mtirl", "algo": label, "seed": seed, "first": cut(one[0]), "held": cut(one[1]),
            "first_all_tasks": cut(both[0]), "held_all_tasks": cut(both[1]),
            "best_success": best, "env_steps": summary["env_steps"],
            "wall_time": summary["wall_time"],
            "throughput": summary["env_steps"] / summary["wall_time"]}


def _median(runs: list[dict[str, Any]], key: str, field: str) -> tuple[float | None, str]:
    vals = [r[key][field] for r in runs if r.get(key) and r[key].get(field) is not None]
    if len(vals) < len(runs) or not vals:  # (the text follows "not held in")
        return None, f"{len(runs) - len(vals)}/{len(runs)} runs"
    return statistics.median(vals), f"{min(vals):,.0f}-{max(vals):,.0f}" if field == "env_steps" \
        else f"{min(vals):.1f}-{max(vals):.1f}"


def table(case: dict[str, Any], runs: list[dict[str, Any]]) -> tuple[list[str], dict[str, Any]]:
    n = 40
    lines = [f"### {case['suite']}: task `{case['task']}` (`{case['env_id']}`), bar "
             f"{round(case['bar'] * n)}/{n}", "",
             "| side | algorithm | trains | runs holding the bar | wall to held bar (s), median "
             "(min-max) | the same without evaluation (s) | env steps to held bar, median "
             "| best success per run | training steps/s, median |",
             "|---|---|---|---:|---:|---:|---:|---|---:|"]
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in runs:
        groups.setdefault((r["side"], r["algo"]), []).append(r)
    medians: dict[str, Any] = {}
    for (side, algo), rs in groups.items():
        keys = [("held", "this task")] + ([("held_all_tasks", "both tasks")] if side == "mtirl" else [])
        for key, what in keys:
            wall, wall_rng = _median(rs, key, "wall_time")
            # the peer's times are its training time (its evaluation excluded) already
            train, train_rng = _median(rs, key, "train_wall" if side == "mtirl" else "wall_time")
            recorded = side != "mtirl" or any((r.get(key) or {}).get("train_wall") for r in rs)
            steps, _ = _median(rs, key, "env_steps")
            held_n = sum(1 for r in rs if r.get(key))
            label = f"{side} {algo}" + (f" ({what})" if side == "mtirl" else "")
            # a run that never held the bar counts at its whole budget's time (a lower bound on
            # its true time to the bar): the median over every run, censored ones included
            censored = [(r[key] or {}).get("wall_time") if r.get(key) else r["wall_time"]
                        for r in rs]
            medians[label] = {"wall": wall, "train_wall": train, "steps": steps,
                              "held": f"{held_n}/{len(rs)}", "held_runs": held_n, "runs": len(rs),
                              "budget_wall": statistics.median(r["wall_time"] for r in rs),
                              "wall_censored": statistics.median(censored) if held_n and
                              None not in censored else None}
            trains = "both tasks at once" if side == "mtirl" else "this task only"
            wall_txt = (f"{wall:.1f} ({wall_rng})" if wall is not None else f"not held in {wall_rng}"
                        ) if side == "mtirl" else "-"
            train_txt = (f"{train:.1f} ({train_rng})" if train is not None
                         else f"not held in {train_rng}") if recorded else "not recorded"
            steps_txt = f"{steps:,.0f}" if steps is not None else "-"
            best = " / ".join(f"{round(r['best_success'] * n)}" for r in rs)
            lines.append(f"| {side} | {algo} ({what}) | {trains} | {held_n}/{len(rs)} | {wall_txt} "
                         f"| {train_txt} | {steps_txt} | {best} | "
                         f"{statistics.median(r['throughput'] for r in rs):,.0f} |")
    return lines, medians


def section(case: dict[str, Any], runs: list[dict[str, Any]]) -> tuple[list[str], dict[str, Any]]:
    """The markdown of one case (its command and commit, table and ratios) and what goes into
    peer.json besides the runs."""
    table_lines, medians = table(case, runs)
    lines = table_lines[:2] + [f"Command: `{case['command']}` (commit {case['commit']})", ""] + \
        table_lines[2:]
    peer = medians.get("imitation airl", {})
    ours = medians.get("mtirl sgail (both tasks)", {})
    ratio = None
    if peer.get("wall") and ours.get("wall"):
        ratio = ours["wall"] / peer["wall"]
        lines += ["", "Ratio, S-GAIL holding the bar on both tasks / the peer's AIRL holding it "
                  f"on this one task: {ratio:.3f} (medians, this run; mtirl's evaluation "
                  "included, the peer's not)."]
    elif ours.get("wall") and peer.get("budget_wall"):
        ratio = ours["wall"] / peer["budget_wall"]
        lines += ["", f"The peer's AIRL did not hold the bar in every run within "
                  f"{case['budget']:,} steps; S-GAIL's median time on both tasks over the "
                  f"peer's median training time for the whole budget: {ratio:.3f} (an upper "
                  "bound on the true ratio)."]
    # the best peer: the fastest median to the held bar; a peer that held it in only some runs
    # competes with its unheld runs counted at their budget time (said in its name)
    held_all = {}
    for k, v in medians.items():
        if not k.startswith("imitation"):
            continue
        if v["wall"] is not None:
            held_all[k] = {"wall": v["wall"]}
        elif v.get("wall_censored") is not None:
            held_all[f"{k}, {v['runs'] - v['held_runs']}/{v['runs']} runs at their budget time"] = \
                {"wall": v["wall_censored"]}
    best = min(held_all, key=lambda k: held_all[k]["wall"]) if held_all else None
    ratios: dict[str, float | None] = {}
    for label in sorted({r["algo"] for r in runs if r["side"] == "mtirl"
                         and r["algo"].startswith("sgail")}):
        mine = [r for r in runs if r["side"] == "mtirl" and r["algo"] == label]
        if not all(r.get("held_all_tasks") for r in mine):
            continue
        for field, how in (("wall_time", ""), ("train_wall", ", evaluation excluded on both sides")):
            held = [r["held_all_tasks"].get(field) for r in mine]
            if None in held:
                continue
            med, slowest = statistics.median(held), max(held)
            for name, ref in (("peer airl", peer.get("wall")),
                              (f"best peer ({best})", held_all[best]["wall"] if best else None)):
                if ref:
                    ratios[f"{label} both tasks / {name}{how}"] = med / ref
                    ratios[f"slowest {label} seed / {name} median{how}"] = slowest / ref
    lines += ["", "Ratios (medians of this invocation unless said; the peer's times never "
              "include its evaluation):", ""]
    lines += [f"- {k}: {v:.3f}" for k, v in ratios.items() if v is not None]
    return lines, {"medians": medians, "ratio": ratio, "ratios": ratios}


def _commit() -> str:
    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    return git("rev-parse", "--short", "HEAD") + (" with uncommitted changes"
                                                   if git("status", "--porcelain", "--", "mtirl",
                                                          "plugins", "tasks", "benchmarks") else "")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0-4", help="mtirl seeds")
    parser.add_argument("--peer", action="append", default=None, metavar="SUITE:ALGO:SEEDS",
                        help="peer runs (repeatable; default " + " ".join(PEER_DEFAULT) + ")")
    parser.add_argument("--mtirl", action="append", default=None, metavar="ALGO[+KEY=VALUE...]",
                        help="mtirl runs (repeatable; default " + " ".join(MTIRL_DEFAULT) + ")")
    parser.add_argument("--only", choices=[c["suite"] for c in CASES], default=None,
                        help="run this case only; the other cases stay as peer.json has them")
    parser.add_argument("--out", type=Path, default=Path("results/bench"))
    parser.add_argument("--markdown-only", action="store_true",
                        help="rewrite peer.md from the peer.json already there (runs nothing)")
    args = parser.parse_args()
    if args.markdown_only:
        write(json.loads((args.out / "peer.json").read_text()), args.out)
        return
    torch.set_num_threads(1)
    subprocess.run(["bash", str(PEER / "setup_venv.sh")], check=True)

    command = "python benchmarks/peer.py " + " ".join(sys.argv[1:])
    old = {}
    if args.only and (args.out / "peer.json").exists():
        old = {c["suite"]: c for c in json.loads((args.out / "peer.json").read_text())["cases"]}
    result: dict[str, Any] = {"machine": machine(), "cases": []}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for case in CASES:
            if args.only not in (None, case["suite"]):
                if case["suite"] in old:
                    kept = old[case["suite"]]
                    kept.setdefault("command", "python benchmarks/peer.py")
                    kept.setdefault("commit", "0b685ed")  # the one invocation before commits were kept
                    result["cases"].append(kept)
                continue
            suite = Grid2() if case["suite"] == "grid2" else Reacher2()
            _, demos = get_demos(suite, 30, 0, "absorbing")
            runs = []
            for item in args.peer or PEER_DEFAULT:
                suite_name, algo, seeds = item.split(":")
                if suite_name == case["suite"]:
                    for seed in parse_seeds(seeds):
                        runs.append(peer_run(case, algo, seed, demos, tmp))
                        write(partial(result, case, command, runs), args.out)  # a crash loses nothing
            for variant in args.mtirl or MTIRL_DEFAULT:
                for seed in parse_seeds(args.seeds):
                    runs.append(mtirl_run(case, variant, seed, tmp))
                    write(partial(result, case, command, runs), args.out)
            result["cases"].append({**case, "command": command, "commit": _commit(), "runs": runs})
            write(result, args.out)
    write(result, args.out)


def partial(result: dict[str, Any], case: dict[str, Any], command: str,
            runs: list[dict[str, Any]]) -> dict[str, Any]:
    """`result` with the case so far (its runs up to now) as its last case."""
    return {**result, "cases": [*result["cases"], {**case, "command": command,
                                                    "commit": _commit(), "runs": list(runs)}]}


def write(result: dict[str, Any], out: Path) -> None:
    md = ["# mtirl against the imitation library", "",
          "One training at a time on this machine (2 cores; the peer with 1 torch thread; "
          "mtirl with its defaults - 1 torch thread in the update, reacher2's MuJoCo slots "
          "stepped on both cores - and its variants in the rows marked so). The peer: "
          "imitation 1.0.1, Stable-Baselines3 PPO generator, the hyper-parameters of imitation's "
          "documented AIRL and GAIL examples (docs/algorithms/airl.rst, gail.rst; listed in "
          "peer.json), 8 environments, greedy evaluation on 40 random starts after every PPO "
          f"round of {ROUND:,} steps, its times without that evaluation. mtirl: defaults, both "
          "tasks trained at once, evaluated every 10 iterations (rows marked run.eval_every=K: "
          "every K; on grid2 an iteration is at most 3,200 steps, so every 5 iterations is at "
          "most 16,000 steps, the peer's interval, where every 10 is up to twice it); its times "
          "are given with its evaluation and recording (the wall clock of the run) and without "
          "them (as the peer's are taken). The same 30 expert demonstrations per task on both "
          "sides (the peer gets the task's 30). Held: the first of 3 evaluations in a row at the bar. "
          "Each case is one invocation of the script; its ratios compare runs of that invocation only.", ""]
    for case in result["cases"]:
        lines, extra = section(case, case["runs"])
        case.update(extra)
        md += lines + [""]
    out.mkdir(parents=True, exist_ok=True)
    (out / "peer.json").write_text(json.dumps(result, indent=2) + "\n")
    (out / "peer.md").write_text("\n".join(md))


if __name__ == "__main__":
    main()
