"""Success against the target angle at a finer step than the 16 held-out angles: a reacher-ring
run's greedy policy (and the expert, from the same starts) on targets every STEP degrees, with
where the fingertip ends when it misses.

    python results/unseen-situations/angle_sweep.py RUN_DIR [RUN_DIR ...] \
        [--start 0] [--stop 360] [--step 2.5] [--starts 40] [--plot FILE.png]

Each RUN_DIR is a finished reacher-ring run; its policy is rebuilt from ``checkpoint.pt`` and
given c = (cos theta, sin theta) of each swept angle, with the target placed at the suite's
radius on that angle (a task of the family that no run names). Prints one markdown table: per
angle, each run's successes out of `starts`, and for the misses the median angle and distance
from the shoulder at which the fingertip ended. With --plot, one curve per run.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

import numpy as np
import torch
from mtirl_tasks.reacher2 import Reacher2VectorEnv

from mtirl.rewards import load_run
from mtirl.rollout import collect


def ring_env(suite, angles: np.ndarray, starts: int) -> tuple[Reacher2VectorEnv, torch.Tensor]:
    """`starts` slots per angle, each with its target at the suite's radius on that angle, and
    the context each slot is given: c = (cos theta, sin theta), as the suite's descriptors."""
    rad = np.deg2rad(angles)
    c = np.stack([np.cos(rad), np.sin(rad)], 1)
    ids = np.repeat(np.arange(len(angles)), starts)
    env = Reacher2VectorEnv(ids, **suite._kwargs(), threads=suite.config.threads,
                            stepping=suite.config.stepping, targets=suite.config.radius * c)
    return env, torch.as_tensor(c[ids], dtype=torch.float32)


def sweep(run_dir: str, angles: np.ndarray, starts: int, seed: int) -> dict[str, np.ndarray]:
    """Successes per angle of the run's policy and of the expert, and where each of the
    policy's episodes ended (angle in degrees, radius in m, [angles, starts])."""
    run = load_run(run_dir, need_reward=False)
    suite, algo = run.suite, run.algo
    if run.run_spec.suite != "reacher-ring":
        raise SystemExit(f"error: {run_dir} is a {run.run_spec.suite} run, not reacher-ring")
    # the run's own context for a known task is its descriptor: check that before trusting ours
    known = suite.spec.tasks[0]
    given = algo.context(torch.tensor([known.index]))[0].numpy()
    if not np.allclose(given, np.asarray(known.descriptor, np.float32)):
        raise SystemExit(f"error: {run_dir}'s context for {known.name} is {given}, not its "
                         "descriptor; this sweep only knows descriptor contexts")
    env, context = ring_env(suite, angles, starts)
    out: dict[str, np.ndarray] = {}
    try:
        for who, policy in (("policy", algo.policy()), ("expert", suite.expert())):
            positions: list[np.ndarray] = []
            batch = collect(env, policy, context, horizon=suite.spec.horizon,
                            terminal=run.run_spec.run.terminal, deterministic=True,
                            generator=torch.Generator().manual_seed(0), seed=seed,
                            positions=positions)
            success = batch.success.numpy().reshape(len(angles), starts)
            out[who] = success.sum(1)
            if who == "policy":
                pos = np.stack(positions)  # [T+1, N, 2]
                end = pos[np.minimum(batch.length.numpy(), pos.shape[0] - 1),
                          np.arange(context.shape[0])]
                out["end_angle"] = np.degrees(np.arctan2(end[:, 1], end[:, 0])).reshape(
                    len(angles), starts)
                out["end_radius"] = np.hypot(end[:, 0], end[:, 1]).reshape(len(angles), starts)
                out["missed"] = ~success
    finally:
        env.close()
    out["train"] = np.array([float(t.name[1:]) for t in suite.spec.tasks])
    return out


def miss_text(angle: float, result: dict[str, np.ndarray], i: int) -> str:
    missed = result["missed"][i]
    if not missed.any():
        return ""
    where = result["end_angle"][i][missed]
    offset = (where - angle + 180.0) % 360.0 - 180.0
    return (f"{statistics.median(offset):+.0f} deg, "
            f"{statistics.median(result['end_radius'][i][missed]):.3f} m")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--start", type=float, default=0.0, help="first angle (degrees)")
    parser.add_argument("--stop", type=float, default=360.0, help="last angle, excluded")
    parser.add_argument("--step", type=float, default=2.5, help="degrees between angles")
    parser.add_argument("--starts", type=int, default=40, help="random starts per angle")
    parser.add_argument("--seed", type=int, default=777, help="the starts' seed")
    parser.add_argument("--plot", type=Path, help="write success against angle here (PNG)")
    args = parser.parse_args()
    if args.step <= 0 or args.stop <= args.start:
        raise SystemExit("error: need --step > 0 and --stop > --start")
    angles = np.arange(args.start, args.stop, args.step)
    results = {r: sweep(r, angles, args.starts, args.seed) for r in args.runs}
    n = args.starts
    head = "| angle | expert | " + " | ".join(f"run {k}" for k in range(len(args.runs))) + \
        " | " + " | ".join(f"run {k}: misses end at (offset, radius)"
                           for k in range(len(args.runs))) + " |"
    lines = [f"Greedy successes out of {n} per angle, the same starts for every run (seed "
             f"{args.seed}); the suite's radius is 0.15 m.", ""]
    lines += [f"- run {k}: {r} (training angles "
              f"{', '.join(f'{a:g}' for a in results[r]['train'])})"
              for k, r in enumerate(args.runs)]
    lines += ["", head, "|---:|---:|" + "---:|" * len(args.runs) + "---|" * len(args.runs)]
    first = results[args.runs[0]]
    for i, a in enumerate(angles):
        lines.append(f"| {a:g} | {first['expert'][i]} | "
                     + " | ".join(str(results[r]["policy"][i]) for r in args.runs) + " | "
                     + " | ".join(miss_text(a, results[r], i) for r in args.runs) + " |")
    print("\n".join(lines), flush=True)
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(9, 3.6))
        for k, r in enumerate(args.runs):
            label = f"run {k}: {Path(r).parent.name}/{Path(r).name}"
            ax.plot(angles, results[r]["policy"], lw=1.4, label=label)
        for a in first["train"]:
            ax.axvline(a, color="0.7", lw=0.8, zorder=0)
        ax.axhline(36, color="0.4", ls="--", lw=0.8)
        ax.set(xlabel="target angle (degrees); grey: training angles, dashed: 36/40",
               ylabel=f"greedy successes / {n}", xlim=(args.start, args.stop), ylim=(-1, n + 1))
        ax.legend(fontsize=7, loc="lower left")
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
