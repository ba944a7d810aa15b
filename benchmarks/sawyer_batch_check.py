"""The batched Sawyer stepping (tasks/_sawyer_batch.py) against Meta-World's own environments
(``mtirl_tasks.sawyer.compare_with_metaworld``),
at full size: 20 starts per task, episodes of up to 500 steps, two episodes per
slot (the second from each slot's own continuing stream). Every other slot takes random actions
in [-1.5, 1.5]; the others follow Meta-World's scripted expert with noise, so episodes also end
in success. Observations, terminations, truncations, success and position must be equal bit for
bit (the script stops at the first difference); the reward's largest difference is reported in
units in the last place.

    python benchmarks/sawyer_batch_check.py [--starts 20] [--steps 500] [--out results/bench]

Writes ``sawyer_batch_check.{md,json}``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from common import machine
from mtirl_tasks.sawyer import compare_with_metaworld


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--starts", type=int, default=20)
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--suites", default="mw-reach2,mw-push2,mw-mt10")
    parser.add_argument("--out", type=Path, default=Path("results/bench"))
    args = parser.parse_args()
    rows = {}
    for suite in args.suites.split(","):
        start = time.perf_counter()
        rows[suite] = compare_with_metaworld(suite, args.starts, args.steps, seed=0)
        rows[suite]["seconds"] = round(time.perf_counter() - start, 1)
        print(suite, rows[suite], flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sawyer_batch_check.json").write_text(json.dumps(
        {"machine": machine(), "starts": args.starts, "steps": args.steps, "rows": rows}, indent=2))
    md = ["# Batched Sawyer stepping against Meta-World's environments", "",
          f"`python benchmarks/sawyer_batch_check.py --starts {args.starts} --steps {args.steps}`: "
          f"{args.starts} starts per task, two episodes of up to {args.steps} steps per start, half "
          "the slots on random actions and half on Meta-World's scripted expert with noise. "
          "Observations, terminations, truncations, success and position were equal bit for bit "
          "at every step (the check stops at the first difference).", "",
          "| suite | slot-steps compared | terminations (successes) | "
          "largest reward difference (ulps of the reward) | (absolute) | seconds |",
          "|---|---:|---:|---:|---:|---:|"]
    for suite, r in rows.items():
        md.append(f"| {suite} | {r['slot_steps']:,} | {r['terminations']} | "
                  f"{r['reward_ulps']:g} | {r['reward_abs']:.2g} | {r['seconds']} |")
    differing = {f"{suite}: {env}": ulps for suite, r in rows.items()
                 for env, ulps in r.get("reward_ulps_by_env", {}).items()}
    md += ["", "Rewards that differed at all, largest difference by environment: "
           + (", ".join(f"{k} {v:g} ulps" for k, v in differing.items()) if differing
              else "none (every reward equal bit for bit).")]
    (args.out / "sawyer_batch_check.md").write_text("\n".join(md) + "\n")


if __name__ == "__main__":
    main()
