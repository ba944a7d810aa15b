"""mtirl.rewards: a finished run's learned reward, loaded from its folder, behind a gymnasium
wrapper that an outside RL library (Stable-Baselines3) trains on."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from mtirl_tasks.grid2 import GOALS, start_cells

from mtirl.errors import MtirlError
from mtirl.rewards import LearnedReward, load_run, reward_context
from mtirl.runner import RunConfig, resolve

ENV = "mtirl_tasks.grid2:mtirl/Grid2TopRight-v0"
TOP_RIGHT = 1




def test_load_run_rebuilds_the_run(tiny_run, tiny_args):
    loaded = load_run(tiny_run)
    assert loaded.run_spec.resolved() == resolve(*tiny_args[:4], iterations=tiny_args[4]).resolved()
    assert loaded.iteration == 2 and loaded.assignment is None
    assert loaded.algo.iteration == 2  # the checkpoint's state, not a fresh S-GAIL
    assert torch.equal(reward_context(loaded, "top_right", 3), torch.tensor([[0.0, 1.0]] * 3))


def test_wrapper_pays_the_learned_reward_of_each_transition(tiny_run):
    """Random actions from random starts and from next to the goal (so that terminal steps are
    among them): each step's reward is algo.reward of (s, a, s') with s' the absorbing state
    after a terminal step, and info keeps the environment's own reward."""
    loaded = load_run(tiny_run)
    env = LearnedReward(gym.make(ENV), tiny_run, TOP_RIGHT)
    plain = gym.make(ENV)
    rng = np.random.default_rng(0)
    next_to_goal = np.array([[GOALS[TOP_RIGHT][0] - 1, GOALS[TOP_RIGHT][1]]])
    resets = [{"seed": s} for s in range(16)] + [
        {"seed": 100 + s, "options": {"start_cells": next_to_goal}} for s in range(4)]
    rows = []
    for kw in resets:
        obs, _ = env.reset(**kw)
        plain_obs, _ = plain.reset(**kw)
        assert np.array_equal(obs, plain_obs)
        first, done = True, False
        while not done:
            action = 0 if "options" in kw and first else int(rng.integers(4))  # 0 = +x: the goal
            first = False
            nxt, reward, term, trunc, info = env.step(action)
            plain_nxt, plain_reward, *_ = plain.step(action)
            assert np.array_equal(nxt, plain_nxt) and info["true_reward"] == plain_reward == float(term)
            rows.append((obs, action, nxt, term, reward))
            obs, done = nxt, term or trunc
    assert len(rows) >= 300
    assert sum(r[3] for r in rows) >= 4, "terminal steps must be among the transitions"
    context = torch.tensor([[0.0, 1.0]])  # task top_right's one-hot
    for s, a, s2, term, reward in rows:
        want = loaded.algo.reward(
            torch.tensor(s[None]), torch.tensor([a]),
            torch.zeros(1, s.shape[0]) if term else torch.tensor(s2[None]),
            torch.tensor([False]), context, absorbing=torch.tensor([False]),
            next_absorbing=torch.tensor([bool(term)]))
        assert reward == want.item()
    assert len({r[4] for r in rows}) > 10  # a learned reward, not the constant -1


def greedy_success(model, cells=None, seeds=()):
    """Whether the model's deterministic policy reaches top_right's goal from each start."""
    env = gym.make(ENV)
    out = []
    starts = [{"seed": s} for s in seeds] + [{"options": {"start_cells": c[None]}}
                                             for c in ([] if cells is None else cells)]
    for kw in starts:
        obs, info = env.reset(**kw)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, term, trunc, info = env.step(action)
            done = term or trunc
        out.append(bool(info["success"]))
    return np.array(out)


@pytest.mark.slow
def test_stable_baselines3_ppo_solves_the_task_on_the_learned_reward(sgail_run):
    """PPO sees only the learned reward; its greedy policy must then reach the goal at the run's
    own success bar (39/40), from random starts and from every start. Measured when written:
    40/40 random starts and 107/108 of every start (20,480 steps in 8 environments, 18 s).

    This checks that the wrapper serves an outside library and that the reward draws the agent
    to the goal of a terminating episode; it is no measure of the reward's shape: the reward of
    the 2-iteration run, negative on every state, gave 40/40 and 108/108 with these settings."""
    sb3 = pytest.importorskip("stable_baselines3")
    assert load_run(sgail_run).iteration == 60
    from stable_baselines3.common.env_util import make_vec_env

    loaded = load_run(sgail_run)
    env = make_vec_env(lambda: LearnedReward(gym.make(ENV), loaded, TOP_RIGHT), n_envs=8, seed=0)
    model = sb3.PPO("MlpPolicy", env, n_steps=128, batch_size=256, n_epochs=10, gamma=0.95,
                    learning_rate=1e-3, policy_kwargs={"net_arch": [64, 64]}, seed=0,
                    device="cpu", verbose=0)
    model.learn(20 * 1024)
    bar = RunConfig().success_bar
    random_starts = greedy_success(model, seeds=range(10_000, 10_040))
    every_start = greedy_success(model, cells=start_cells(TOP_RIGHT))
    assert random_starts.mean() >= bar, f"{random_starts.sum()}/40 random starts"
    assert every_start.mean() >= bar, f"{every_start.sum()}/{len(every_start)} starts"


def test_wrapper_refuses_another_observation_space(tiny_run):
    with pytest.raises(MtirlError, match="observes"):
        LearnedReward(gym.make(ENV, encoding="xy"), tiny_run, TOP_RIGHT)
    with pytest.raises(MtirlError, match="out of range"):
        LearnedReward(gym.make(ENV), tiny_run, 2)


def test_load_run_errors_are_one_line(tmp_path, trained_run):
    for folder in (tmp_path / "absent", tmp_path):
        with pytest.raises(MtirlError) as exc:
            load_run(folder)
        assert "\n" not in str(exc.value)
    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(MtirlError, match="checkpoint.pt"):
        load_run(tmp_path)
    bc = trained_run("bc", "grid2", 0, {"run.sinks": ""}, 1)
    with pytest.raises(MtirlError, match="learns no reward") as exc:
        load_run(bc)
    assert "\n" not in str(exc.value)
    assert load_run(bc, need_reward=False).algo.learns_reward is False
