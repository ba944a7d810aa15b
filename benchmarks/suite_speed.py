"""Throughput of suites that step in worker processes (Meta-World, PointMaze): raw environment
steps per second and S-GAIL's training throughput, with the environments stepped in this process
and in two worker processes.

    python benchmarks/suite_speed.py --suites maze2,maze4 --name pointmaze_speed [--repeats 5]
        [--iterations 5] [--slots K] [--out results/bench]

Everything is measured in this one invocation, one thing at a time, so ratios compare like with
like on a shared machine. Raw: `--slots` slots per task (default: the suite's training batch,
its ``envs_per_task``), random actions,
wall time of `--steps` lock-step steps after a reset (slots that finish stop stepping; counted
are the steps actually taken); median of `repeats`. Training: S-GAIL's collect + update loop for
`iterations` iterations from its initial policy (suite defaults; no evaluation, no recording),
its environment steps over its wall time; median of `repeats`. Demonstrations come from the
cache (generated first if absent, outside the timing). Writes ``<name>.{json,md}``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from common import machine, sgail_iterations, spread

from mtirl import registry
from mtirl.runner import resolve


def default_slots(suite_name: str) -> int:
    """The suite's training batch: episodes per task and iteration under its run defaults."""
    return resolve("sgail", suite_name, 0, {}).run.envs_per_task


def raw_rate(suite_name: str, workers: int, steps: int, slots: int) -> float:
    cls = registry.load_suite(suite_name)
    suite = cls(cls.Config(workers=workers))
    action_dim = suite.spec.action_dim
    env = suite.make_env(slots, seed=0)
    rng = np.random.default_rng(0)
    try:
        env.reset(seed=1)
        taken = 0
        running = np.ones(env.num_envs, dtype=bool)
        start = time.perf_counter()
        for _ in range(steps):
            _, _, term, trunc, _ = env.step(rng.uniform(-1, 1, (env.num_envs, action_dim)).astype(np.float32))
            taken += int(running.sum())
            running &= ~(term | trunc)
        return taken / (time.perf_counter() - start)
    finally:
        env.close()


def training_rate(suite_name: str, workers: int, iterations: int) -> float:
    """Environment steps per second of S-GAIL's collect + update (the runner's loop without its
    evaluators and sinks), on a suite built with `workers` worker processes."""
    rows = sgail_iterations(suite_name, iterations, {"suite.workers": str(workers)})
    return sum(r["env_steps"] for r in rows) / sum(r["collect_s"] + r["update_s"] for r in rows)


def main(suites: str = "", name: str = "", slots: int = 0) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--suites", default=suites, required=not suites)
    ap.add_argument("--name", default=name, required=not name, help="output file stem")
    ap.add_argument("--slots", type=int, default=slots,
                    help="raw slots per task (0: the suite's envs_per_task)")
    ap.add_argument("--out", type=Path, default=Path("results/bench"))
    args = ap.parse_args()
    script = "suite_speed.py" if not name else f"{name}.py"
    result = {"machine": machine(), "repeats": args.repeats, "iterations": args.iterations,
              "steps": args.steps, "suites": {}}
    for suite in args.suites.split(","):
        k = args.slots or default_slots(suite)
        row: dict = {"raw_slots_per_task": k}
        for workers in (0, 2):
            raw = [raw_rate(suite, workers, args.steps, k) for _ in range(args.repeats)]
            train = [training_rate(suite, workers, args.iterations) for _ in range(args.repeats)]
            row[f"workers{workers}"] = {"raw": spread(raw), "training": spread(train)}
            print(f"{suite} workers={workers}: raw {spread(raw)['median']:.0f}/s, "
                  f"training {spread(train)['median']:.0f}/s", flush=True)
        result["suites"][suite] = row
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"{args.name}.json").write_text(json.dumps(result, indent=2) + "\n")

    def cell(d: dict[str, float]) -> str:
        return f"{d['median']:,.0f} ({d['min']:,.0f}-{d['max']:,.0f})"

    command = (f"python benchmarks/{script} --repeats {args.repeats} --iterations {args.iterations}"
               + ("" if name else f" --suites {args.suites} --name {args.name}")
               + (f" --slots {args.slots}" if args.slots != slots else ""))
    lines = [f"# {args.suites.replace(',', ', ')}: environment steps per second", "",
             f"`{command}`; {machine()['cpus']} CPUs, torch threads 1. Median (min-max) of "
             f"{args.repeats}. Raw: the slots per task below, random actions, {args.steps} "
             "lock-step steps after a reset. Training: S-GAIL's collect + update loop from its "
             f"initial policy ({args.iterations} iterations, suite defaults), environment steps "
             "over wall time.", "",
             "| suite | raw slots per task | raw, 1 process | raw, 2 workers | ratio | training, "
             "1 process | training, 2 workers | ratio |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for suite, row in result["suites"].items():
        a, b = row["workers0"], row["workers2"]
        lines.append(f"| {suite} | {row['raw_slots_per_task']} | {cell(a['raw'])} | "
                     f"{cell(b['raw'])} | {b['raw']['median'] / a['raw']['median']:.2f} | "
                     f"{cell(a['training'])} | {cell(b['training'])} | "
                     f"{b['training']['median'] / a['training']['median']:.2f} |")
    (args.out / f"{args.name}.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
