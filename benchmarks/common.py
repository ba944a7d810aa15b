"""Helpers the benchmark scripts share: medians of repeated timings, S-GAIL runs to the bar."""

from __future__ import annotations

import copy
import os
import platform
import statistics
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mtirl import registry
from mtirl.api import available_cores
from mtirl.demos import get_demos
from mtirl.rollout import collect
from mtirl.runner import build_algorithm, execute, resolve


def machine() -> dict[str, Any]:
    return {"python": platform.python_version(), "torch": torch.__version__,
            "cpus": os.cpu_count(), "torch_threads": 1}


def spread(rates: list[float]) -> dict[str, float]:
    return {"median": statistics.median(rates), "min": min(rates), "max": max(rates),
            "repeats": len(rates)}


def span(d: dict[str, float] | None, fmt: str = ",.0f") -> str:
    """A :func:`spread` as ``median (min-max)`` in the format `fmt`; ``-`` for none."""
    if not d:
        return "-"
    return f"{d['median']:{fmt}} ({d['min']:{fmt}}-{d['max']:{fmt}})"


def split_variant(text: str) -> tuple[str, dict[str, str]]:
    """``name+key=value+...`` (an algorithm or suite with overrides) -> (name, overrides)."""
    name, *sets = text.split("+")
    return name, dict(x.split("=", 1) for x in sets)


def sgail_setup(case: str, iterations: int, overrides: Mapping[str, str] | None = None):
    """S-GAIL on the suite `case` (a suite name with optional ``+key=value`` overrides) as a run
    builds it, without evaluators or sinks: ``(spec, suite, demos, algo)``. Demonstrations come
    from the cache (generated first if absent)."""
    name, sets = split_variant(case)
    spec = resolve("sgail", name, 0, sets | dict(overrides or {}), iterations=iterations)
    suite = registry.load_suite(name)(spec.suite_config)
    demos, _ = get_demos(suite, spec.run.demos, spec.run.demo_seed, spec.run.terminal)
    algo = build_algorithm(registry.load_algorithm("sgail"), spec, suite)
    return spec, suite, demos, algo


def sgail_batches(spec: Any, suite: Any, algo: Any, iterations: int) -> Iterator[Any]:
    """Each iteration's batch of `algo`'s policy, as training collects it, on an env of `suite`
    made now (seed 0; the iteration is the collection seed); the caller updates between
    batches, or not. Closing the iterator (or exhausting it) closes the env."""
    env = suite.make_env(spec.run.envs_per_task, 0)
    task = torch.as_tensor(np.asarray(env.task_ids), dtype=torch.int64)
    gen = torch.Generator().manual_seed(0)

    def batches() -> Iterator[Any]:
        try:
            for it in range(iterations):
                yield collect(env, algo.policy(), algo.context(task), horizon=suite.spec.horizon,
                              terminal=spec.run.terminal, deterministic=False, generator=gen,
                              seed=it)
        finally:
            env.close()

    return batches()


def sgail_iterations(case: str, iterations: int,
                     overrides: Mapping[str, str] | None = None) -> list[dict[str, float]]:
    """S-GAIL's collect + update loop on the suite `case` (:func:`sgail_setup`), the run's
    settings (``run.threads`` while collecting, ``run.update_threads`` in the update, as the
    runner does); per iteration its ``collect_s``, ``update_s``, ``env_steps`` and
    ``episodes``. The demonstrations are loaded outside the timing."""
    spec, suite, demos, algo = sgail_setup(case, iterations, overrides)
    run = spec.run
    update_threads = run.update_threads or available_cores()
    torch.set_num_threads(run.threads)
    rows = []
    batches = sgail_batches(spec, suite, algo, iterations)
    try:
        for _ in range(iterations):
            t0 = time.perf_counter()
            batch = next(batches)
            t1 = time.perf_counter()
            torch.set_num_threads(update_threads)
            algo.update(demos, batch)
            torch.set_num_threads(run.threads)
            rows.append({"collect_s": t1 - t0, "update_s": time.perf_counter() - t1,
                         "env_steps": batch.env_steps, "episodes": batch.n_episodes})
    finally:
        batches.close()
    return rows


