"""The batched MuJoCo envs' memory: the smaller MjData arena (the model copy differs from the
model in its arena size alone, the physics are the same bit for bit, the address space a slot
reserves shrinks accordingly, and a slot that nears its arena stops the run with a clear error),
and stepping on threads when the stepping processes cannot be forked."""

from __future__ import annotations

import errno
import multiprocessing.context
import os
import sys

import mujoco
import numpy as np
import pytest
from gymnasium.envs.mujoco.reacher_v5 import ReacherEnv
from mtirl_tasks._mujoco_batch import (
    ARENA_BYTES,
    MjBatch,
    MjProcessBatch,
    make_batch,
    with_arena,
)
from mtirl_tasks.pointmaze import MazeTaskEnv
from mtirl_tasks.reacher2 import THETA1_RANGE, Reacher2VectorEnv


def _mjb(model: mujoco.MjModel) -> np.ndarray:
    buf = np.zeros(mujoco.mj_sizeModel(model), np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    return buf


def _reacher_model() -> mujoco.MjModel:
    env = ReacherEnv()
    m = env.model
    env.close()
    return m


@pytest.fixture(params=["reacher", "maze4"])
def model(request: pytest.FixtureRequest) -> mujoco.MjModel:
    if request.param == "reacher":
        return _reacher_model()
    env = MazeTaskEnv(0, "maze4")
    m = env.env.point_env.model
    env.close()
    return m


def test_the_copy_differs_in_the_arena_size_alone(model: mujoco.MjModel) -> None:
    copy = with_arena(model, ARENA_BYTES)
    assert model.narena > ARENA_BYTES and copy.narena == ARENA_BYTES
    a, b = _mjb(model), _mjb(copy)
    assert a.shape == b.shape
    differ = np.flatnonzero(a != b)
    assert differ.size > 0 and differ.max() - differ.min() < 8  # the one 8-byte size field
    assert with_arena(copy, ARENA_BYTES) is copy


def test_the_copy_steps_the_same_bit_for_bit(model: mujoco.MjModel) -> None:
    copy = with_arena(model, ARENA_BYTES)
    rng = np.random.default_rng(0)
    d0, d1 = mujoco.MjData(model), mujoco.MjData(copy)
    assert d1.narena == ARENA_BYTES
    for _ in range(400):
        ctrl = rng.uniform(-1.5, 1.5, model.nu)
        d0.ctrl[:] = ctrl
        d1.ctrl[:] = ctrl
        mujoco.mj_step(model, d0, 2)
        mujoco.mj_step(copy, d1, 2)
        assert np.array_equal(d0.qpos, d1.qpos) and np.array_equal(d0.qvel, d1.qvel)
        assert np.array_equal(d0.qacc_warmstart, d1.qacc_warmstart)
    assert 0 < d1.maxuse_arena < ARENA_BYTES // 8


def _vm_kb() -> int:
    with open(f"/proc/{os.getpid()}/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmSize"))


@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="reads /proc (Linux)")
def test_a_slot_reserves_about_its_arena_not_mujocos_default() -> None:
    """MuJoCo's 13 MiB arena per slot made a fork of a process holding a few thousand slots
    fail with ENOMEM under Linux's overcommit heuristic; the batch reserves about 1 MiB plus
    the MjData's own arrays."""
    n = 400
    before = _vm_kb()
    env = Reacher2VectorEnv(np.zeros(n, int), horizon=50, success_radius=0.02,
                            theta1_range=THETA1_RANGE, velocity_scale=0.1, stepping="processes")
    per_slot_mib = (_vm_kb() - before) / n / 1024
    assert env.batch.datas[0].narena == ARENA_BYTES
    assert per_slot_mib < 2.5, per_slot_mib
    env.close()


def test_a_slot_near_its_arena_stops_with_a_clear_error() -> None:
    m = _reacher_model()
    batch = make_batch(m, 2, (), threads=1, arena=1536)  # an episode uses 1 KB of it
    assert isinstance(batch, MjBatch) and batch.model.narena == 1536
    batch.reset(np.arange(2), np.zeros((2, m.nq)), np.zeros((2, m.nv)))
    for _ in range(10):
        batch.step(np.full((2, m.nu), 0.5), 2)
    with pytest.raises(RuntimeError, match="arena"):
        batch.reset(np.arange(2), np.zeros((2, m.nq)), np.zeros((2, m.nv)))
    batch.close()


@pytest.mark.skipif(sys.platform != "linux", reason="stepping processes are forked on Linux only")
def test_a_refused_fork_steps_on_threads_with_a_warning(monkeypatch: pytest.MonkeyPatch) -> None:
    m = _reacher_model()

    def refuse(self: object) -> None:
        raise OSError(errno.ENOMEM, "Cannot allocate memory")

    monkeypatch.setattr(multiprocessing.context.ForkProcess, "start", refuse)
    fds = len(os.listdir("/proc/self/fd"))
    with pytest.warns(RuntimeWarning, match="Cannot allocate memory.*threads"):
        batch = make_batch(m, 4, (), threads=2, stepping="processes")
    assert type(batch) is MjBatch and not isinstance(batch, MjProcessBatch)
    assert len(os.listdir("/proc/self/fd")) == fds  # no pipe left open
    batch.reset(np.arange(4), np.zeros((4, m.nq)), np.zeros((4, m.nv)))
    batch.step(np.full((4, m.nu), 0.5), 2)
    assert np.isfinite(batch.qpos).all() and (batch.qpos != 0).any()
    batch.close()


@pytest.mark.skipif(sys.platform != "linux", reason="stepping processes are forked on Linux only")
def test_each_process_keeps_the_mjdata_of_its_own_block_only() -> None:
    m = _reacher_model()
    batch = make_batch(m, 6, (), threads=2, stepping="processes")
    assert isinstance(batch, MjProcessBatch)
    (lo, hi), = batch._chunks[:1]
    kept = [d is not None for d in batch.datas]
    assert kept == [lo <= i < hi for i in range(6)] and 0 < sum(kept) < 6
    batch.reset(np.arange(6), np.zeros((6, m.nq)), np.zeros((6, m.nv)))
    for _ in range(5):
        batch.step(np.full((6, m.nu), 0.5), 2)
    assert np.array_equal(batch.qpos[0], batch.qpos[5])  # the same start and controls
    batch.close()
