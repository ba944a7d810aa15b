"""What a user waits for before and around training: the command line's start-up, and a default
grid2 run timed as a whole process beside the training time it reports.

    python benchmarks/startup.py [--repeats 5] [--runs 3] [--out results/bench]

Every command runs as a user runs it, a fresh ``mtirl`` process (the console script of this
environment), its wall time measured from the outside; medians of `repeats` (`runs` for the
default grid2 run, which trains for about a minute). A run's training time is the
``wall_time`` of its summary.json (the training loop's clock: collection, update, evaluation
and recording). Writes ``startup.{json,md}``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path
from typing import Any

from common import machine, spread

MTIRL = str(Path(sys.executable).with_name("mtirl"))
COMMANDS = [["--help"], ["list"], ["list", "--check"], ["describe", "sgail"],
            ["describe", "infogail"], ["describe", "run"], ["describe", "grid2"],
            ["describe", "reacher2"], ["describe", "mw-reach2"]]
STACK = ("typer", "rich")
TARGET = 0.5
"""Seconds that `--help`, `list` and `describe` should stay under (`list --check` imports every
plugin, torch and the simulators included, and is not held to it)."""


def timed(args: list[str], program: list[str] | None = None) -> float:
    start = time.perf_counter()
    subprocess.run([*(program or [MTIRL]), *args], check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def run_once(iterations: int | None) -> dict[str, float]:
    out = Path(tempfile.mkdtemp(prefix="mtirl-startup-"))
    try:
        args = ["run", "--algo", "sgail", "--suite", "grid2", "--out", str(out)]
        if iterations is not None:
            args += ["--iterations", str(iterations)]
        process = timed(args)
        summary = json.loads(next(out.rglob("summary.json")).read_text())
        return {"process": process, "training": summary["wall_time"],
                "outside_training": process - summary["wall_time"]}
    finally:
        shutil.rmtree(out, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path("results/bench"))
    args = parser.parse_args()
    timed(["--help"])  # warm the file cache once
    result: dict[str, Any] = {"machine": machine(), "command": f"python benchmarks/startup.py "
                              f"--repeats {args.repeats} --runs {args.runs}", "commands": {},
                              # the command line's stack, whose start-up the commands pay
                              "versions": {name: metadata.version(name) for name in STACK}}
    # the floor: the interpreter's own start-up, and with the command line's libraries
    result["python"] = {
        "python -c pass": spread([timed(["-c", "pass"], [sys.executable])
                                  for _ in range(args.repeats)]),
        "python -c 'import typer, rich.table'": spread([
            timed(["-c", "import typer, rich.table"], [sys.executable])
            for _ in range(args.repeats)])}
    print(result["python"], flush=True)
    for cmd in COMMANDS:
        result["commands"][" ".join(cmd)] = spread([timed(cmd) for _ in range(args.repeats)])
        print(cmd, result["commands"][" ".join(cmd)], flush=True)
    one = [run_once(1) for _ in range(args.repeats)]
    result["run_1_iteration"] = {k: spread([r[k] for r in one]) for k in one[0]}
    print("1 iteration", result["run_1_iteration"], flush=True)
    full = [run_once(None) for _ in range(args.runs)]
    result["run_default"] = {k: spread([r[k] for r in full]) for k in full[0]}
    print("default run", result["run_default"], flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "startup.json").write_text(json.dumps(result, indent=2) + "\n")

    def cell(d: dict[str, float]) -> str:
        return f"{d['median']:.2f} ({d['min']:.2f}-{d['max']:.2f})"

    md = ["# Start-up and whole-process time", "",
          f"Command: `{result['command']}`. Wall time of a fresh `mtirl` process, seconds, "
          f"median (min-max); target: `--help`, `list` and `describe` under {TARGET} s. "
          + ", ".join(f"{k} {v}" for k, v in result["versions"].items()) + ".", "",
          "| command | seconds | under the target |", "|---|---:|---|"]
    md += [f"| `{k}` | {cell(v)} | (the floor) |" for k, v in result["python"].items()]
    md += [f"| `mtirl {k}` | {cell(v)} | "
           f"{'-' if k == 'list --check' else 'yes' if v['median'] < TARGET else '**no**'} |"
           for k, v in result["commands"].items()]
    md += ["", "| `mtirl run --algo sgail --suite grid2` | whole process (s) | training, "
           "summary.json (s) | outside training (s) |", "|---|---:|---:|---:|"]
    for label, key in (("`--iterations 1`", "run_1_iteration"), ("defaults", "run_default")):
        r = result[key]
        md.append(f"| {label} | {cell(r['process'])} | {cell(r['training'])} | "
                  f"{cell(r['outside_training'])} |")
    (args.out / "startup.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
