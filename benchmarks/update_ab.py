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

A case written ``TREE:case`` runs against the mtirl, plugins/ and tasks/ of another checkout
TREE (for instance a ``git worktree`` of an earlier commit, to time a change that is not a
setting): in a worker process of this script with TREE first on its path, which times an update
whenever it is told to, so that it takes its turn in every round like the others. Every case
then runs in a worker of its own (a plain case against this checkout), so that none is timed in
a different kind of process: ``--cases ../old:reacher2,reacher2``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import torch
from common import SavedUpdate, machine, matmul_rate, span, spread
from limits import flops_of


def _flops(u: SavedUpdate) -> float:
    return sum(flops_of(u.algo, u.batch, u.demos, u.spec.algo_config).values())


def serve(case: str) -> None:
    """The worker of a ``TREE:case``: its FLOPs on one line, then one update's seconds for every
    line read, until the input ends."""
    torch.set_num_threads(1)
    u = SavedUpdate(case)
    u.timed()  # first-call costs out of the way
    print(json.dumps({"flops": _flops(u)}), flush=True)
    for _ in sys.stdin:
        print(u.timed(), flush=True)


class Worker:
    """A ``TREE:case`` timed in its own process (see :func:`serve`)."""

    def __init__(self, tree: str, case: str) -> None:
        # TREE's mtirl, and its plugins/ and tasks/ under the names the entry points import
        root = Path(tree).resolve()
        self.links = tempfile.TemporaryDirectory()
        for name, folder in (("mtirl_plugins", "plugins"), ("mtirl_tasks", "tasks")):
            (Path(self.links.name) / name).symlink_to(root / folder, target_is_directory=True)
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [str(root), self.links.name, os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
        self.proc = subprocess.Popen([sys.executable, __file__, "--worker", case], env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()
        if not line:
            raise SystemExit(f"the worker for {tree}:{case} ended before it was ready")
        self.flops = json.loads(line)["flops"]

    def timed(self) -> float:
        self.proc.stdin.write("go\n")
        self.proc.stdin.flush()
        return float(self.proc.stdout.readline())

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait()
        self.links.cleanup()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--cases", help="comma-separated; the first is the baseline")
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--out", type=Path, default=Path("results/bench"))
    parser.add_argument("--name", default="update_ab")
    args = parser.parse_args()
    if args.worker:
        serve(args.worker)
        return
    cases = (args.cases or "").split(",")
    if len(cases) < 2:
        parser.error("--cases takes at least two cases")
    torch.set_num_threads(1)
    setups: dict[str, Any] = {}
    flops: dict[str, float] = {}
    in_workers = any(":" in case for case in cases)  # then every case, alike
    for case in cases:
        tree, sep, local = case.rpartition(":")
        if in_workers:
            setups[case] = Worker(tree if sep else str(Path(__file__).resolve().parents[1]), local)
            flops[case] = setups[case].flops
        else:
            setups[case] = SavedUpdate(case)
            flops[case] = _flops(setups[case])
            setups[case].timed()  # first-call costs out of the way
    times: dict[str, list[float]] = {case: [] for case in cases}
    rates: dict[str, list[float]] = {case: [] for case in cases}
    matmul_rate()
    try:
        for _ in range(args.rounds):
            for case in cases:
                rates[case].append(matmul_rate())
                times[case].append(setups[case].timed())
    finally:
        for setup in setups.values():
            if isinstance(setup, Worker):
                setup.close()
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

    for case, r in result["cases"].items():
        lines.append(f"| {case} | {span(r['ms'], '.0f')} | {r['ratio_to_baseline']:.3f} "
                     f"| {r['gflop']:.2f} | {span(r['matmul_gflops'], '.1f')} | {span(r['floor_ms'], '.0f')} "
                     f"| {span(r['over_floor'], '.2f')} |")
    text = "\n".join(lines) + "\n"
    (args.out / f"{args.name}.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
