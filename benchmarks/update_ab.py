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
import json
import statistics
from pathlib import Path
from typing import Any

import torch
from common import SavedUpdate, machine, matmul_rate, spread
from limits import flops_of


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
    setups = {case: SavedUpdate(case) for case in cases}
    flops = {case: sum(flops_of(u.algo, u.batch, u.demos, u.spec.algo_config).values())
             for case, u in setups.items()}
    times: dict[str, list[float]] = {case: [] for case in cases}
    rates: dict[str, list[float]] = {case: [] for case in cases}
    for setup in setups.values():  # one untimed update each: first-call costs out of the way
        setup.timed()
    matmul_rate()
    for _ in range(args.rounds):
        for case in cases:
            rates[case].append(matmul_rate())
            times[case].append(setups[case].timed())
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
