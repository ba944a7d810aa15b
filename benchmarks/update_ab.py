"""One S-GAIL update under two or more settings, timed in alternation: the same batch from the
same saved state, round after round, so that a slower spell of this shared machine falls on
every setting alike.

    python benchmarks/update_ab.py --cases reacher2+run.thin_input_grad=false,reacher2
        [--rounds 15] [--out results/bench] [--name update_ab]

Each case is a suite with optional ``+key=value`` overrides (as in ``update_profile.py``). The
first case is the baseline: besides each case's median (min-max) the table gives the median over
rounds of its time divided by the baseline's in the same round, and its time against the
update's one-thread FLOP floor (``limits.py``'s count on the same batch) at the float32 matmul
rate of a [4096, 128] x [128, 128] product measured just before that update in that round, so
that a slow spell lowers the rate and the update alike. One torch thread, as the runner's update
uses by default. Writes ``NAME.{json,md}``.
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
import time
from pathlib import Path
from typing import Any

import torch
from common import machine, sgail_batches, sgail_setup, spread
from limits import flops_of


def prepared(case: str) -> tuple[tuple[Any, Any, Any, tuple[dict, int]], float]:
    """S-GAIL on `case` after two iterations, and its third batch: ((algo, demos, batch, state),
    the update's FLOPs)."""
    spec, suite, demos, algo = sgail_setup(case, 3)
    for it, batch in enumerate(sgail_batches(spec, suite, algo, 3)):
        if it < 2:  # leave the start; the third iteration's batch is the one timed
            algo.update(demos, batch)
    flops = sum(flops_of(algo, batch, demos, spec.algo_config).values())
    return (algo, demos, batch, (copy.deepcopy(algo.state_dict()), algo.iteration)), flops


def matmul_rate(a: torch.Tensor, b: torch.Tensor, n: int = 100) -> float:
    """GFLOP/s of `n` products a @ b, now."""
    start = time.perf_counter()
    for _ in range(n):
        a @ b
    return n * 2 * a.shape[0] * a.shape[1] * b.shape[1] / (time.perf_counter() - start) / 1e9


def timed_update(algo: Any, demos: Any, batch: Any, state: tuple[dict, int]) -> float:
    algo.load_state_dict(copy.deepcopy(state[0]))
    algo.iteration = state[1]
    start = time.perf_counter()
    algo.update(demos, batch)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", required=True, help="comma-separated; the first is the baseline")
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--out", type=Path, default=Path("results/bench"))
    parser.add_argument("--name", default="update_ab")
    args = parser.parse_args()
    cases = args.cases.split(",")
    if len(cases) < 2:
        parser.error("--cases takes at least two cases")
    torch.set_num_threads(1)
    setups, flops = {}, {}
    for case in cases:
        setups[case], flops[case] = prepared(case)
    a, b = torch.randn(4096, 128), torch.randn(128, 128)
    times: dict[str, list[float]] = {case: [] for case in cases}
    rates: dict[str, list[float]] = {case: [] for case in cases}
    for setup in setups.values():  # one untimed update each: first-call costs out of the way
        timed_update(*setup)
    matmul_rate(a, b)
    for _ in range(args.rounds):
        for case in cases:
            rates[case].append(matmul_rate(a, b))
            times[case].append(timed_update(*setups[case]))
    base = cases[0]
    result: dict[str, Any] = {
        "machine": machine(),
        "command": f"python benchmarks/update_ab.py --cases {args.cases} --rounds {args.rounds}",
        "cases": {case: {"ms": spread([1000 * t for t in ts]),
                         "ratio_to_baseline": statistics.median(
                             t / b for t, b in zip(ts, times[base], strict=True)),
                         "gflop": flops[case] / 1e9,
                         "matmul_gflops": spread(rates[case]),
                         "floor_ms": spread([flops[case] / r / 1e6 for r in rates[case]]),
                         "over_floor": spread([t * r * 1e9 / flops[case]
                                               for t, r in zip(ts, rates[case], strict=True)]),
                         "times_s": ts} for case, ts in times.items()}}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"{args.name}.json").write_text(json.dumps(result, indent=1))
    lines = ["# One S-GAIL update, settings timed in alternation", "",
             f"Command: `{result['command']}`. One torch thread; the same batch (the third "
             "iteration's) from one saved state, the cases one after the other in every round.", "",
             "| case | update, ms: median (min-max) | time / baseline's in the same round, median "
             "| GFLOP | matmul GFLOP/s before it | floor, ms | update / floor, per round |",
             "|---|---:|---:|---:|---:|---:|---:|"]

    def span(x: dict[str, float], digits: int = 0) -> str:
        return f"{x['median']:.{digits}f} ({x['min']:.{digits}f}-{x['max']:.{digits}f})"

    for case, r in result["cases"].items():
        lines.append(f"| {case} | {span(r['ms'])} | {r['ratio_to_baseline']:.3f} "
                     f"| {r['gflop']:.2f} | {span(r['matmul_gflops'], 1)} | {span(r['floor_ms'])} "
                     f"| {span(r['over_floor'], 2)} |")
    text = "\n".join(lines) + "\n"
    (args.out / f"{args.name}.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
