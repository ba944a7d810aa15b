"""How close each suite's training comes to what this machine can do: the physics' own speed
(bare ``mj_step`` on one core and on both), the suite's vector env, collection and training
throughput, and the update's floor (its matmul FLOPs over the measured matmul rate).

    python benchmarks/limits.py [--repeats 5] [--iterations 5] [--suites grid2,reacher2,...]
        [--out results/bench]

Everything is measured in this one invocation, one thing at a time. Rates are medians of
`repeats` (min and max beside them).

- bare mj_step, 1 core: `slots` copies of each task's MuJoCo model (``MjData`` each), stepped in
  a Python loop of ``mj_step(model, data, frame_skip)`` from rest with zero controls: one call
  per environment step and nothing else (no observation, no reward).
- bare mj_step, 2 cores: the same in two processes at once, each with its own copies; the sum
  of their rates. This is the ceiling for anything that steps this model on this machine.
- env: the suite's own vector env as training builds it (``make_env(envs_per_task)``), random
  actions in [-1, 1], every slot to the horizon or its end; the steps alone, and with the reset
  before them (collection pays both: Meta-World's reset settles the hand for 50 x 5 physics
  steps).
- collection: ``mtirl.rollout.collect`` with S-GAIL's policy (policy forward passes and the
  padding bookkeeping included); training: S-GAIL's collect + update loop with the run defaults
  (no evaluation, no recording), both as environment steps per second, over `iterations`
  iterations after a first one left out (under ``generator.init=bc`` its update also clones the
  policy and warms the discriminator and V).
- limit: one iteration's environment steps over the update's one-thread floor plus the time bare
  two-core mj_step takes for those steps; training / limit is how much of it training keeps.
- update floor: the multiply-adds of every forward and backward pass of one S-GAIL update
  (counted from the networks' layer sizes and the batch's rows; a backward pass counts as two
  forward passes, a Hessian-vector product of TRPO as four) at the measured float32 matmul rate
  of a [4096, 128] x [128, 128] product.

Writes ``limits.json`` and ``limits.md``.

With ``--rounds R`` the suites are measured in alternation instead, round after round, each
round taking for every suite in turn the matmul rate, bare two-core mj_step, the env alone
(MuJoCo suites) and S-GAIL's training over `iterations` iterations, so that a slow spell of
this shared machine falls on the limit and on training alike. Reported per suite: training, the
limit and training / limit, the update against its floor and the env against bare mj_step,
each computed within its round, median (min-max) over rounds; and for a case ``X`` measured
beside ``X+suite.stepping=metaworld``, X's env and training over that baseline's, round by
round. For a batched Meta-World case each round also steps the Meta-World calls' own physics
(``sawyer_physics_rate`` in two processes) and gives the bound: :func:`limit_rate` with that
physics' rate in place of bare mj_step's, training with the update at its floor and collection
costing only those MuJoCo calls (no observation, reward, policy, reset or thread hand-off, each
of which only adds time, so nothing trains faster with this update), and that bound over the
baseline's training, the most any collection could win over Meta-World's own environments.
Writes ``NAME.{json,md}`` (``--name``, default ``limits_alternated``).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from common import machine, matmul_rate, sgail_iterations, span, split_variant, spread

from mtirl import registry
from mtirl.api import AlgorithmContext
from mtirl.demos import get_demos
from mtirl.rollout import collect
from mtirl.runner import resolve

SUITES = ("grid2", "reacher2", "reacher2+suite.stepping=threads", "maze2",
          "maze2+suite.stepping=threads", "maze4", "mw-reach2", "mw-reach2+suite.stepping=metaworld",
          "mw-push2", "mw-push2+suite.stepping=metaworld", "mw-mt10")
"""Rows: a suite, optionally with ``+key=value`` overrides."""
MUJOCO = {"reacher2", "maze2", "maze4", "mw-reach2", "mw-push2", "mw-mt10"}


# -- the physics alone --------------------------------------------------------------------------
def task_models(suite_name: str) -> list[tuple[Any, int]]:
    """(MjModel, frame skip) of each task's simulation, as the suite's environments build it."""
    if suite_name == "reacher2":
        from mtirl_tasks.reacher2 import Reacher2Env

        out = []
        for task in (0, 1):
            env = Reacher2Env(task)
            out.append((env.model, env.frame_skip))
        return out
    if suite_name.startswith("maze"):
        from mtirl_tasks.pointmaze import MazeTaskEnv

        n = 2 if suite_name == "maze2" else 4
        envs = [MazeTaskEnv(t, suite_name) for t in range(n)]
        return [(e.env.point_env.model, e.env.point_env.frame_skip) for e in envs]
    from mtirl_tasks.sawyer import SUITE_TASKS, SawyerTaskEnv

    envs = [SawyerTaskEnv(t, suite_name) for t in range(len(SUITE_TASKS[suite_name]()))]
    return [(e.env.model, e.env.frame_skip) for e in envs]


def bare_rate(suite_name: str, slots: int, steps: int) -> float:
    """Environment steps per second of bare mj_step over `slots` copies of each task's model."""
    import mujoco

    pairs = [(m, k, mujoco.MjData(m)) for m, k in task_models(suite_name) for _ in range(slots)]
    for m, _, d in pairs:
        mujoco.mj_forward(m, d)
    step = mujoco.mj_step
    start = time.perf_counter()
    for _ in range(steps):
        for m, k, d in pairs:
            step(m, d, k)
    return len(pairs) * steps / (time.perf_counter() - start)


