"""Collection with this checkout's ``mtirl.rollout.collect`` against another checkout's, timed in
alternation on the same env, policy and seeds, so that a slower spell of this shared machine
falls on both alike.

    python benchmarks/collect_ab.py --tree ../old [--suites grid2,reacher2,mw-reach2]
        [--rounds 20] [--out results/bench] [--name collect_ab]

TREE's ``mtirl/rollout.py`` is loaded as a module of its own beside this checkout's (it imports
this checkout's ``mtirl.api``, so the two must share that contract). Each round collects one
batch with each, in turn, from S-GAIL's initial policy under the run defaults (``run.threads``
while collecting, as the runner does); the batches of the two are checked equal, tensor by
tensor. Reported per suite: each side's seconds per batch, median (min-max) over rounds, and the
median over rounds of this checkout's time over TREE's in the same round. Writes
``NAME.{json,md}``.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import time
from pathlib import Path

import numpy as np
import torch
from common import machine, sgail_setup, span, spread

from mtirl import rollout


def load_other(tree: Path):
    spec = importlib.util.spec_from_file_location("other_rollout", tree / "mtirl" / "rollout.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def measure(case: str, rounds: int, other) -> dict:
    spec, suite, _, algo = sgail_setup(case, 1)
    torch.set_num_threads(spec.run.threads)
    env = suite.make_env(spec.run.envs_per_task, 0)
    task = torch.as_tensor(np.asarray(env.task_ids), dtype=torch.int64)
    sides = {"this": rollout.collect, "tree": other.collect}
    times: dict[str, list[float]] = {k: [] for k in sides}
    try:
        for r in range(rounds + 1):  # the first round warms both up and is left out
            batches = {}
            for name, fn in sides.items():
                gen = torch.Generator().manual_seed(r)
                start = time.perf_counter()
                batches[name] = fn(env, algo.policy(), algo.context(task),
                                   horizon=suite.spec.horizon, terminal=spec.run.terminal,
                                   deterministic=False, generator=gen, seed=r)
                if r:
                    times[name].append(time.perf_counter() - start)
            for f in dataclasses.fields(batches["this"]):
                a, b = getattr(batches["this"], f.name), getattr(batches["tree"], f.name)
                if not torch.equal(a, b):
                    raise SystemExit(f"{case}: the two collections differ in {f.name}")
    finally:
        env.close()
        torch.set_num_threads(1)
    ratios = [a / b for a, b in zip(times["this"], times["tree"])]
    return {"steps": batches["this"].env_steps, "this_s": spread(times["this"]),
            "tree_s": spread(times["tree"]), "ratio": spread(ratios)}


def _ms(d: dict[str, float]) -> dict[str, float]:
    return {k: v * 1e3 for k, v in d.items() if k != "repeats"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tree", type=Path, required=True)
    parser.add_argument("--suites", default="grid2,reacher2,mw-reach2")
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument("--out", type=Path, default=Path("results/bench"))
    parser.add_argument("--name", default="collect_ab")
    args = parser.parse_args()
    other = load_other(args.tree)
    rows = {}
    for case in args.suites.split(","):
        rows[case] = measure(case, args.rounds, other)
        r = rows[case]
        print(f"{case}: {r['this_s']['median'] * 1e3:.1f} ms against "
              f"{r['tree_s']['median'] * 1e3:.1f} ms, {r['ratio']['median']:.3f}x", flush=True)
    command = (f"python benchmarks/collect_ab.py --tree {args.tree} --suites {args.suites} "
               f"--rounds {args.rounds}")
    result = {"machine": machine(), "command": command, "suites": rows}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"{args.name}.json").write_text(json.dumps(result, indent=1) + "\n")
    md = ["# Collection, this checkout against another, alternated", "",
          f"Command: `{command}`. S-GAIL's initial policy, run defaults; in every round one "
          "batch with each, the same seed, checked equal tensor by tensor. Median (min-max) over "
          "rounds.", "",
          "| suite | env steps per batch | this checkout, ms | the other, ms | this / the other, "
          "per round |", "|---|---:|---:|---:|---:|"]
    for case, r in rows.items():
        this, tree = _ms(r["this_s"]), _ms(r["tree_s"])
        md.append(f"| {case} | {r['steps']:,} | {span(this, '.1f')} | {span(tree, '.1f')} | "
                  f"{span(r['ratio'], '.3f')} |")
    (args.out / f"{args.name}.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
