"""Meta-World suites: goals absent from the observation, seeded start jitter, refusal of
configurations whose reset never returns, termination on success, the scripted experts, worker
processes that step exactly as this process does, and the demonstration cache key."""

import numpy as np
import pytest
import torch
from helpers import random_episode
from mtirl_tasks.sawyer import (
    MWMT10,
    MWPush2,
    MWReach2,
    SawyerConfig,
    SawyerTask,
    SawyerTaskEnv,
    check_configuration,
)

from mtirl.demos import demo_key
from mtirl.errors import MtirlError
from mtirl.testing import check_suite, expert_rollouts
from mtirl.vector import WorkerError, WorkerVectorEnv


def one_hot(task, n):
    return torch.nn.functional.one_hot(torch.as_tensor(task), n).to(torch.float32)


def test_goal_absent_from_observation_and_fixed_per_task():
    left, right = SawyerTaskEnv(0, "mw-reach2"), SawyerTaskEnv(1, "mw-reach2")
    try:
        for seed in (0, 1):
            a, _ = left.reset(seed=seed)
            b, _ = right.reset(seed=seed)
            assert a.shape == (36,) and a.dtype == np.float32
            # the same start with the other goal: the same observation, so only c names the goal
            np.testing.assert_array_equal(a, b)
            np.testing.assert_allclose(left.goal, (-0.3, 0.75, 0.2))
            np.testing.assert_allclose(right.goal, (0.3, 0.75, 0.2))
        for _ in range(5):
            a, *_ = left.step(np.array([0.5, 0.2, 0.0, 0.0]))
        np.testing.assert_allclose(left.goal, (-0.3, 0.75, 0.2))  # the goal never moves
    finally:
        left.close()
        right.close()


def test_start_jitter_is_seeded_and_bounded():
    env = SawyerTaskEnv(0, "mw-push2")
    try:
        first = [env.reset(seed=s)[0] for s in (3, 4, 3)]
        np.testing.assert_array_equal(first[0], first[2])
        assert not np.array_equal(first[0], first[1])
        starts = np.array([env.reset(seed=s)[0] for s in range(20)])
        puck = starts[:, 4:6]
        assert env.reset(seed=0)[1]["position"].shape == (3,)
        assert np.all(np.abs(puck - (0.0, 0.6)) <= 0.03 + 1e-3)
        assert puck[:, 0].std() > 0.005  # the jitter moves it
        hand = starts[:, 0:3]
        assert np.all(np.abs(hand[:, 0] - hand[:, 0].mean()) <= 0.05 + 0.01)
        assert hand[:, 0].std() > 0.01
        # no jitter: every reset is the same (Meta-World's own resets ignore the seed)
        still = SawyerTaskEnv(0, "mw-push2", hand_jitter=(0, 0, 0), object_jitter=0.0)
        a, _ = still.reset(seed=1)
        b, _ = still.reset(seed=2)
        np.testing.assert_array_equal(a, b)
        still.close()
    finally:
        env.close()


def test_object_near_goal_is_refused_before_building():
    near = SawyerTask("push-v3", (0.0, 0.7, 0.02, 0.05, 0.8, 0.02), (1, 1, 0, 0, 0, 0), "object",
                      "SawyerPushV3Policy")
    with pytest.raises(MtirlError, match="loop forever") as exc:
        check_configuration(near, 0.03)
    assert "\n" not in str(exc.value)
    # jitter large enough to bring the default puck within 0.15 of the goal is refused by the suite
    with pytest.raises(MtirlError, match="loop forever"):
        MWPush2(SawyerConfig(object_jitter=0.1))
    MWPush2(SawyerConfig(object_jitter=0.03))  # the default is well clear


def test_success_terminates_and_the_slot_is_not_stepped_again():
    suite = MWReach2(SawyerConfig(horizon=80, workers=0))
    env = suite.make_env(2, seed=0)
    expert = suite.expert()
    try:
        obs, _ = env.reset(seed=0)
        ctx = one_hot(env.task_ids, 2)
        ended = np.zeros(4, dtype=bool)
        for _ in range(80):
            act = expert.act(torch.as_tensor(obs), ctx, deterministic=True).numpy()
            obs, r, term, trunc, info = env.step(act)
            assert not ((term | trunc) & ended).any()  # a finished slot reports nothing again
            np.testing.assert_array_equal(r[ended], 0.0)
            # a running slot terminates exactly when it succeeds
            np.testing.assert_array_equal(term, info["success"] & ~ended)
            ended |= term | trunc
        assert ended.all()
    finally:
        env.close()


def test_workers_step_exactly_as_this_process():
    runs = []
    for workers in (0, 2):
        suite = MWPush2(SawyerConfig(horizon=30, workers=workers, stepping="metaworld"))
        env = suite.make_env(4, seed=7)  # 8 slots: two workers of four
        assert env.workers == workers
        runs.append(random_episode(env, 30, reset_seed=11))
        env.close()
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)


class _Broken:
    def __call__(self):
        raise ValueError("no such scene")


