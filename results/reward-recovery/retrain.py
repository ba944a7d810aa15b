"""Retraining from the learned reward on the suites without a table (reacher2, maze2,
mw-reach2), each beside its two controls: S-GAIL (and on reacher2 shaped S-GAIL) is trained,
its reward frozen, and a fresh generator trained on it alone (``mtirl retrain``); beside it a
fresh generator trained on a constant reward (``--set reward=constant``: no signal, what the
generator reaches by itself) and on the suite's true reward (``--set reward=true``: the ceiling
for this generator and budget). True greedy success per task of each.

    python results/reward-recovery/retrain.py [--out runs/reward-recovery] [--suites reacher2,maze2]

Writes ``retrain.md`` and ``retrain.json`` beside this file. Runs that are finished are not run
again. The controls are retrained from the first variant's source run (they use only its tasks
and generator settings, not its reward), their fresh generator seeded by the run's seed; a
learned reward's retrain takes seed 0, its source run differing from seed to seed.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SUITES = {
    # suite: (source and retrain iterations, seeds, variants and their --set arguments)
    "reacher2": (100, range(5), {"sgail": [], "sgail-shaped": ["--set", "reward_form=shaped"]}),
    "maze2": (150, range(3), {"sgail": []}),
    "mw-reach2": (120, range(1), {"sgail": []}),
}
REWARDS = ("learned", "constant", "true")


def mtirl(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "mtirl.cli", *args], check=True,
                   stdout=subprocess.DEVNULL)


def complete(folder: Path) -> bool:
    path = folder / "summary.json"
    return path.exists() and json.loads(path.read_text()).get("status") == "complete"


def one(out: Path, suite: str, variant: str, seed: int) -> list[dict]:
    iterations, _, variants = SUITES[suite]
    src = out / suite / variant / suite / "sgail" / f"seed{seed}"
    if not complete(src):
        mtirl("run", "--algo", "sgail", "--suite", suite, "--seed", str(seed), "--iterations",
              str(iterations), "--out", str(out / suite / variant), "--force", *variants[variant])
    first = variant == next(iter(variants))
    rows = []
    for reward in REWARDS if first else ("learned",):
        # a learned reward differs from seed to seed through its source run; a control's does
        # not, so its fresh generator takes the seed instead (else every "seed" is one run)
        tag = suite if reward == "learned" else f"{suite}-reward={reward}"
        retrain_seed = 0 if reward == "learned" else seed
        dst = src / "retrain" / tag / f"seed{retrain_seed}"
        if not complete(dst):
            mtirl("retrain", str(src), "--iterations", str(iterations), "--force",
                  "--seed", str(retrain_seed), "--set", f"reward={reward}")
        a = json.loads((src / "summary.json").read_text())
        b = json.loads((dst / "summary.json").read_text())
        rows.append({"suite": suite, "variant": variant if reward == "learned" else reward,
                     "seed": seed, "retrain_wall": b["wall_time"], "source_wall": a["wall_time"],
                     "source": {t: v["success"] for t, v in a["final"].items()},
                     "retrained": {t: v["success"] for t, v in b["final"].items()}})
    return rows


def table(results: list[dict]) -> list[str]:
    md = []
    for suite, (iterations, seeds, variants) in SUITES.items():
        rs = [r for r in results if r["suite"] == suite]
        if not rs:
            continue
        md += [f"## {suite}", "",
               f"Source runs: `mtirl run --algo sgail --suite {suite} --iterations {iterations}`"
               f", seeds {seeds.start}-{seeds.stop - 1}; retraining: `mtirl retrain RUN "
               f"--iterations {iterations} --set reward=learned|constant|true`.", "",
               "| reward the fresh generator is trained on | task | retrained: mean (per seed) "
               "| source policy: mean (per seed) |", "|---|---|---|---|"]
        labels = {"sgail": "S-GAIL's f (learned)", "sgail-shaped": "shaped S-GAIL's g (learned)",
                  "constant": "control: constant 0", "true": "control: the true reward"}
        for label in [*variants, "constant", "true"]:
            sel = [r for r in rs if r["variant"] == label]
            if not sel:
                continue
            for t in sel[0]["retrained"]:
                ret = np.array([r["retrained"][t] for r in sel])
                src = np.array([r["source"][t] for r in sel])
                src_text = (f"{src.mean():.3f} ({' '.join(f'{x:.2f}' for x in src)})"
                            if label in variants else "")
                md.append(f"| {labels[label]} | {t} | {ret.mean():.3f} "
                          f"({' '.join(f'{x:.2f}' for x in ret)}) | {src_text} |")
        wall = np.median([r["retrain_wall"] for r in rs])
        md += ["", f"Median wall time of a retrain: {wall:.0f} s.", ""]
    return md


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", type=Path, default=Path("runs/reward-recovery"))
    parser.add_argument("--suites", default=",".join(SUITES))
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    chosen = [s.strip() for s in args.suites.split(",") if s.strip()]
    unknown = [s for s in chosen if s not in SUITES]
    if unknown:
        parser.error(f"unknown suite(s) {', '.join(unknown)}; expected some of {', '.join(SUITES)}")
    jobs = [(s, v, seed) for s in chosen for v in SUITES[s][2] for seed in SUITES[s][1]]
    old = HERE / "retrain.json"
    results = [r for r in (json.loads(old.read_text()) if old.exists() else [])
               if r["suite"] not in chosen]
    with cf.ThreadPoolExecutor(args.jobs) as pool:  # each job is its own mtirl process
        for rows in pool.map(lambda j: one(args.out, *j), jobs):
            results += rows
            # written after every job, so a stop loses nothing finished
            (HERE / "retrain.json").write_text(json.dumps(results, indent=2) + "\n")
    md = ["# A fresh generator trained on the frozen learned reward, beside its controls", "",
          "Made by `python results/reward-recovery/retrain.py`. Greedy success out of 40 random "
          "starts per task, final evaluation. A retrained success is read against the two "
          "controls: the constant reward (what the fresh generator reaches with no signal) and "
          "the true reward (what it reaches when paid the task itself).", ""] + table(results)
    (HERE / "retrain.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