def sawyer_physics_rate(suite_name: str, slots: int, steps: int, start: Any = None) -> float:
    """Environment steps per second of the MuJoCo calls alone that one Meta-World step makes,
    with random actions from the suite's own start states: mocap moved by the action (clipped
    to its box), the gripper's controls, ``mj_step(model, data, frame_skip)`` and the
    ``mj_forward`` after it; no observation, no reward. The same physics the suite's env steps,
    where :func:`bare_rate` steps from rest with zero controls (a cheaper simulation: no arm
    motion, no contacts)."""
    import mujoco
    from mtirl_tasks.sawyer import SUITE_TASKS, SawyerTaskEnv

    n_tasks = len(SUITE_TASKS[suite_name]())
    envs = [SawyerTaskEnv(t, suite_name) for t in range(n_tasks) for _ in range(slots)]
    for i, e in enumerate(envs):
        e.reset(seed=i)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, len(envs), 4))
    quat = np.array([1.0, 0.0, 1.0, 0.0])
    rows = [(e.env.model, e.env.data, e.env.frame_skip, e.env.mocap_low, e.env.mocap_high,
             int(e.env.model.body_mocapid[e.env.model.body("mocap").id])) for e in envs]
    if start is not None:
        start.wait()
    step, forward = mujoco.mj_step, mujoco.mj_forward
    t0 = time.perf_counter()
    for a in actions:
        for (m, d, k, lo, hi, j), ai in zip(rows, a):
            d.mocap_pos[j] = np.clip(d.mocap_pos[j] + ai[:3] / 100, lo, hi)
            d.mocap_quat[j] = quat
            d.ctrl[0], d.ctrl[1] = ai[3], -ai[3]
            step(m, d, k)
            forward(m, d)
    return len(envs) * steps / (time.perf_counter() - t0)


def _bare_worker(suite_name: str, slots: int, steps: int, barrier: Any, out: Any,
                 kind: str = "rest") -> None:
    torch.set_num_threads(1)
    if kind == "moving":
        out.put(sawyer_physics_rate(suite_name, slots, steps, barrier))
        return
    bare_rate(suite_name, slots, 2)  # build and warm up before the common start
    barrier.wait()
    out.put(bare_rate(suite_name, slots, steps))


def bare_rate_two_cores(suite_name: str, slots: int, steps: int, kind: str = "rest") -> float:
    """:func:`bare_rate` (``kind="rest"``) or :func:`sawyer_physics_rate` (``"moving"``) in two
    processes at once; the sum of their rates."""
    ctx = mp.get_context("spawn")
    barrier, out = ctx.Barrier(2), ctx.Queue()
    procs = [ctx.Process(target=_bare_worker, args=(suite_name, slots, steps, barrier, out, kind))
             for _ in range(2)]
    for p in procs:
        p.start()
    rates = [out.get() for _ in procs]
    for p in procs:
        p.join()
    return sum(rates)