def test_a_failing_environment_in_a_worker_is_reported():
    ok = _MakeBox()
    with pytest.raises(WorkerError, match="no such scene"):
        WorkerVectorEnv([ok, ok, _Broken(), _Broken()], np.zeros(4), workers=2)


class _MakeBox:
    def __call__(self):
        import gymnasium as gym

        return gym.make("CartPole-v1")


def test_experts_solve_reach_and_push():
    reach = expert_rollouts(MWReach2(SawyerConfig(horizon=100)), 5, seed=1)
    assert reach.success.all()
    assert (reach.length < 100).all()  # terminated on success, absorbing after
    push = expert_rollouts(MWPush2(SawyerConfig(horizon=120)), 5, seed=1)
    assert push.success.float().mean() >= 0.9


def test_mt10_builds_ten_tasks_and_its_experts_succeed():
    suite = MWMT10(SawyerConfig(horizon=150))
    assert suite.spec.n_tasks == 10
    names = [t.name for t in suite.spec.tasks]
    assert names[:3] == ["reach", "push", "pick_place"] and names[-1] == "window_close"
    goals = suite.goals()
    assert goals.shape == (10, 3) and np.isfinite(goals).all()
    batch = expert_rollouts(suite, 1, seed=2)
    assert int(batch.success.sum()) >= 9, batch.success.tolist()


def test_episode_metrics_measure_the_point_to_its_goal():
    suite = MWReach2()
    goals = suite.goals()
    positions = np.zeros((4, 2, 3))
    positions[:, 0] = goals[0] + [[0.3, 0, 0], [0.2, 0, 0], [0, 0, 0.1], [0.15, 0, 0]]
    positions[:, 1] = goals[1] + 0.1
    m = suite.episode_metrics(positions, np.array([3, 1]), np.array([0, 1]))
    r = np.sqrt(3 * 0.1**2)
    np.testing.assert_allclose(m["final_distance"], [0.15, r])  # height counts, as in success
    np.testing.assert_allclose(m["min_distance"], [0.1, r])


def test_demonstration_key_holds_the_simulator_versions():
    import mujoco

    key = demo_key(MWReach2(), 30, 0, "absorbing")
    assert key["versions"]["mujoco"] == mujoco.__version__
    assert "metaworld" in key["versions"]
    from mtirl_tasks.grid2 import Grid2

    assert "versions" not in demo_key(Grid2(), 30, 0, "absorbing")


def test_conformance_checks_pass():
    results = check_suite(MWReach2, envs_per_task=2)  # raises, naming every failed check
    assert results and all(c.ok for c in results)


def test_rendered_episode_frames():
    suite = MWReach2(SawyerConfig(horizon=12, render_size=32, render_stride=4))

    class Still:
        def act(self, obs, context, *, deterministic, generator=None):
            return torch.zeros(len(obs), 4)

    frames = suite.render(Still(), one_hot([0], 2), 0, seed=0)
    if frames is None:
        pytest.skip("no OpenGL on this machine")
    # the start, steps 4, 8 and 12 (the last)
    assert frames.shape == (4, 32, 32, 3) and frames.dtype == np.uint8
    assert frames.std() > 0


def test_position_scale_scales_observed_positions_and_the_expert_reads_them_back():
    plain = SawyerTaskEnv(0, "mw-reach2")
    scaled = SawyerTaskEnv(0, "mw-reach2", position_scale=10.0)
    try:
        o1, _ = plain.reset(seed=3)
        o2, _ = scaled.reset(seed=3)
        hand = [0, 1, 2, 18, 19, 20]
        np.testing.assert_allclose(o2[hand], 10 * o1[hand], rtol=1e-6)
        np.testing.assert_array_equal(o2[3], o1[3])  # the gripper opening is no position
    finally:
        plain.close()
        scaled.close()
    batch = expert_rollouts(MWReach2(SawyerConfig(horizon=100, position_scale=10.0)), 3, seed=1)
    assert batch.success.all()


@pytest.mark.parametrize("suite", ["mw-reach2", "mw-push2"])
def test_a_rendered_goal_is_a_translucent_ball_of_the_success_radius(suite):
    from mtirl_tasks.sawyer import TASK_SPECS

    for task in (0, 1):
        env = SawyerTaskEnv(task, suite, render_mode="rgb_array", size=32)
        plain = SawyerTaskEnv(task, suite)
        try:
            model, goal = env.env.model, env.env.model.site("goal").id
            assert model.site_size[goal, 0] == pytest.approx(0.05)  # the success radius
            assert 0 < model.site_rgba[goal, 3] < 1
            np.testing.assert_allclose(model.site_rgba[goal, :3],
                                       np.array(TASK_SPECS[suite][task].color) / 255)
            # training environments are not touched (a site has no physics anyway)
            assert plain.env.model.site_rgba[plain.env.model.site("goal").id, 3] == 1.0
        finally:
            env.close()
            plain.close()


def test_task_colours_are_not_the_arms_red():
    from mtirl_tasks.sawyer import TASK_SPECS

    for suite, tasks in TASK_SPECS.items():
        for t in tasks:
            r, g, b = t.color
            assert not (r > 150 and g < 100 and b < 100), (suite, t.name, t.color)
