"""The Meta-World suites' batched stepping against Meta-World's own environments: the same
episodes for the same actions (benchmarks/sawyer_batch_check.py runs the same comparison at 20
starts per task and 500 steps)."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from helpers import random_episode
from mtirl_tasks._sawyer_batch import KERNELS, SawyerBatchVectorEnv
from mtirl_tasks.sawyer import MWMT10, MWPush2, MWReach2, compare_with_metaworld
from mtirl_tasks.settings import SawyerConfig

from mtirl.errors import MtirlError
from mtirl.vector import WorkerVectorEnv


@pytest.mark.parametrize(("suite", "starts"), [("mw-reach2", 3), ("mw-push2", 3), ("mw-mt10", 2)])
def test_the_same_episodes_as_metaworld_step_for_step(suite: str, starts: int) -> None:
    """Two episodes per slot (the second from each slot's continuing stream, with the single
    reset_model): observations, terminations, truncations, success and position equal bit for
    bit; the reward within 4 units in the last place of the largest reward, 10.

    Meta-World takes norms with ``np.linalg.norm``, a BLAS dot product whose kernel OpenBLAS
    picks by CPU (on one AVX-512 CPU ``np.dot`` of a 3-vector equalled a chain of fused
    multiply-adds, emulated exactly, on 3,000 of 3,000 random vectors); the batch sums the three
    squares in order. A norm's last bit then moves a reward by one or two
    units of 10's last place, which is 6 ulps of a reward near 2 and over 1,000 of a reward
    near 0.006 in a tolerance's tail, so the bound is on the difference, not on each reward's
    own ulps."""
    result = compare_with_metaworld(suite, starts=starts, steps=120, seed=4)
    assert result["reward_abs"] <= 4 * np.spacing(10.0)
    assert result["terminations"] >= 2  # the scripted slots succeeded and ended their episodes
    assert result["slot_steps"] > 400


def test_threads_do_not_change_the_episodes() -> None:
    runs = []
    for threads in (1, 2):
        env = MWPush2(SawyerConfig(horizon=25, threads=threads)).make_env(3, seed=7)
        assert isinstance(env, SawyerBatchVectorEnv) and env.threads == threads
        runs.append(random_episode(env, 25, reset_seed=2))
        env.close()
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)


def test_stepping_auto_batches_where_every_task_has_a_kernel(monkeypatch) -> None:
    assert MWReach2().batched and MWPush2().batched and MWMT10().batched
    assert not MWPush2(SawyerConfig(stepping="metaworld")).batched
    env = MWReach2(SawyerConfig(horizon=5, stepping="metaworld")).make_env(1, seed=0)
    assert isinstance(env, WorkerVectorEnv)
    env.close()
    monkeypatch.delitem(KERNELS, "door-open-v3")  # a task without a kernel: auto falls back
    assert not MWMT10().batched and MWPush2().batched


def test_batched_stepping_is_refused_where_a_task_has_no_kernel(monkeypatch) -> None:
    monkeypatch.delitem(KERNELS, "door-open-v3")
    with pytest.raises(MtirlError, match="no kernel for door-open-v3; use suite.stepping=metaworld"):
        MWMT10(SawyerConfig(stepping="batched"))


def _rss() -> int:
    """This process's resident set (bytes), from /proc (Linux)."""
    import os

    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_slots_share_one_model_per_task_and_closing_gives_the_memory_back() -> None:
    env = MWPush2(SawyerConfig(horizon=5)).make_env(3, seed=0)
    models = [s.env.model for s in env.slots]
    assert all(m is models[0] for m in models[:3]) and all(m is models[3] for m in models[3:])
    assert models[0] is not models[3]  # left and right: one each (their goals differ)
    assert len({id(s.env.data) for s in env.slots}) == 6
    env.close()
    before = None
    for _ in range(3):  # build and close again: the resident set does not grow
        env = MWPush2(SawyerConfig(horizon=5)).make_env(16, seed=0)
        env.close()
        rss = _rss()
        before = before or rss
    assert rss < before + 100 * 2**20