# -- the suite's environment, collection, training -------------------------------------------------
def _setup(case: str, iterations: int, overrides: dict[str, str] | None = None):
    """`case` is a suite name with optional ``+key=value`` overrides."""
    suite_name, sets = split_variant(case)
    spec = resolve("sgail", suite_name, 0, sets | dict(overrides or {}), iterations=iterations)
    suite = registry.load_suite(suite_name)(spec.suite_config)
    return spec, suite


def env_rates(suite_name: str, episodes: int = 1) -> dict[str, float]:
    """The suite env's steps per second under random actions over `episodes` episodes of every
    slot (each from its own reset): ``env`` over the steps alone, ``env_with_reset`` with the
    resets that start them timed too (as collection pays it)."""
    spec, suite = _setup(suite_name, 1)
    env = suite.make_env(spec.run.envs_per_task, seed=0)
    rng = np.random.default_rng(0)
    discrete = suite.spec.discrete
    taken, stepping, total = 0, 0.0, 0.0
    try:
        for episode in range(episodes):
            reset_start = time.perf_counter()
            env.reset(seed=1 + episode * env.num_envs)
            running = np.ones(env.num_envs, dtype=bool)
            start = time.perf_counter()
            for _ in range(suite.spec.horizon):
                if discrete:
                    a = rng.integers(0, suite.spec.action_dim, env.num_envs)
                else:
                    a = rng.uniform(-1, 1, (env.num_envs, suite.spec.action_dim)).astype(np.float32)
                _, _, term, trunc, _ = env.step(a)
                taken += int(running.sum())
                running &= ~(np.asarray(term) | np.asarray(trunc))
                if not running.any():
                    break
            end = time.perf_counter()
            stepping += end - start
            total += end - reset_start
        return {"env": taken / stepping, "env_with_reset": taken / total}
    finally:
        env.close()


def loop_rates(suite_name: str, iterations: int,
               overrides: dict[str, str] | None = None) -> dict[str, float]:
    """Collection and collect + update throughput of S-GAIL with the run's thread settings."""
    # the first iteration is a warm-up: under generator.init=bc (the maze and Meta-World
    # suites' default) its update also clones the policy and warms the discriminator and V
    rows = sgail_iterations(suite_name, iterations + 1, overrides)[1:]
    steps = sum(r["env_steps"] for r in rows)
    collect_s, update_s = sum(r["collect_s"] for r in rows), sum(r["update_s"] for r in rows)
    return {"collection": steps / collect_s, "training": steps / (collect_s + update_s),
            "update_share": update_s / (collect_s + update_s),
            "update_ms_per_iteration": 1000 * update_s / iterations,
            "steps_per_iteration": steps / iterations}


def limit_rate(steps_per_iteration: float, floor_s: float, bare_2cores: float | None) -> float:
    """The machine's limit for the same work, environment steps per second: one iteration's
    steps over the update's one-thread FLOP floor plus the time bare two-core ``mj_step`` takes
    for those steps (none for a suite without MuJoCo)."""
    physics_s = steps_per_iteration / bare_2cores if bare_2cores else 0.0
    return steps_per_iteration / (floor_s + physics_s)


# -- the update's floor -------------------------------------------------------------------------
def _macs(module: torch.nn.Module) -> int:
    return sum(m.in_features * m.out_features for m in module.modules()
               if isinstance(m, torch.nn.Linear))


def matmul_gflops(threads: int, repeats: int) -> float:
    """The median of `repeats` float32 matmul rates (:func:`common.matmul_rate`, 200 products
    each) on `threads` threads."""
    return statistics.median(matmul_rate(threads, 200, warm=20 if i == 0 else 0)
                             for i in range(repeats))


