"""How the cost of an S-GAIL iteration grows with the number of tasks and with the episodes per
task: seconds per iteration (collect + update) and peak memory.

    python benchmarks/scaling.py [--iterations 4] [--repeats 3] [--only ROWS] [--out results/bench]

Each point runs in a fresh process (so that its peak resident memory is its own): the suite and
S-GAIL with defaults (and ``run.envs_per_task`` where the row says), the demonstrations from the
cache, `iterations` iterations of collect + update after one warm-up iteration; the point's
seconds per iteration are the median over its iterations, and the row's the median over
`repeats` processes. Peak memory is the process's maximum resident set (``ru_maxrss``), torch and
the simulators' libraries included; the row "import only" gives that baseline. A suite that
steps in worker processes (reacher2's and the mazes' stepping processes, Meta-World's own
environments) uses more than that: the last column adds their private pages to the process's
resident set (pages the workers share with it or with the libraries' files counted once), the
largest such sum sampled every 0.2 s (Linux). Writes
``scaling.{json,md}``. ``grid4`` is the example plugin package's suite: ``pip install
./examples/mtirl-example`` first.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from common import machine, spread

TASKS = [("grid2", 2), ("grid4", 4), ("maze2", 2), ("maze4", 4), ("mw-reach2", 2), ("mw-mt10", 10),
         ("mw-reach2+suite.stepping=metaworld", 2), ("mw-mt10+suite.stepping=metaworld", 10)]
"""Rows: a suite, optionally with ``+key=value`` overrides (Meta-World's own environments as the
baseline of the batched stepping)."""
EPISODES = [("grid2", (32, 64, 128, 256)), ("reacher2", (32, 64, 128, 256))]

CHILD = r"""
import json, resource, statistics, sys
sys.path.insert(0, sys.argv[4])  # benchmarks/, for common
if sys.argv[1] == "none":
    import mtirl.runner, torch  # the baseline: what every point imports before its suite
    print(json.dumps({"peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
    raise SystemExit
from common import sgail_iterations, split_variant
from mtirl.runner import resolve

suite_name, per_task, iterations = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
overrides = {"run.envs_per_task": str(per_task)} if per_task else {}
rows = sgail_iterations(suite_name, iterations + 1, overrides)[1:]  # the first is a warm-up
name, sets = split_variant(suite_name)
run = resolve("sgail", name, 0, sets | overrides).run
print(json.dumps({"seconds_per_iteration": statistics.median(r["collect_s"] + r["update_s"]
                                                             for r in rows),
                  "env_steps_per_iteration": sum(r["env_steps"] for r in rows) / iterations,
                  "envs_per_task": run.envs_per_task,
                  "episodes": rows[0]["episodes"],
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def _rollup_kb(pid: int, keys: tuple[str, ...]) -> int:
    """The sum of `keys` (kB) in ``/proc/<pid>/smaps_rollup`` (0 if the process is gone)."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            return sum(int(line.split()[1]) for line in f if line.split(":")[0] in keys)
    except OSError:
        return 0


def _tree_kb(pid: int) -> int:
    """Memory (kB) of process `pid` with its worker processes: its resident set plus each
    descendant's private pages (a forked worker's pages it still shares with `pid`, or with the
    libraries' files, are counted once, in `pid`'s resident set)."""
    children, todo = [], [pid]
    while todo:
        p = todo.pop()
        try:
            for task in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{task}/children") as f:
                    found = [int(x) for x in f.read().split()]
                children += found
                todo += found
        except OSError:  # (it ended meanwhile)
            pass
    return _rollup_kb(pid, ("Rss",)) + sum(_rollup_kb(c, ("Private_Clean", "Private_Dirty"))
                                           for c in children)


def point(suite: str, per_task: int, iterations: int) -> dict[str, Any]:
    """One point in a fresh process: its own peak resident set, and (Linux) the peak of
    :func:`_tree_kb`, its memory with its worker processes, sampled every 0.2 s from here."""
    proc = subprocess.Popen([sys.executable, "-c", CHILD, suite, str(per_task), str(iterations),
                             str(Path(__file__).resolve().parent)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    sampled = os.path.exists(f"/proc/{proc.pid}/smaps_rollup")
    peak_kb = 0
    out, err = "", ""
    while True:
        if sampled:
            peak_kb = max(peak_kb, _tree_kb(proc.pid))
        try:
            out, err = proc.communicate(timeout=0.2)
            break
        except subprocess.TimeoutExpired:
            continue
    if proc.returncode != 0:
        raise RuntimeError(f"{suite} ({per_task} per task) failed:\n{err[-2000:]}")
    result = json.loads(out.strip().splitlines()[-1])
    result["with_workers_mb"] = peak_kb / 1024 if sampled else None
    return result


def row(suite: str, per_task: int, iterations: int, repeats: int) -> dict[str, Any]:
    pts = [point(suite, per_task, iterations) for _ in range(repeats)]
    r = {"suite": suite, "envs_per_task": pts[0].get("envs_per_task"),
         "episodes": pts[0].get("episodes"),
         "env_steps_per_iteration": pts[0].get("env_steps_per_iteration"),
         "seconds_per_iteration": spread([p["seconds_per_iteration"] for p in pts]),
         "peak_mb": max(p["peak_mb"] for p in pts),
         "with_workers_mb": (None if pts[0]["with_workers_mb"] is None
                             else max(p["with_workers_mb"] for p in pts))}
    print(r, flush=True)
    return r


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path("results/bench"))
    parser.add_argument("--only", default="", help="comma-separated rows to measure (a suite "
                        "name with its overrides, as the table writes it); the other rows are "
                        "kept from the scaling.json already there")
    args = parser.parse_args()
    from mtirl import registry  # (torch-free)

    only = set(filter(None, args.only.split(",")))
    old_path = args.out / "scaling.json"
    old = json.loads(old_path.read_text()) if only and old_path.exists() else {}
    kept_tasks = {r["suite"]: r for r in old.get("by_tasks", [])}
    kept_episodes = {(r["suite"], r["envs_per_task"]): r for r in old.get("by_episodes", [])}
    wanted = {s.split("+")[0] for s, _ in TASKS + EPISODES if not only or s in only}
    missing = sorted(wanted - set(registry.entries("suite")))
    if missing:
        raise SystemExit(f"error: suite(s) {', '.join(missing)} not installed"
                         + (" (grid4: pip install ./examples/mtirl-example)"
                            if "grid4" in missing else ""))
    command = (f"python benchmarks/scaling.py --iterations {args.iterations} --repeats "
               f"{args.repeats}" + (f" --only {args.only}" if only else ""))
    baseline = point("none", 0, 0)["peak_mb"]
    by_tasks = [dict(row(s, 0, args.iterations, args.repeats), tasks=n, command=command)
                if not only or s in only else kept_tasks[s]
                for s, n in TASKS if not only or s in only or s in kept_tasks]
    by_episodes = [dict(row(s, k, args.iterations, args.repeats), command=command)
                   if not only or s in only else kept_episodes[(s, k)]
                   for s, ks in EPISODES for k in ks
                   if not only or s in only or (s, k) in kept_episodes]
    result = {"machine": machine(), "command": command, "import_only_peak_mb": baseline,
              "by_tasks": by_tasks, "by_episodes": by_episodes}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "scaling.json").write_text(json.dumps(result, indent=2) + "\n")

    def secs(r: dict[str, Any]) -> str:
        s = r["seconds_per_iteration"]
        return f"{s['median']:.3f} ({s['min']:.3f}-{s['max']:.3f})"

    commands = sorted({r.get("command", old.get("command", command))
                       for r in by_tasks + by_episodes})
    md = ["# Scaling: an S-GAIL iteration against tasks and episodes", "",
          "Commands: " + "; ".join(f"`{c}`" for c in commands) + " (a row marked * comes from "
          f"`{command}`, the others from the earlier commands). "
          f"{result['machine']['cpus']} CPUs, run defaults "
          "(1 torch thread). Seconds per iteration of collect + update, median (min-max) over "
          f"{args.repeats} processes; peak memory: the largest resident set of those processes "
          f"(a process that only imports torch and mtirl's runner peaks at "
          f"{baseline:.0f} MB); with workers: such a process's resident set plus its worker "
          "processes' private pages, the largest sum sampled every 0.2 s (pages they share "
          "counted once).", "",
          "## Against the number of tasks (each suite's default episodes per task)", "",
          "| suite | tasks | episodes per task | episodes | env steps per iteration | "
          "s per iteration | s per 1k env steps | peak memory (MB) | with workers (MB) |",
          "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    def tree(r: dict[str, Any]) -> str:
        return "-" if r.get("with_workers_mb") is None else f"{r['with_workers_mb']:.0f}"

    def star(r: dict[str, Any]) -> str:
        return " *" if only and r.get("command") == command else ""

    for r in by_tasks:
        md.append(f"| {r['suite']}{star(r)} | {r['tasks']} | {r['envs_per_task']} | {r['episodes']} | "
                  f"{r['env_steps_per_iteration']:,.0f} | {secs(r)} | "
                  f"{1000 * r['seconds_per_iteration']['median'] / r['env_steps_per_iteration']:.3f} "
                  f"| {r['peak_mb']:.0f} | {tree(r)} |")
    md += ["", "## Against the episodes per task", "",
           "| suite | episodes per task | env steps per iteration | s per iteration | "
           "s per 1k env steps | peak memory (MB) | with workers (MB) |",
           "|---|---:|---:|---:|---:|---:|---:|"]
    for r in by_episodes:
        md.append(f"| {r['suite']}{star(r)} | {r['envs_per_task']} | {r['env_steps_per_iteration']:,.0f} | "
                  f"{secs(r)} | "
                  f"{1000 * r['seconds_per_iteration']['median'] / r['env_steps_per_iteration']:.3f} "
                  f"| {r['peak_mb']:.0f} | {tree(r)} |")
    (args.out / "scaling.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
