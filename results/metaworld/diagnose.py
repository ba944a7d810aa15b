"""Where a trained Meta-World policy ends its greedy episodes, and what its discriminator pays there.

    python results/metaworld/diagnose.py RUN_DIR [RUN_DIR ...]

For each run: first its training as metrics.jsonl logged it, every 10 iterations - the
discriminator's verdict (mean D on expert and on generator steps, its accuracy), the
pseudo-reward's mean and the advantages' spread, the policy's entropy, the stochastic batch's
success - then its checkpoint rolled out greedily from 8 starts per task (seed 5): each slot's
minimum and final distance to its goal, the policy's log standard deviations and, for failed
slots, where the point stopped and the policy's mean action there. On suites with an object
(push, MT10) also where the hand went: its closest approach to the object and how far the object
moved. Then the pseudo-reward (S-GAIL: f - (1 - beta) log pi) on the expert's real and absorbing
steps and along the last steps of failed and successful greedy episodes.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch

from mtirl.demos import get_demos
from mtirl.rewards import load_run
from mtirl.rollout import collect

TRAINING_KEYS = (("disc/expert_d", "D expert"), ("disc/generator_d", "D gen"),
                 ("disc/accuracy", "D acc"), ("reward/mean", "reward"),
                 ("gen/advantage_std", "adv std"), ("gen/entropy", "entropy"))


def training_table(run_dir: str) -> None:
    """The training's own log, every 10 iterations (and the last)."""
    rows = [json.loads(line) for line in (Path(run_dir) / "metrics.jsonl").read_text().splitlines()]
    tasks = sorted({k.split("/")[1] for r in rows for k in r if k.startswith("train/")})
    head = ["it", *(w for _, w in TRAINING_KEYS), *(f"batch {t}" for t in tasks)]
    print(" ".join(f"{h:>10}" for h in head))
    for r in rows:
        if r["iteration"] % 10 and r is not rows[-1]:
            continue
        cells = [f"{r.get(k, float('nan')):10.3f}" for k, _ in TRAINING_KEYS]
        cells += [f"{r.get(f'train/{t}/success', float('nan')):10.2f}" for t in tasks]
        print(f"{r['iteration']:>10} " + " ".join(cells))


def main(run_dir: str) -> None:
    torch.set_num_threads(1)
    print(f"== {run_dir}")
    training_table(run_dir)
    run = load_run(run_dir)
    algo, suite = run.algo, run.suite
    env = suite.make_env(8, 123)
    try:
        task = torch.as_tensor(np.asarray(env.task_ids))
        positions: list[np.ndarray] = []
        batch = collect(env, algo.policy(), algo.context(task), horizon=suite.spec.horizon,
                        terminal="absorbing", deterministic=True,
                        generator=torch.Generator().manual_seed(0), seed=5, positions=positions)
    finally:
        env.close()
    goal = suite.goals()[task.numpy()]
    dist = np.linalg.norm(np.stack(positions) - goal[None], axis=-1)  # [T, N]
    acted = batch.acted.sum(0).numpy()  # steps each slot acted
    failed = [i for i in range(dist.shape[1]) if dist[:, i].min() >= suite.target_radius]
    print(f"iteration {run.iteration}: {dist.shape[1] - len(failed)}/{dist.shape[1]} greedy "
          "episodes reached the goal")
    print("min distance per slot  ", np.round(dist.min(0), 4))
    print("final distance per slot", np.round(dist[-1], 4))
    if suite.name != "mw-reach2":  # the point that must reach the goal is an object
        scale = suite.config.position_scale
        obs = batch.obs.numpy()  # hand xyz [0:3], first object's xyz [4:7], in decimetres
        real = ~batch.absorbing.numpy()
        hand_obj = np.where(real, np.linalg.norm(obs[..., 0:3] - obs[..., 4:7], axis=-1) / scale,
                            np.inf)
        moved = np.linalg.norm(np.stack(positions)[-1] - np.stack(positions)[0], axis=-1)
        print("hand's closest approach to the object per slot", np.round(hand_obj.min(0), 3))
        print("how far the object moved per slot             ", np.round(moved, 3))
    policy = algo.policy()
    print("log std", np.round(policy.log_std.detach().numpy(), 3))
    with torch.no_grad():
        for i in failed[:3]:
            t = int(acted[i]) - 1
            mean = policy.net(torch.cat([batch.obs[t, i], batch.context[i]]))
            print(f"failed slot {i} (task {int(task[i])}): hand at {dist[t, i]:.3f} m from the "
                  f"goal at its last step, mean action {np.round(mean.numpy(), 3)}")

    per_task = run.run_spec.run
    demos, _ = get_demos(suite, per_task.demos, per_task.demo_seed, "absorbing")
    e = demos.with_context(algo.expert_context(demos)).flat()
    g = batch.flat()
    with torch.no_grad():
        r_e = algo.pseudo_reward(algo.f(e), e, algo.disc_log_pi(e))
        r_g = algo.pseudo_reward(algo.f(g), g, algo.disc_log_pi(g))
    print(f"expert pseudo-reward: real steps {r_e[~e.absorbing].mean().item():.2f}, absorbing "
          f"steps {r_e[e.absorbing].mean().item():.2f}")
    rewards = torch.zeros(batch.valid.shape)
    rewards[batch.valid] = r_g
    ok = [i for i in range(dist.shape[1]) if i not in failed]
    for label, slots in (("failed", failed[:2]), ("successful", ok[:2])):
        for i in slots:
            t = int(acted[i])
            print(f"{label} slot {i}: pseudo-reward of its last steps "
                  f"{np.round(rewards[max(0, t - 10):t + 1, i].numpy(), 2)} (the last one "
                  f"absorbing if it succeeded), distance {np.round(dist[max(0, t - 10):t, i], 3)}")


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        main(arg)