def update_flops(suite_name: str) -> dict[str, float]:
    """Multiply-adds of one S-GAIL update at the suite's default batch (see the module doc)."""
    spec, suite = _setup(suite_name, 2)
    demos, _ = get_demos(suite, spec.run.demos, spec.run.demo_seed, spec.run.terminal)
    algo = registry.load_algorithm("sgail")(AlgorithmContext(suite.spec, 0, 2), spec.algo_config)
    env = suite.make_env(spec.run.envs_per_task, 0)
    task = torch.as_tensor(np.asarray(env.task_ids), dtype=torch.int64)
    batch = collect(env, algo.policy(), algo.context(task), horizon=suite.spec.horizon,
                    terminal=spec.run.terminal, deterministic=False,
                    generator=torch.Generator().manual_seed(0), seed=0)
    env.close()
    return flops_of(algo, batch, demos, spec.algo_config)


def flops_of(algo: Any, batch: Any, demos: Any, cfg: Any) -> dict[str, float]:
    """FLOPs of one S-GAIL update of `algo` (its config `cfg`) on `batch` against `demos`."""
    g = cfg.generator
    d, p, v = _macs(algo.disc), _macs(algo.learner.policy), _macs(algo.learner.value)
    rg, re = int(batch.valid.sum()), int(demos.valid.sum())
    acted, rows_v = int(batch.acted.sum()), batch.obs.shape[0] * batch.obs.shape[1]
    fvp = min(g.fvp_samples, acted) if g.fvp_samples > 0 else acted
    parts = {
        "discriminator steps": cfg.disc_steps * (rg + re) * 3 * d,
        "log pi for the discriminator": (rg + re) * p,
        "rewards and discriminator metrics": (rg + re) * d + rg * p,
        "values for GAE": rows_v * v,
        "value regression": g.value_epochs * rg * 3 * v,
        "TRPO gradient and old policy": acted * p * 4,
        "TRPO Fisher-vector products": fvp * p * (2 + 2 + 4 * (g.cg_iters + 1)),
        "TRPO line search (one trial) and entropy": acted * p * 3,
    }
    return {k: 2.0 * val for k, val in parts.items()}  # FLOPs


