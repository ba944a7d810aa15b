"""The PointMaze suites' batched MuJoCo env against one gymnasium-robotics environment per slot
(MazeTaskEnv in a WorkerVectorEnv, what the suites stepped before): the same episodes, bit for
bit, with walls hit, slots finishing early, seeded and unseeded resets."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from mtirl_tasks.pointmaze import Maze2, MazeTaskEnv, MazeVectorEnv

from mtirl.vector import WorkerVectorEnv


@pytest.mark.parametrize(("suite", "reward_type", "terminate", "threads", "stepping"),
                         [("maze2", "sparse", True, 2, "threads"),
                          ("maze2", "sparse", True, 2, "processes"),
                          ("maze2", "dense", False, 1, "threads"),
                          ("maze4", "sparse", True, 2, "threads")])
def test_bit_identical_to_one_gymnasium_robotics_env_per_slot(suite, reward_type, terminate,
                                                               threads, stepping) -> None:
    horizon = 60
    kw = dict(suite=suite, horizon=horizon, start_noise=0.25, reward_type=reward_type,
              terminate_on_success=terminate)
    n_tasks = 2 if suite == "maze2" else 4
    ids = np.repeat(np.arange(n_tasks), 4)
    new = MazeVectorEnv(ids, **kw, threads=threads, stepping=stepping)
    old = WorkerVectorEnv([functools.partial(MazeTaskEnv, int(t), **kw) for t in ids], ids,
                          workers=0)
    rng = np.random.default_rng(0)
    finished_early = fast = False
    try:
        for seed in (3, None, 8):
            o_new, i_new = new.reset(seed=seed)
            o_old, i_old = old.reset(seed=seed)
            assert np.array_equal(o_new, o_old)
            for key in ("success", "position"):
                assert np.array_equal(i_new[key], i_old[key])
            for t in range(horizon):
                # full pushes held for 15 steps: the ball exceeds the velocity clip and hits walls
                if t % 15 == 0:
                    a = (1.5 * np.sign(rng.normal(size=(len(ids), 2)))).astype(np.float32)
                got, want = new.step(a), old.step(a)
                for x, y in zip(got[:4], want[:4]):
                    assert np.array_equal(x, y), t
                for key in ("success", "position"):
                    assert np.array_equal(got[4][key], want[4][key]), (t, key)
                finished_early |= bool(got[2].any())
                fast |= bool((np.abs(new.batch.qvel) >= 5.0).any())
        assert fast  # the velocity clip was exercised
        if terminate and suite == "maze2":  # (maze4's corners are beyond 60 random steps)
            assert finished_early  # some slots stopped before the horizon and stayed frozen
    finally:
        new.close()
        old.close()


def test_suite_uses_the_batched_env_unless_workers_are_asked_for() -> None:
    env = Maze2().make_env(2, 0)
    assert isinstance(env, MazeVectorEnv)
    env.close()
    env = Maze2(Maze2.Config(workers=1)).make_env(2, 0)
    assert isinstance(env, WorkerVectorEnv)
    env.close()


def test_bad_reward_type_is_refused() -> None:
    with pytest.raises(ValueError, match="reward_type"):
        MazeVectorEnv(np.zeros(2, np.int64), suite="maze2", horizon=5, start_noise=0.25,
                      reward_type="shaped", terminate_on_success=True)
