"""How much of the simulators' own speed training keeps: raw environment steps per second
against S-GAIL's training throughput, on grid2 and reacher2, plus a profile of the training loop
and the before/after of the hot spot fixed in reacher2's environment step.

    python benchmarks/limits.py [--repeats 5] [--iterations 40] [--out results/bench]

Everything is measured in this one invocation, one thing at a time. Raw rates: medians of
`repeats` measurements (random actions on the grid, a fixed action on the reacher; every slot
running throughout). Training throughput: environment steps (evaluation episodes not counted)
per second of wall time of a default S-GAIL run of `iterations` iterations, learning,
evaluation and recording included; median of 3 runs. Writes ``limits.json`` and ``limits.md``.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch
from common import machine, repeat, spread
from grid2_speed import env_steps_per_second
from gymnasium.envs.mujoco.reacher_v5 import ReacherEnv
from mtirl_tasks import reacher2
from mtirl_tasks.reacher2 import Reacher2
from reacher2_speed import single_rate, sync_reacher, vector_rate

from mtirl.runner import execute, resolve


def gymnasium_step(self, action):
    """reacher2's step before the fix: gymnasium's ReacherEnv.step (which computes its
    observation, reward and reward info through name lookups), then the success info."""
    action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    obs, reward, _, _, _ = ReacherEnv.step(self, action)
    self._t += 1
    last = self._t >= self.horizon
    tip = self.get_body_com("fingertip")[:2].copy()
    return obs, float(reward), False, last, self._info(tip, last)


@contextmanager
def step_before_fix():
    fast = reacher2.Reacher2Env.step
    reacher2.Reacher2Env.step = gymnasium_step
    try:
        yield
    finally:
        reacher2.Reacher2Env.step = fast


def training_rate(suite: str, iterations: int, runs: int = 3) -> dict[str, float]:
    rates = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(runs):
            s = execute(resolve("sgail", suite, 0, {"run.iterations": str(iterations)}), Path(tmp),
                        force=True)
            rates.append(s["env_steps"] / s["wall_time"])
    return spread(rates)


def profile(iterations: int) -> list[dict[str, Any]]:
    """Share of a reacher2 run's time by phase (cProfile, cumulative time of the entry points)."""
    prof = cProfile.Profile()
    with tempfile.TemporaryDirectory() as tmp:
        spec = resolve("sgail", "reacher2", 0, {"run.iterations": str(iterations)})
        prof.enable()
        execute(spec, Path(tmp))
        prof.disable()
    stats = pstats.Stats(prof).stats  # (file, line, name) -> (cc, nc, tt, ct, callers)
    total = sum(v[2] for v in stats.values())

    def cumulative(file_end: str, name: str) -> float:
        return sum(v[3] for (f, _, n), v in stats.items() if f.endswith(file_end) and n == name)

    rows = [
        ("environment step (SyncVectorEnv.step: MuJoCo + gymnasium + reacher2)",
         cumulative("sync_vector_env.py", "step")),
        ("  of which mj_step (MuJoCo itself)",
         sum(v[2] for (_, _, n), v in stats.items() if "mj_step" in n)),
        ("learning: algorithm update (discriminator, rewards, value, TRPO)",
         cumulative("adversarial_base.py", "update")),
        ("  of which the generator (value regression, TRPO)", cumulative("learner.py", "update")),
        ("policy actions during collection", cumulative("policies.py", "act")),
        ("evaluation (greedy and sampled episodes, distances)", cumulative("evaluation.py", "evaluate")),
        ("rendered episodes", cumulative("reacher2.py", "render")),
    ]
    return [{"phase": name, "seconds": sec, "share": sec / total} for name, sec in rows] + [
        {"phase": "total (profiled)", "seconds": total, "share": 1.0}]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--iterations", type=int, default=40)
    parser.add_argument("--out", type=Path, default=Path("results/bench"))
    parser.add_argument("--markdown-only", action="store_true",
                        help="rewrite limits.md from the limits.json already there")
    args = parser.parse_args()
    if args.markdown_only:
        write_markdown(json.loads((args.out / "limits.json").read_text()), args.out / "limits.md")
        return
    torch.set_num_threads(1)
    rows: list[dict[str, Any]] = []

    for batch in (2, 128, 1024, 16384):
        rows.append({"suite": "grid2", "what": f"raw GridVectorEnv, batch {batch}"}
                    | spread(env_steps_per_second(batch, args.repeats)))
        print(rows[-1], flush=True)
    grid_train = training_rate("grid2", args.iterations * 2)
    rows.append({"suite": "grid2", "what": "S-GAIL training (batch 128 = 64 per task)"} | grid_train)

    rows.append({"suite": "reacher2", "what": "raw Reacher-v5, single env (gym.make)"}
                | repeat(single_rate, args.repeats))
    env = sync_reacher(128)
    sync = repeat(lambda: vector_rate(env), args.repeats)
    env.close()
    rows.append({"suite": "reacher2", "what": "raw Reacher-v5, SyncVectorEnv of 128"} | sync)
    for label, ctx in (("before the fix", step_before_fix), ("after", None)):
        if ctx is None:
            env = Reacher2().make_env(64, 0)
            rate = repeat(lambda e=env: vector_rate(e), args.repeats)
        else:
            with ctx():
                env = Reacher2().make_env(64, 0)
                rate = repeat(lambda e=env: vector_rate(e), args.repeats)
        env.close()
        rows.append({"suite": "reacher2", "what": f"raw reacher2 env, SyncVectorEnv of 128, step {label}"}
                    | rate)
        print(rows[-1], flush=True)
    with step_before_fix():
        before = training_rate("reacher2", args.iterations)
    rows.append({"suite": "reacher2", "what": "S-GAIL training, step before the fix"} | before)
    after = training_rate("reacher2", args.iterations)
    rows.append({"suite": "reacher2", "what": "S-GAIL training (batch 128 = 64 per task)"} | after)
    phases = profile(args.iterations)

    grid_raw = next(r for r in rows if r["what"].endswith("batch 128"))
    ours_raw = rows[-3]
    result = {
        "machine": machine(),
        "command": f"python benchmarks/limits.py --repeats {args.repeats} --iterations {args.iterations}",
        "rows": rows, "profile": phases,
        "ratios": {
            "grid2 training / raw batch 128": grid_train["median"] / grid_raw["median"],
            "reacher2 training / raw Reacher-v5 SyncVectorEnv of 128": after["median"] / sync["median"],
            "reacher2 training / raw reacher2 env of 128": after["median"] / ours_raw["median"],
            "reacher2 training after / before the step fix": after["median"] / before["median"],
        },
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "limits.json").write_text(json.dumps(result, indent=2) + "\n")
    write_markdown(result, args.out / "limits.md")


def write_markdown(result: dict[str, Any], path: Path) -> None:
    rows, phases = result["rows"], result["profile"]
    iterations = result["command"].split("--iterations ")[-1]
    md = ["# Limits: simulator speed against training throughput", "",
          f"Command: `{result['command']}`", "",
          "| suite | what | steps/s (median) | min | max | repeats |", "|---|---|---:|---:|---:|---:|"]
    md += [f"| {r['suite']} | {r['what']} | {r['median']:,.0f} | {r['min']:,.0f} | {r['max']:,.0f} "
           f"| {r['repeats']} |" for r in rows]
    md += ["", "Ratios (medians from this run):", ""]
    md += [f"- {k}: {v:.3g}" for k, v in result["ratios"].items()]
    md += ["", f"## Where a reacher2 training run spends its time ({iterations} iterations, "
           "cProfile; indented rows are part of the row above)", "",
           "| phase | seconds | share |", "|---|---:|---:|"]
    md += [f"| {p['phase']} | {p['seconds']:.1f} | {p['share']:.0%} |" for p in phases]
    path.write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