# -- report ------------------------------------------------------------------------------------
def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--iterations", type=int, default=5)
    parser.add_argument("--suites", default=",".join(SUITES))
    parser.add_argument("--slots", type=int, default=32, help="bare mj_step copies per task")
    parser.add_argument("--bare-steps", type=int, default=100)
    parser.add_argument("--out", type=Path, default=Path("results/bench"))
    parser.add_argument("--markdown-only", action="store_true",
                        help="rewrite limits.md from the limits.json already there")
    parser.add_argument("--rounds", type=int, default=0,
                        help="measure the suites in alternation, this many rounds")
    parser.add_argument("--name", default="limits_alternated",
                        help="the alternated measurement's file name")
    parser.add_argument("--physics-slots", type=int, default=4,
                        help="--rounds: Meta-World envs per task (in each of two processes) "
                             "stepped for the calls' own physics and the bound; 0 skips it")
    parser.add_argument("--physics-steps", type=int, default=200)
    parser.add_argument("--env-episodes", type=int, default=1,
                        help="--rounds: episodes of every slot in each round's env measurement")
    args = parser.parse_args()
    if args.rounds:
        alternated(args)
        return
    if args.markdown_only:
        write_markdown(json.loads((args.out / "limits.json").read_text()), args.out / "limits.md")
        return
    torch.set_num_threads(1)
    suites = args.suites.split(",")
    old_path = args.out / "limits.json"
    kept = {}  # rows of other suites from an earlier invocation, when only some are measured
    if args.suites != ",".join(SUITES) and old_path.exists():
        old = json.loads(old_path.read_text())
        kept = {k: {"command": old["command"], "matmul_gflops": old["matmul_gflops"]} | v
                for k, v in old["suites"].items() if k not in suites}
    result: dict[str, Any] = {
        "machine": machine(),
        "command": f"python benchmarks/limits.py --repeats {args.repeats} --iterations "
                   f"{args.iterations}"
                   + (f" --suites {args.suites}" if args.suites != ",".join(SUITES) else ""),
        "matmul_gflops": {"1 thread": matmul_gflops(1, args.repeats),
                          "2 threads": matmul_gflops(2, args.repeats)},
        "suites": dict(kept)}
    print(result["matmul_gflops"], flush=True)
    bare: dict[str, dict[str, Any]] = {}
    for name in suites:
        row: dict[str, Any] = {}
        base = name.split("+")[0]
        if base in MUJOCO:
            if base not in bare:
                bare[base] = {
                    "bare_1core": spread([bare_rate(base, args.slots, args.bare_steps)
                                          for _ in range(args.repeats)]),
                    "bare_2cores": spread([bare_rate_two_cores(base, args.slots, args.bare_steps)
                                           for _ in range(args.repeats)])}
                if base.startswith("mw-"):
                    bare[base]["physics_2cores"] = spread([
                        bare_rate_two_cores(base, args.slots // 2, args.bare_steps, "moving")
                        for _ in range(args.repeats)])
            row |= bare[base]
        envs = [env_rates(name) for _ in range(args.repeats)]
        for key in ("env", "env_with_reset"):
            row[key] = spread([x[key] for x in envs])
        loops = [loop_rates(name, args.iterations) for _ in range(args.repeats)]
        for key in ("collection", "training", "update_share", "update_ms_per_iteration",
                    "steps_per_iteration"):
            row[key] = spread([x[key] for x in loops])
        if name in ("grid2", "reacher2"):
            fast = [loop_rates(name, args.iterations, {"run.update_threads": "0"})
                    for _ in range(args.repeats)]
            for key in ("training", "update_ms_per_iteration"):
                row[f"{key}_update_threads_0"] = spread([x[key] for x in fast])
        flops = update_flops(name)
        row["update_flops"] = flops
        total = sum(flops.values())
        row["update_floor_ms"] = {
            t: 1000 * total / (result["matmul_gflops"][t] * 1e9) for t in result["matmul_gflops"]}
        bare2 = row.get("bare_2cores", {}).get("median")
        row["limit"] = limit_rate(row["steps_per_iteration"]["median"],
                                  row["update_floor_ms"]["1 thread"] / 1000, bare2)
        result["suites"][name] = {"command": result["command"],
                                  "matmul_gflops": result["matmul_gflops"]} | row
        print(name, {k: (v["median"] if isinstance(v, dict) and "median" in v else v)
                     for k, v in row.items()}, flush=True)
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "limits.json").write_text(json.dumps(result, indent=2) + "\n")
    write_markdown(result, args.out / "limits.md")


BASELINE = "+suite.stepping=metaworld"
"""A case with this override is the same-round baseline of the case without it."""


def pair_ratios(rows: dict[str, list[dict[str, float]]]) -> list[dict[str, Any]]:
    """For each case ``X`` measured beside ``X+suite.stepping=metaworld``: its env and training
    rates over the baseline's, round by round; and where the rounds have it, the case's
    ``bound`` (the limit at the Meta-World calls' own physics, see the module docstring) over
    the baseline's training: the most any collection could give over Meta-World's own
    environments with this update."""
    out = []
    for name, rs in rows.items():
        if not name.endswith(BASELINE) or name[: -len(BASELINE)] not in rows:
            continue
        case = name[: -len(BASELINE)]
        per = [{key: c[key] / b[src] for key, src in
                (("env", "env"), ("training", "training"), ("bound", "training"))
                if c.get(key) and b.get(src)}
               for c, b in zip(rows[case], rs)]
        out.append({"case": case, "baseline": name}
                   | {key: spread([p[key] for p in per]) for key in ("env", "training", "bound")
                      if all(key in p for p in per)})
    return out


