"""Many copies of one MuJoCo model stepped together: a pool of ``MjData``, one per slot, split
over threads (:class:`MjBatch`) or between this process and forked ones (:class:`MjProcessBatch`).

Each slot keeps its own ``MjData`` from one step to the next, warm start of the constraint
solver included, so a slot's trajectory is bit for bit what a single gymnasium environment
computes with the same calls (``mujoco.rollout`` restarts every rollout from a state vector,
which drops the warm start and the positions of the integrator's last stage that gymnasium's
Reacher reads its reward from). The only Python per slot is the ``mj_step`` call and the copy of
a few numbers into shared arrays; observations, rewards and infos are then array operations
over all slots. MuJoCo's bindings release Python's lock inside ``mj_step``, so two threads do
step at once, but each call's Python around it waits for the lock; forked processes do not.
"""

from __future__ import annotations

import os
import sys
import traceback
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space


class MujocoVectorEnv(VectorEnv):
    """What the suites' batched MuJoCo vector envs share: gymnasium's vector API with
    ``autoreset_mode`` DISABLED, ``task_ids``, unbounded float32 observations and actions in
    [-1, 1], and one random generator per slot, seeded as gymnasium's ``SyncVectorEnv`` (and
    :class:`~mtirl.vector.WorkerVectorEnv`) seed theirs: ``reset(seed=s)`` gives slot i the seed
    s + i, ``reset(seed=None)`` lets every slot continue its own stream."""

    metadata = {"autoreset_mode": AutoresetMode.DISABLED}

    def __init__(self, task_ids: np.ndarray, obs_dim: int, action_dim: int) -> None:
        self.task_ids = np.asarray(task_ids, dtype=np.int64)
        self.num_envs = len(self.task_ids)
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (action_dim,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs = [np.random.default_rng() for _ in range(self.num_envs)]

    def _seed_slots(self, seed: int | None) -> None:
        if seed is not None:
            self._rngs = [np.random.default_rng(seed + i) for i in range(self.num_envs)]


def _split(n: int, count: int) -> list[tuple[int, int]]:
    """`n` slots split into at most `count` contiguous, non-empty blocks."""
    bounds = np.linspace(0, n, min(count, max(n, 1)) + 1).astype(int)
    return [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


class SlotThreads:
    """`n` slots in contiguous blocks, one per thread: :meth:`run` calls ``fn(lo, hi, *args)``
    for every block at once, this thread taking the first and the pool's threads the others."""

    def __init__(self, n: int, threads: int, name: str) -> None:
        self.chunks = _split(n, threads)
        self._pool = (ThreadPoolExecutor(len(self.chunks) - 1, thread_name_prefix=name)
                      if len(self.chunks) > 1 else None)

    def run(self, fn: Callable[..., None], *args: Any) -> None:
        if not self.chunks:
            return
        futures = ([] if self._pool is None else
                   [self._pool.submit(fn, lo, hi, *args) for lo, hi in self.chunks[1:]])
        fn(*self.chunks[0], *args)
        for f in futures:
            f.result()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


def default_threads() -> int:
    """Threads to step with: the run's cores (:func:`mtirl.api.available_cores`), at most 2."""
    from mtirl.api import available_cores

    return min(2, available_cores())


ARENA_BYTES = 1 << 20
"""The arena (contacts, constraints, scratch) of each slot's ``MjData``: 1 MiB. MuJoCo gives
Reacher-v5's and PointMaze's models 13 MiB, of which a slot uses at most 1.3 KB (reacher2) and
30 KB (the mazes, 3 wall contacts). At 13 MiB a few thousand slots reserve tens of GB of address
space; the memory is never touched, but a fork must be able to commit it under Linux's default
overcommit heuristic, and failed with ENOMEM (reacher-ring with K = 16 and its evaluations)."""


def with_arena(model: Any, nbytes: int) -> Any:
    """A copy of `model` whose ``MjData`` get an arena of `nbytes` (``narena``); every other
    field is `model`'s, so the physics are the same bit for bit. (`model` itself when it already
    has that arena.)

    MuJoCo compiles ``narena`` from ``<size memory=...>`` and its bindings do not let it be set,
    so the copy goes through MJB, MuJoCo's binary model format: its header is five ints (an id,
    sizeof(mjtNum), then the numbers of int sizes, of mjtSize sizes and of pointers), followed by
    the int sizes and then the mjtSize sizes, ``narena`` first. The loaded copy is checked
    against `model`; a layout other than that raises rather than give a different model."""
    import tempfile

    import mujoco

    if model.narena == nbytes:
        return model
    buf = np.zeros(mujoco.mj_sizeModel(model), np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    header = buf[:20].view(np.int32)
    at = 20 + 4 * int(header[2])
    if int(header[3]) < 1 or int(buf[at:at + 8].view(np.int64)[0]) != model.narena:
        raise RuntimeError(f"MuJoCo {mujoco.__version__}'s model file is not laid out as "
                           "expected: cannot set the MjData arena")
    buf[at:at + 8] = np.array([nbytes], np.int64).view(np.uint8)
    with tempfile.TemporaryDirectory(prefix="mtirl-mjb-") as folder:
        path = os.path.join(folder, "model.mjb")
        buf.tofile(path)
        copy = mujoco.MjModel.from_binary_path(path)
    same = [getattr(copy, k) == getattr(model, k) for k in ("nq", "nv", "nu", "nbody", "ngeom",
                                                            "nbuffer")]
    if copy.narena != nbytes or not all(same):
        raise RuntimeError("the model copy with a smaller MjData arena differs from the model")
    return copy


def make_batch(model: Any, n: int, bodies: tuple[int, ...], threads: int = 0,
               stepping: str = "threads", arena: int = ARENA_BYTES) -> MjBatch:
    """An :class:`MjBatch` (``stepping="threads"``) or an :class:`MjProcessBatch`
    (``"processes"``; Linux only, elsewhere threads) of `model` with each ``MjData``'s arena
    `arena` bytes (:data:`ARENA_BYTES`; 0 keeps the model's own). The batch's ``model`` is then
    a copy; only the arena differs (:func:`with_arena`)."""
    if stepping not in ("threads", "processes"):
        raise ValueError(f"stepping must be threads or processes, got {stepping!r}")
    if arena > 0:
        model = with_arena(model, arena)
    if stepping == "processes" and sys.platform == "linux":
        try:
            return MjProcessBatch(model, n, bodies, threads)
        except OSError as exc:  # the fork refused (ENOMEM, EAGAIN): threads give the same episodes
            warnings.warn(f"could not start MuJoCo stepping processes ({exc}); stepping the {n} "
                          "slots on threads of this process instead (the same episodes)",
                          RuntimeWarning, stacklevel=2)
    return MjBatch(model, n, bodies, threads)


def _trim_heap() -> None:
    """Hand freed heap memory back to the system (glibc's ``malloc_trim``; elsewhere nothing)."""
    try:
        import ctypes

        ctypes.CDLL(None).malloc_trim(0)
    except (OSError, AttributeError):
        pass


class MjBatch:
    """`n` ``MjData`` of `model`; :meth:`step` advances them all and gathers their state.

    After every :meth:`step` (and :meth:`reset`) the arrays ``qpos`` [n, nq] and ``qvel``
    [n, nv] hold every slot's values, and :meth:`body_xpos` the world positions of `bodies` as
    ``data.xpos`` holds them after the step.
    """

    def __init__(self, model: Any, n: int, bodies: tuple[int, ...], threads: int = 0) -> None:
        import mujoco

        self._mujoco = mujoco
        self.model, self.n = model, int(n)
        self.datas: list[Any] = [mujoco.MjData(model) for _ in range(self.n)]
        self.bodies = list(bodies)
        self.qpos = np.zeros((self.n, model.nq))
        self.qvel = np.zeros((self.n, model.nv))
        self._xpos_all = np.zeros((self.n, model.nbody, 3))
        # each MjData's arrays as numpy views, fetched once (a fresh view per access costs more
        # than the copy)
        self._views: list[Any] = [(d.qpos, d.qvel, d.xpos) for d in self.datas]
        self.threads = default_threads() if threads <= 0 else int(threads)
        self._threads = SlotThreads(self.n, self.threads, "mtirl-mj")

    def body_xpos(self) -> np.ndarray:
        """[n, len(bodies), 3] world positions of the bodies named at construction."""
        return self._xpos_all[:, self.bodies]

    def _gather(self, i: int) -> None:
        qpos, qvel, xpos = self._views[i]
        self.qpos[i] = qpos
        self.qvel[i] = qvel
        self._xpos_all[i] = xpos

    def _step_chunk(self, lo: int, hi: int, ctrl: np.ndarray, nstep: int,
                    active: np.ndarray | None, qvel_in: np.ndarray | None) -> None:
        mj_step, m, datas, views = self._mujoco.mj_step, self.model, self.datas, self._views
        mj_forward = self._mujoco.mj_forward
        qpos_out, qvel_out, xpos_out = self.qpos, self.qvel, self._xpos_all
        for i in range(lo, hi):
            if active is not None and not active[i]:
                continue
            d = datas[i]
            if qvel_in is not None:
                d.qvel = qvel_in[i]
                mj_forward(m, d)  # as gymnasium's set_state (it also saves the warm start)
            d.ctrl = ctrl[i]
            mj_step(m, d, nstep)
            qpos, qvel, xpos = views[i]
            qpos_out[i] = qpos
            qvel_out[i] = qvel
            xpos_out[i] = xpos

    def step(self, ctrl: np.ndarray, nstep: int, *, active: np.ndarray | None = None,
             qvel: np.ndarray | None = None) -> None:
        """Set every slot's controls to ``ctrl[i]`` and call ``mj_step(model, data, nstep)``;
        slots where `active` is False are left as they are. With `qvel`, each slot's velocities
        are first set to ``qvel[i]`` and ``mj_forward`` is called, as gymnasium's ``set_state``
        does (the constraint solver's warm start comes from that forward pass, so skipping it
        changes the next step in the last bits whenever contacts are active).

        (gymnasium's MuJoCo environments then call ``mj_rnePostConstraint``, which only fills
        derived accelerations and forces - ``cacc``, ``cfrc_int``, ``cfrc_ext`` - that nothing
        here reads; it is skipped.)
        """
        ctrl = np.ascontiguousarray(ctrl, dtype=np.float64)
        if qvel is not None:
            qvel = np.ascontiguousarray(qvel, dtype=np.float64)
        self._threads.run(self._step_chunk, ctrl, nstep, active, qvel)

    def reset(self, slots: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """What gymnasium's ``MujocoEnv.reset`` does for the given slots: ``mj_resetData``, then
        ``set_state(qpos[k], qvel[k])`` (which ends with ``mj_forward``)."""
        for k, i in enumerate(np.asarray(slots, dtype=np.int64)):
            self._reset_slot(int(i), qpos[k], qvel[k])

    def _reset_slot(self, i: int, qpos: np.ndarray, qvel: np.ndarray) -> None:
        mj, d = self._mujoco, self.datas[i]
        if 2 * d.maxuse_arena > d.narena:  # the episode before: near a too small arena
            raise RuntimeError(f"a MuJoCo slot used {d.maxuse_arena} of its {d.narena}-byte "
                               "arena in one episode; build the batch with a larger arena")
        mj.mj_resetData(self.model, d)
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        mj.mj_forward(self.model, d)
        self._gather(i)

    def close(self) -> None:
        self._threads.close()


class MjProcessBatch(MjBatch):
    """:class:`MjBatch` with its slots split between this process and forked worker processes
    (Linux), so that stepping never waits for Python's lock: this process steps the first block
    while each worker steps its own. The state arrays live in shared memory; a step costs one
    byte written to and one read from a pipe per worker. The episodes are the same as
    :class:`MjBatch`'s (each slot keeps its own ``MjData``, in the process that steps it).
    """

    def __init__(self, model: Any, n: int, bodies: tuple[int, ...], processes: int = 0) -> None:
        import multiprocessing as mp

        super().__init__(model, n, bodies, threads=1)  # no thread pool; chunks are set below
        self._chunks = _split(self.n, default_threads() if processes <= 0 else int(processes))
        self.threads = len(self._chunks)

        def shared(shape: tuple[int, ...], dtype: Any = np.float64) -> np.ndarray:
            size = int(np.prod(shape)) * np.dtype(dtype).itemsize
            return np.frombuffer(mp.RawArray("b", max(size, 1)), dtype=dtype,
                                 count=int(np.prod(shape))).reshape(shape)

        self.qpos = shared(self.qpos.shape)
        self.qvel = shared(self.qvel.shape)
        self._xpos_all = shared(self._xpos_all.shape)
        self._ctrl = shared((self.n, model.nu))
        self._qvel_in = shared((self.n, model.nv))
        self._reset_qpos = shared((self.n, model.nq))
        self._reset_qvel = shared((self.n, model.nv))
        self._mask = shared((self.n,), np.uint8)  # active slots (step) or slots to reset
        self._flags = shared((3,), np.int64)  # nstep, mask used, qvel used
        self._workers: list[tuple[Any, int, int]] = []
        ctx = mp.get_context("fork")
        try:
            for lo, hi in self._chunks[1:]:
                cmd_r, cmd_w = os.pipe()
                done_r, done_w = os.pipe()
                proc = ctx.Process(target=self._serve, args=(lo, hi, cmd_r, done_w), daemon=True)
                try:
                    proc.start()
                finally:
                    os.close(cmd_r)
                    os.close(done_w)
                    if proc.pid is None:  # not started: its pipe's other ends go too
                        os.close(cmd_w)
                        os.close(done_r)
                self._workers.append((proc, cmd_w, done_r))
        except BaseException:
            self.close()  # the workers started so far
            raise
        self._keep_only(*self._chunks[0])

    def _keep_only(self, lo: int, hi: int) -> None:
        """Let go of the ``MjData`` of every slot outside [lo, hi). After the fork each process
        steps its own block alone, and its copies of the others' would stay in its memory once
        their owner had written to them (copy on write): one ``MjData`` per slot in all, about
        0.45 MB each on reacher2's model."""
        for i in [*range(lo), *range(hi, self.n)]:
            self.datas[i] = None
            self._views[i] = None
        _trim_heap()

    # -- in a worker ---------------------------------------------------------------------------
    def _serve(self, lo: int, hi: int, cmd_r: int, done_w: int) -> None:
        self._keep_only(lo, hi)
        while True:
            command = os.read(cmd_r, 1)
            if command in (b"", b"q"):
                return
            try:
                self._run_chunk(command, lo, hi)
                os.write(done_w, b"k")
            except BaseException:  # reported to the parent, which raises
                message = traceback.format_exc().encode()[-4000:]
                os.write(done_w, b"e" + len(message).to_bytes(4, "little") + message)

    def _run_chunk(self, command: bytes, lo: int, hi: int) -> None:
        nstep, use_mask, use_qvel = (int(x) for x in self._flags)
        if command == b"s":
            self._step_chunk(lo, hi, self._ctrl, nstep, self._mask if use_mask else None,
                             self._qvel_in if use_qvel else None)
        else:
            self._reset_chunk(lo, hi)

    def _reset_chunk(self, lo: int, hi: int) -> None:
        for i in range(lo, hi):
            if self._mask[i]:
                self._reset_slot(i, self._reset_qpos[i], self._reset_qvel[i])

    # -- in this process -----------------------------------------------------------------------
    def _broadcast(self, command: bytes) -> None:
        for _, cmd_w, _ in self._workers:
            os.write(cmd_w, command)
        self._run_chunk(command, *self._chunks[0])
        for proc, _, done_r in self._workers:
            answer = os.read(done_r, 1)
            if answer == b"k":
                continue
            if answer == b"e":
                size = int.from_bytes(os.read(done_r, 4), "little")
                raise RuntimeError("a MuJoCo stepping process failed:\n"
                                   + os.read(done_r, size).decode(errors="replace"))
            raise RuntimeError(f"a MuJoCo stepping process (pid {proc.pid}) died "
                               f"(exit code {proc.exitcode})")

    def step(self, ctrl: np.ndarray, nstep: int, *, active: np.ndarray | None = None,
             qvel: np.ndarray | None = None) -> None:
        """As :meth:`MjBatch.step`."""
        self._ctrl[:] = ctrl
        self._flags[:] = (nstep, active is not None, qvel is not None)
        if active is not None:
            self._mask[:] = active
        if qvel is not None:
            self._qvel_in[:] = qvel
        self._broadcast(b"s")

    def reset(self, slots: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """As :meth:`MjBatch.reset`."""
        slots = np.asarray(slots, dtype=np.int64)
        self._mask[:] = 0
        self._mask[slots] = 1
        self._reset_qpos[slots] = qpos
        self._reset_qvel[slots] = qvel
        self._broadcast(b"r")

    def close(self) -> None:
        for proc, cmd_w, done_r in self._workers:
            try:
                os.write(cmd_w, b"q")
            except OSError:
                pass
            proc.join(timeout=5)
            if proc.is_alive():
                proc.kill()
            os.close(cmd_w)
            os.close(done_r)
        self._workers = []

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass
