"""reacher2: fixed targets absent from the observation, the start distribution, the expert, the
Gaussian log-density the discriminator uses, and evaluation distances."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from mtirl_tasks.reacher2 import (
    LINK1,
    LINK2,
    TARGETS,
    Reacher2,
    Reacher2Config,
    Reacher2Env,
    fingertip,
    inverse_kinematics,
    observation,
)

from mtirl.generator.policies import GaussianPolicy, gaussian_log_prob
from mtirl.rollout import collect


def one_hot(task):
    return torch.nn.functional.one_hot(torch.as_tensor(task), 2).to(torch.float32)


def test_target_fixed_per_task_and_absent_from_observation():
    suite = Reacher2()
    env = suite.make_env(5, seed=0)
    target_body = env.model.body("target").id
    tip_and_target = env.batch.bodies.index(target_body)
    try:
        assert list(env.task_ids) == [0] * 5 + [1] * 5
        for seed in (1, 2):
            obs, info = env.reset(seed=seed)
            assert obs.shape == (10, 6) and obs.dtype == np.float32
            xpos = env.batch.body_xpos()
            for i in range(env.num_envs):
                task = env.task_ids[i]
                qpos, qvel = env.batch.qpos[i], env.batch.qvel[i]
                # the target sits at the task's position
                np.testing.assert_allclose(xpos[i, tip_and_target, :2], TARGETS[task], atol=1e-9)
                np.testing.assert_allclose(qpos[2:4], TARGETS[task])
                # the observation is exactly cos q, sin q, qdot of the arm: no target numbers
                q, qd = qpos[:2], qvel[:2]
                np.testing.assert_allclose(obs[i], np.r_[np.cos(q), np.sin(q), qd], atol=1e-6)
                assert -3.0 <= q[0] <= 1.3 and q[1] == 0.0 and not qd.any()
        # each task's own environment colours its target as the task
        red, blue = Reacher2Env(0), Reacher2Env(1)
        for task, single in ((0, red), (1, blue)):
            rgba = single.model.geom_rgba[single.model.geom("target").id]
            assert (rgba[0] > rgba[2]) == (task == 0)
        # the same arm state with the other task's target gives the same observation
        red.reset(seed=0)
        blue.reset(seed=1)
        blue.set_state(np.r_[red.data.qpos[:2], TARGETS[1]], red.data.qvel.copy())
        np.testing.assert_array_equal(red._get_obs(), blue._get_obs())
        red.close()
        blue.close()
        # the target stays put while the arm moves
        for _ in range(10):
            _, _, term, trunc, info = env.step(np.ones((10, 2), np.float32))
        for i in range(env.num_envs):
            np.testing.assert_allclose(env.batch.qpos[i, 2:4], TARGETS[env.task_ids[i]])
        assert not term.any() and not trunc.any()
        assert info["position"].shape == (10, 2) and info["success"].shape == (10,)
    finally:
        env.close()


def test_steps_follow_gymnasium_reacher_and_end_at_the_horizon():
    from gymnasium.envs.mujoco.reacher_v5 import ReacherEnv

    env = Reacher2Env(task=1, horizon=5)
    env.reset(seed=0)
    actions = [(0.3, -0.2), (1.0, 1.0), (-2.0, 0.5), (0.0, 0.0), (0.7, -3.0)]
    for t, a in enumerate(actions):
        obs, r, term, trunc, info = env.step(np.array(a))
        # Reacher-v5's own reward on the same state, for the action clipped to [-1, 1]
        want, _ = ReacherEnv._get_rew(env, np.clip(a, -1, 1))
        assert r == pytest.approx(want, abs=1e-12)
        assert not term and trunc == (t == 4)
        np.testing.assert_allclose(obs, observation(env.data.qpos, env.data.qvel, 0.1), atol=1e-6)
        np.testing.assert_allclose(info["position"], env.get_body_com("fingertip")[:2])
        assert info["success"] == (t == 4 and np.linalg.norm(info["position"] - TARGETS[1]) < 0.02)
    assert np.abs(env.data.qvel[:2]).max() > 0.5  # velocities enter the observation scaled
    env.close()
    assert gym.spec("mtirl/Reacher2Red-v0") and gym.spec("mtirl/Reacher2Blue-v0")


def test_forward_and_inverse_kinematics_agree_with_mujoco():
    env = Reacher2Env(task=0)
    env.reset(seed=3)
    for q in [(0.3, -1.2), (-2.5, 2.0), (1.0, 0.0)]:
        env.set_state(np.r_[q, TARGETS[0]], np.zeros(4))
        np.testing.assert_allclose(env._tip(), fingertip(np.array(q)), atol=1e-9)
    env.close()
    assert LINK1 + LINK2 == pytest.approx(0.21)
    q0 = np.array([[0.2, 0.0], [-2.9, 0.0]])
    for target in TARGETS:
        sol = inverse_kinematics(np.repeat(target[None], 2, 0), q0)
        np.testing.assert_allclose(fingertip(sol), np.repeat(target[None], 2, 0), atol=1e-12)


@pytest.mark.parametrize("task", [0, 1])
def test_expert_reaches_each_target(task):
    suite = Reacher2()
    env = suite.make_env(40, seed=11)
    mine = torch.as_tensor(env.task_ids) == task
    positions = []
    batch = collect(env, suite.expert(), one_hot(env.task_ids), horizon=50, terminal="absorbing",
                    deterministic=True, generator=None, seed=11, positions=positions)
    env.close()
    assert batch.success[mine].sum() >= 39, f"{int(batch.success[mine].sum())}/40"
    dist = suite.episode_metrics(np.stack(positions), batch.length.numpy(), batch.task.numpy())
    assert (dist["min_distance"] <= dist["final_distance"] + 1e-12).all()
    assert dist["final_distance"][mine.numpy()].max() < 0.02


def test_episode_metrics_by_hand():
    suite = Reacher2()
    pos = np.zeros((3, 2, 2))
    pos[:, 0] = [(0.0, 0.0), (0.1, 0.09), (0.1, 0.08)]  # red: distances .1414, .01, .02
    pos[:, 1] = [(-0.1, -0.1), (0.0, 0.0), (0.0, 0.0)]  # blue
    m = suite.episode_metrics(pos, np.array([2, 2]), np.array([0, 1]))
    np.testing.assert_allclose(m["final_distance"], [0.02, math.hypot(0.1, 0.1)])
    np.testing.assert_allclose(m["min_distance"], [0.01, 0.0], atol=1e-12)


def test_gaussian_log_prob_matches_torch_distributions_on_hand_numbers():
    # log N(a; mu, sigma) = -(a - mu)^2 / (2 sigma^2) - log sigma - log(2 pi) / 2, summed
    mean = torch.tensor([[0.5, -0.2]])
    log_std = torch.tensor([-0.5, 0.0])
    a = torch.tensor([[1.0, 0.3]])
    by_hand = (-(0.5 ** 2) / (2 * math.exp(-1.0)) + 0.5 - 0.5 * math.log(2 * math.pi)
               - (0.5 ** 2) / 2 - 0.5 * math.log(2 * math.pi))
    assert gaussian_log_prob(mean, log_std, a).item() == pytest.approx(by_hand, abs=1e-6)
    ref = torch.distributions.Normal(mean, log_std.exp()).log_prob(a).sum(-1)
    assert ref.item() == pytest.approx(by_hand, abs=1e-6)

    policy = GaussianPolicy(6, 2, 2, (8,))
    obs, ctx = torch.randn(5, 6), one_hot([0, 1, 0, 1, 1])
    acts = torch.randn(5, 2)
    with torch.no_grad():
        mu = policy.net(torch.cat([obs, ctx], -1))
        ref = torch.distributions.Normal(mu, policy.log_std.exp()).log_prob(acts).sum(-1)
        torch.testing.assert_close(policy.log_prob(obs, ctx, acts), ref)
        torch.testing.assert_close(gaussian_log_prob(mu, policy.log_std, acts), ref)


def test_discriminator_uses_the_exact_gaussian_log_prob():
    from mtirl import registry
    from mtirl.api import AlgorithmContext

    suite = Reacher2()
    cls = registry.load_algorithm("sgail")
    algo = cls(AlgorithmContext(suite.spec, 0, 5), cls.Config())
    policy = algo.policy()
    obs, ctx = torch.randn(4, 6), one_hot([0, 1, 1, 0])
    acts = torch.tensor([[0.3, -0.7], [1.0, 1.0], [-0.2, 0.0], [0.0, 0.5]])
    absorbing = torch.tensor([False, False, False, True])
    with torch.no_grad():
        got = algo.learner.log_prob(obs, ctx, acts, absorbing)
        mu = policy.net(torch.cat([obs, ctx], -1))
        want = torch.distributions.Normal(mu, policy.log_std.exp()).log_prob(acts).sum(-1)
    torch.testing.assert_close(got[:3], want[:3])
    assert got[3] == 0.0  # no choice in the absorbing state


def test_config_changes_horizon_and_radius():
    suite = Reacher2(Reacher2Config(horizon=7, success_radius=0.05))
    assert suite.spec.horizon == 7
    env = suite.make_env(1, 0)
    env.reset(seed=0)
    for _ in range(7):
        *_, trunc, _ = env.step(np.zeros((2, 2), np.float32))
    assert trunc.all()
    env.close()