def alternated(args: argparse.Namespace) -> None:
    """``--rounds``: the suites in alternation, training against the limit within each round."""
    torch.set_num_threads(1)
    suites = args.suites.split(",")
    flops = {name: sum(update_flops(name).values()) for name in suites}
    rows: dict[str, list[dict[str, float]]] = {name: [] for name in suites}
    for round_ in range(args.rounds):
        for name in suites:
            base = name.split("+")[0]
            mm = matmul_rate(1, 200, warm=20)
            bare2 = (bare_rate_two_cores(base, args.slots, args.bare_steps) if base in MUJOCO
                     else None)
            # the Meta-World calls' own physics, once a round for the batched case (its
            # baseline steps the same physics)
            physics = (bare_rate_two_cores(base, args.physics_slots, args.physics_steps, "moving")
                       if base.startswith("mw-") and name == base and args.physics_slots > 0
                       else None)
            env = env_rates(name, args.env_episodes)["env"] if base in MUJOCO else None
            loop = loop_rates(name, args.iterations)
            floor_s = flops[name] / (mm * 1e9)
            limit = limit_rate(loop["steps_per_iteration"], floor_s, bare2)
            row = {"matmul_gflops": mm, "bare_2cores": bare2 or 0.0,
                   "env": env or 0.0, "env_over_bare": env / bare2 if env else 0.0,
                   "training": loop["training"], "limit": limit,
                   "training_over_limit": loop["training"] / limit,
                   "update_ms": loop["update_ms_per_iteration"],
                   "floor_ms": 1000 * floor_s,
                   "update_over_floor": loop["update_ms_per_iteration"] / 1000 / floor_s}
            if physics:
                row |= {"physics_2cores": physics, "env_over_physics": env / physics,
                        "bound": limit_rate(loop["steps_per_iteration"], floor_s, physics)}
            rows[name].append(row)
            print(f"round {round_ + 1}/{args.rounds} {name}: training {loop['training']:,.0f}/s, "
                  f"{rows[name][-1]['training_over_limit']:.0%} of the limit, update "
                  f"{rows[name][-1]['update_over_floor']:.2f}x its floor"
                  + (f", env {env / bare2:.0%} of bare mj_step" if env else "")
                  + (f", bound {row['bound']:,.0f}/s" if physics else ""), flush=True)
    command = (f"python benchmarks/limits.py --suites {args.suites} --rounds {args.rounds} "
               f"--iterations {args.iterations}"
               + (f" --env-episodes {args.env_episodes}" if args.env_episodes != 1 else ""))
    result = {"machine": machine(), "command": command, "update_gflop": {
        k: v / 1e9 for k, v in flops.items()}, "suites": {
        name: {key: spread([r[key] for r in rs]) for key in rs[0]} | {"rounds": rs}
        for name, rs in rows.items()}, "pairs": pair_ratios(rows)}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"{args.name}.json").write_text(json.dumps(result, indent=1) + "\n")

    md = ["# Limits, measured in alternation", "",
          f"Command: `{command}`. {result['machine']['cpus']} CPUs. In every round each suite "
          "in turn: the float32 matmul rate ([4096, 128] x [128, 128], one thread), bare "
          "two-core mj_step, then S-GAIL's collect + update loop (run defaults, no evaluation); "
          "the limit and both ratios are taken within the round. Median (min-max) over rounds.",
          "", "| suite | matmul GFLOP/s | bare mj_step, 2 cores | training (steps/s) | limit "
          "(steps/s) | training / limit | update (ms) | floor (ms) | update / floor |",
          "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, r in result["suites"].items():
        bare = span(r["bare_2cores"], ",.0f") if name.split("+")[0] in MUJOCO else "-"
        md.append(f"| {name} | {span(r['matmul_gflops'], '.1f')} | {bare} | "
                  f"{span(r['training'], ',.0f')} | {span(r['limit'], ',.0f')} | "
                  f"{span(r['training_over_limit'], '.0%')} | {span(r['update_ms'], '.0f')} | "
                  f"{span(r['floor_ms'], '.0f')} | {span(r['update_over_floor'], '.2f')} |")
    md += ["", "limit = steps per iteration / (the update's FLOP floor on one thread at the "
           "round's matmul rate + those steps at the round's bare two-core mj_step)."]
    if any(name.split("+")[0] in MUJOCO for name in suites):
        episodes = ("one episode" if args.env_episodes == 1 else
                    f"{args.env_episodes} episodes, each from its own reset,")
        md += ["", f"env: the suite env alone under random actions ({episodes} of every slot, "
               "the resets not timed), against the same round's bare two-core mj_step.", "",
               "| suite | env (steps/s) | env / bare mj_step |", "|---|---:|---:|"]
        md += [f"| {name} | {span(r['env'], ',.0f')} | {span(r['env_over_bare'], '.0%')} |"
               for name, r in result["suites"].items() if name.split("+")[0] in MUJOCO]
    physical = {name: r for name, r in result["suites"].items() if "bound" in r}
    if physical:
        md += ["", "The Meta-World calls' own physics: the MuJoCo calls alone that the suite's "
               "step makes (mocap and gripper set from a random action, `mj_step` of the frame "
               "skip, then the `mj_forward` that Meta-World's step ends with, whose solve also "
               "leaves the next step's warm start, so a faithful env cannot drop it), in two "
               "processes from the suite's own starts, in the same round. bound = steps per "
               "iteration / (the update's floor + those steps at that physics' pace): what "
               "training would reach with the update at its floor and collection costing "
               "nothing but its physics (no observation, reward, policy or reset).", "",
               "| suite | the calls' physics, 2 cores | env / that physics | training | bound "
               "| training / bound |", "|---|---:|---:|---:|---:|---:|"]
        md += [f"| {name} | {span(r['physics_2cores'], ',.0f')} | "
               f"{span(r['env_over_physics'], '.0%')} | {span(r['training'], ',.0f')} | "
               f"{span(r['bound'], ',.0f')} | "
               f"{statistics.median(x['training'] / x['bound'] for x in r['rounds']):.0%} |"
               for name, r in physical.items()]
    if result["pairs"]:
        md += ["", "Against a baseline case in the same round (a case and the same case with "
               "`suite.stepping=metaworld`, Meta-World's own environments): the ratio of the "
               "two within each round, median (min-max) over rounds.", "",
               "| case | baseline | env, ratio | training, ratio | bound / baseline's "
               "training |", "|---|---|---:|---:|---:|"]
        md += [f"| {p['case']} | {p['baseline']} | {span(p['env'], '.2f')}x | "
               f"{span(p['training'], '.2f')}x | "
               + (f"{span(p['bound'], '.2f')}x |" if "bound" in p else "- |")
               for p in result["pairs"]]
    if any(n.split("+")[0] == "grid2" for n in suites):
        md += ["", "grid2's floor counts every row of the batch, while its networks evaluate each "
               "distinct (s, c) row once (`run.unique_rows`), so its update runs under that "
               "floor and its limit is no limit."]
    (args.out / f"{args.name}.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


def held_back(r: dict[str, Any]) -> str:
    """Where the loop's time goes, from the measured rates: the update's share of collect +
    update, the part of collection spent outside the env's own reset and stepping (policy
    forward passes, padding bookkeeping), the reset's share of the env's time (rows measured
    with it), and the env's rate against the physics' on both cores."""
    env = r.get("env_with_reset", r["env"])["median"]
    share = 1 - r["collection"]["median"] / env
    parts = [f"update {r['update_share']['median']:.0%} of the loop",
             f"policy and bookkeeping {share:.0%} of collection" if share >= 0 else
             f"collection {-share:.0%} faster than the env under random actions (the policy's "
             "episodes step cheaper physics)"]
    if "env_with_reset" in r:
        parts.append(f"the env's reset {1 - env / r['env']['median']:.0%} of its time")
    if r.get("bare_2cores"):
        parts.append(f"env at {r['env']['median'] / r['bare_2cores']['median']:.0%} of the "
                     "2-core physics")
    if r.get("physics_2cores"):
        parts.append(f"and at {r['env']['median'] / r['physics_2cores']['median']:.0%} of the same "
                     "calls' physics under random actions")
    return "; ".join(parts)


def write_markdown(result: dict[str, Any], path: Path) -> None:
    commands: dict[str, list[str]] = {}
    for name, r in result["suites"].items():
        commands.setdefault(r.get("command", result["command"]), []).append(name)
    md = ["# Limits: what each suite's training keeps of the machine's speed", "",
          f"{result['machine']['cpus']} CPUs. Environment steps per second, median (min-max) "
          "over the repeats; see the script's docstring for what each column steps. Rows of one "
          "command were measured in one invocation; compare rows across commands with care "
          "(this machine is shared).", ""]
    for command, names in commands.items():
        mm = next(result["suites"][n].get("matmul_gflops", result["matmul_gflops"]) for n in names)
        md.append(f"- `{command}`: {', '.join(names)} (float32 matmul [4096, 128] x [128, 128]: "
                  f"{mm['1 thread']:.1f} GFLOP/s on 1 thread, {mm['2 threads']:.1f} on 2)")
    md += ["",
          "| suite | bare mj_step, 1 core | bare mj_step, 2 cores | suite env | collection | "
          "training | limit | training / limit | training / bare 2 cores | "
          "collection / bare 2 cores | update share | where the time goes |",
          "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for name, r in result["suites"].items():
        bare2 = r.get("bare_2cores")
        frac_t = f"{r['training']['median'] / bare2['median']:.0%}" if bare2 else "-"
        frac_c = f"{r['collection']['median'] / bare2['median']:.0%}" if bare2 else "-"
        limit = f"{r['limit']:,.0f}" if "limit" in r else "-"
        frac_l = f"{r['training']['median'] / r['limit']:.0%}" if "limit" in r else "-"
        md.append(f"| {name} | {span(r.get('bare_1core'))} | {span(bare2)} | {span(r['env'])} | "
                  f"{span(r['collection'])} | {span(r['training'])} | {limit} | {frac_l} | "
                  f"{frac_t} | {frac_c} | {r['update_share']['median']:.0%} | {held_back(r)} |")
    md += ["", "limit = steps per iteration / (the update's FLOP floor on one thread + those "
           "steps at bare two-core mj_step): what this machine could do for the same work."]
    moving = {n: r for n, r in result["suites"].items() if r.get("physics_2cores")}
    if moving:
        md += ["", "Meta-World's physics for the same work: the MuJoCo calls one Meta-World step "
               "makes (mocap moved by a random action, `mj_step` x 5, the `mj_forward` after it), "
               "from the suite's start states, on two cores (two processes), against bare "
               "`mj_step` from rest with zero controls:", "",
               "| suite | bare mj_step from rest, 2 cores | the step's MuJoCo calls, random "
               "actions, 2 cores | suite env | env / those calls |", "|---|---:|---:|---:|---:|"]
        for name, r in moving.items():
            md.append(f"| {name} | {span(r['bare_2cores'])} | {span(r['physics_2cores'])} | "
                      f"{span(r['env'])} | "
                      f"{r['env']['median'] / r['physics_2cores']['median']:.0%} |")
    md += ["", "## The update's floor (S-GAIL, one iteration at the suite's default batch)", "",
           "| suite | update FLOPs | floor at 1 thread (ms) | measured, 1 thread (ms) | "
           "floor at 2 threads (ms) | measured, `run.update_threads=0` (ms) | training, "
           "`run.update_threads=0` |", "|---|---:|---:|---:|---:|---:|---:|"]
    for name, r in result["suites"].items():
        if "update_flops" not in r:
            continue
        total = sum(r["update_flops"].values())
        fl = r["update_floor_ms"]
        fast = r.get("update_ms_per_iteration_update_threads_0")
        fast_ms = f"{fast['median']:.0f}" if fast else "-"
        md.append(f"| {name} | {total / 1e9:.2f} G | {fl['1 thread']:.0f} | "
                  f"{r['update_ms_per_iteration']['median']:.0f} | {fl['2 threads']:.0f} | "
                  f"{fast_ms} | {span(r.get('training_update_threads_0'))} |")
    for name, r in result["suites"].items():
        if "update_flops" in r:
            total = sum(r["update_flops"].values())
            md += ["", f"{name}: " + ", ".join(f"{k} {v / total:.0%}"
                                              for k, v in r["update_flops"].items()) + "."]
    path.write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
