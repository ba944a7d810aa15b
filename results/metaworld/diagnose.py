"""Where a trained mw-reach2 policy ends its greedy episodes, and what its discriminator pays there.

    python results/metaworld/diagnose.py RUN_DIR

Rolls out the run's checkpoint greedily from 16 starts (8 per goal, seed 5) and prints each
slot's minimum and final distance to its goal, the policy's log standard deviations and, for
failed slots, where the hand stopped and the policy's mean action there; then the pseudo-reward
(S-GAIL: f - (1 - beta) log pi) on the expert's real and absorbing steps and along the last
steps of failed and successful greedy episodes.
"""

from __future__ import annotations

import sys

import numpy as np
import torch

from mtirl.demos import get_demos
from mtirl.rewards import load_run
from mtirl.rollout import collect


def main(run_dir: str) -> None:
    torch.set_num_threads(1)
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
    main(sys.argv[1])