def matmul_rate(threads: int = 1, products: int = 100, warm: int = 0) -> float:
    """GFLOP/s of `products` float32 products [4096, 128] x [128, 128] on `threads` torch
    threads, now (after `warm` untimed ones); the thread count is 1 again afterwards."""
    torch.set_num_threads(threads)
    try:
        a, b = torch.randn(4096, 128), torch.randn(128, 128)
        for _ in range(warm):
            a @ b
        start = time.perf_counter()
        for _ in range(products):
            a @ b
        return products * 2 * 4096 * 128 * 128 / (time.perf_counter() - start) / 1e9
    finally:
        torch.set_num_threads(1)


class SavedUpdate:
    """S-GAIL on `case` (:func:`sgail_setup`) after two iterations of collect + update (out of
    the start), with its third batch and its state saved: :meth:`restore` puts that state back,
    :meth:`timed` restores it and times one update on that batch."""

    def __init__(self, case: str) -> None:
        self.spec, self.suite, self.demos, self.algo = sgail_setup(case, 3)
        for it, batch in enumerate(sgail_batches(self.spec, self.suite, self.algo, 3)):
            if it < 2:  # leave the start; the third iteration's batch is the one timed
                self.algo.update(self.demos, batch)
        self.batch = batch
        self.state, self.iteration = copy.deepcopy(self.algo.state_dict()), self.algo.iteration

    def restore(self) -> None:
        self.algo.load_state_dict(copy.deepcopy(self.state))
        self.algo.iteration = self.iteration

    def timed(self) -> float:
        """Seconds of one update from the saved state."""
        self.restore()
        start = time.perf_counter()
        self.algo.update(self.demos, self.batch)
        return time.perf_counter() - start


def repeat(fn: Callable[[], float], repeats: int) -> dict[str, float]:
    """Median, min and max of `fn()` (a rate) over `repeats` calls."""
    return spread([fn() for _ in range(repeats)])


def train_to_bar(algo: str, suite: str, seeds: Iterable[int],
                 overrides: Mapping[str, str] | None = None) -> list[dict[str, Any]]:
    """Default runs of `algo` on `suite`, one at a time; what each summary says about the bar."""
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            summary = execute(resolve(algo, suite, seed, dict(overrides or {})), Path(tmp))
            runs.append({"seed": seed, "first_bar": summary["first_bar"],
                         "bar_held": summary["bar_held"], "wall_time": summary["wall_time"],
                         "env_steps": summary["env_steps"],
                         "throughput": summary["env_steps"] / summary["wall_time"],
                         "loop_throughput": summary["env_steps"] / (
                             summary["phase_seconds"]["collect"] + summary["phase_seconds"]["update"]),
                         "phase_seconds": summary["phase_seconds"],
                         "final": summary["final"], "eval_trials": summary["eval_trials"]})
            final = {task: row.get("success") for task, row in summary["final"].items()}
            print(f"{algo} on {suite}, seed {seed}: bar {summary['first_bar']}, "
                  f"final success {final}", flush=True)
    return runs


def run_table(runs: list[dict[str, Any]], bar_text: str) -> list[str]:
    """Markdown rows: first time at the bar, first of the held streak, throughput, final."""
    lines = [f"First: the first evaluation at which every task reaches {bar_text} (greedy, random "
             "starts); held: the first of 3 evaluations in a row at the bar. Final: the last "
             "evaluation.", "",
             "| seed | first: iteration | env steps | wall (s) | held: iteration | env steps "
             "| wall (s) | steps/s, whole run | steps/s, collect + update | final | total wall (s) |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|"]
    for r in runs:
        fb, held, f, n = r["first_bar"], r["bar_held"], r["final"], r["eval_trials"]
        first = ([str(fb["iteration"]), f"{fb['env_steps']:,}", f"{fb['wall_time']:.1f}"]
                 if fb else ["not reached", "", ""])
        hold = ([str(held["iteration"]), f"{held['env_steps']:,}", f"{held['wall_time']:.1f}"]
                if held else ["not held", "", ""])
        final = " / ".join(f"{round(f[t]['success'] * n)}/{n}" for t in f)
        lines.append(f"| {r['seed']} | " + " | ".join(first + hold)
                     + f" | {r['throughput']:,.0f} | {r['loop_throughput']:,.0f} | {final} "
                     f"| {r['wall_time']:.1f} |")
    return lines


def median_time(runs: list[dict[str, Any]], key: str = "first_bar") -> float | None:
    times = [r[key]["wall_time"] for r in runs if r[key]]
    return statistics.median(times) if len(times) == len(runs) and times else None
