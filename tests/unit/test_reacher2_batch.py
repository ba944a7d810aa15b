"""reacher2's batched MuJoCo env against gymnasium's own Reacher-v5 and against the
SyncVectorEnv of single reacher2 envs it replaced: the same episodes for the same actions."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.envs.mujoco.reacher_v5 import ReacherEnv
from mtirl_tasks.reacher2 import (
    THETA1_RANGE,
    Reacher2,
    Reacher2SyncVectorEnv,
    Reacher2VectorEnv,
)

KW = dict(horizon=50, success_radius=0.02, theta1_range=THETA1_RANGE, velocity_scale=0.1)


def _actions(seed: int, n: int, horizon: int = 50) -> np.ndarray:
    # beyond [-1, 1] as well (both clip), and hard enough to drive the elbow into its limit
    return np.random.default_rng(seed).uniform(-1.5, 1.5, (horizon, n, 2)).astype(np.float32)


def test_same_states_observations_and_rewards_as_gymnasium_reacher_v5() -> None:
    """Every slot against a gymnasium Reacher-v5 started in the same state and given the same
    (clipped) actions: joint positions, velocities and observations bit for bit; the reward to
    within 2 units in the last place, because Reacher-v5 takes the distance with
    ``np.linalg.norm`` (a BLAS dot product, which may fuse and reorder the three products) and
    reacher2 with three exactly rounded products."""
    n = 16
    env = Reacher2VectorEnv(np.repeat([0, 1], n // 2), **KW)
    obs, _ = env.reset(seed=3)
    refs = []
    for i in range(n):
        ref = ReacherEnv()
        ref.reset(seed=i)
        ref.set_state(env.batch.qpos[i].copy(), np.zeros(4))
        refs.append(ref)
    elbow_at_limit = np.zeros(n, dtype=bool)
    worst = 0.0
    for a in _actions(0, n):
        obs, reward, _, _, _ = env.step(a)
        for i, ref in enumerate(refs):
            ref_obs, ref_reward, *_ = ref.step(np.clip(a[i].astype(np.float64), -1.0, 1.0))
            assert np.array_equal(env.batch.qpos[i], ref.data.qpos)
            assert np.array_equal(env.batch.qvel[i], ref.data.qvel)
            # Reacher-v5's observation: cos q (2), sin q (2), target (2), qdot (2), tip - target
            want = np.concatenate([ref_obs[0:4], 0.1 * ref_obs[6:8]]).astype(np.float32)
            assert np.array_equal(obs[i], want)
            assert abs(reward[i] - ref_reward) <= 2 * np.spacing(abs(ref_reward))
            worst = max(worst, abs(reward[i] - ref_reward))
            elbow_at_limit[i] |= abs(ref.data.qpos[1]) > 2.99
    assert elbow_at_limit.any()  # the joint-limit constraint (and its solver warm start) was used
    assert worst < 1e-15
    env.close()
    for ref in refs:
        ref.close()


@pytest.mark.parametrize(("threads", "stepping"),
                         [(1, "threads"), (2, "threads"), (2, "processes")])
def test_bit_identical_to_the_sync_vector_env_it_replaced(threads: int, stepping: str) -> None:
    """Starts from reset(seed=s) (slot i seeded with s + i) and from unseeded resets, then whole
    episodes: observations, rewards, flags and infos equal, with one thread or two, or with a
    worker process stepping half the slots."""
    ids = np.repeat([0, 1], 12)
    new = Reacher2VectorEnv(ids, **KW, threads=threads, stepping=stepping)
    old = Reacher2SyncVectorEnv(ids, **KW)
    assert new.batch.threads == threads
    for episode, seed in enumerate((5, None, 11)):
        o_new, i_new = new.reset(seed=seed)
        o_old, i_old = old.reset(seed=seed)
        assert np.array_equal(o_new, o_old)
        assert np.array_equal(i_new["position"], i_old["position"])
        for a in _actions(episode, len(ids)):
            got, want = new.step(a), old.step(a)
            for x, y in zip(got[:4], want[:4]):
                assert np.array_equal(x, y)
                assert np.asarray(x).dtype == np.asarray(y).dtype
            for key in ("position", "success"):
                assert np.array_equal(got[4][key], want[4][key])
        assert got[3].all() and not got[2].any()  # truncated together at the horizon
    new.close()
    old.close()


def test_suite_makes_the_batched_env_and_expert_succeeds_in_it() -> None:
    suite = Reacher2()
    env = suite.make_env(8, 0)
    assert isinstance(env, Reacher2VectorEnv)
    from mtirl.testing import expert_rollouts

    batch = expert_rollouts(suite, 8, seed=0)
    assert batch.success.float().mean().item() == 1.0
    env.close()
