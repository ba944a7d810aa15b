"""Many copies of one MuJoCo model stepped together: a pool of ``MjData``, one per slot, split
over threads.

MuJoCo's Python bindings release the GIL inside ``mj_step``, so two threads step two halves of
the slots at once. Each slot keeps its own ``MjData`` from one step to the next, warm start of
the constraint solver included, so a slot's trajectory is bit for bit what a single gymnasium
environment computes with the same calls (``mujoco.rollout`` restarts every rollout from a
state vector, which drops the warm start and the positions of the integrator's last stage that
gymnasium's Reacher reads its reward from). The only Python per slot is the call itself and the
copy of a few numbers into shared arrays; observations, rewards and infos are then array
operations over all slots.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np


def default_threads() -> int:
    """Threads to step with: the run's cores (:func:`mtirl.api.available_cores`), at most 2."""
    from mtirl.api import available_cores

    return min(2, available_cores())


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
        self.datas = [mujoco.MjData(model) for _ in range(self.n)]
        self.bodies = list(bodies)
        self.qpos = np.zeros((self.n, model.nq))
        self.qvel = np.zeros((self.n, model.nv))
        self._xpos_all = np.zeros((self.n, model.nbody, 3))
        # each MjData's arrays as numpy views, fetched once (a fresh view per access costs more
        # than the copy)
        self._views = [(d.qpos, d.qvel, d.xpos) for d in self.datas]
        self.threads = default_threads() if threads <= 0 else int(threads)
        bounds = np.linspace(0, self.n, min(self.threads, max(self.n, 1)) + 1).astype(int)
        self._chunks = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
        self._pool = (ThreadPoolExecutor(len(self._chunks) - 1, thread_name_prefix="mtirl-mj")
                      if len(self._chunks) > 1 else None)

    def body_xpos(self) -> np.ndarray:
        """[n, len(bodies), 3] world positions of the bodies named at construction."""
        return self._xpos_all[:, self.bodies]

    def _gather(self, i: int) -> None:
        qpos, qvel, xpos = self._views[i]
        self.qpos[i] = qpos
        self.qvel[i] = qvel
        self._xpos_all[i] = xpos

    def _step_chunk(self, lo: int, hi: int, ctrl: np.ndarray, nstep: int) -> None:
        mj_step, m, datas, views = self._mujoco.mj_step, self.model, self.datas, self._views
        qpos_out, qvel_out, xpos_out = self.qpos, self.qvel, self._xpos_all
        for i in range(lo, hi):
            d = datas[i]
            d.ctrl = ctrl[i]
            mj_step(m, d, nstep)
            qpos, qvel, xpos = views[i]
            qpos_out[i] = qpos
            qvel_out[i] = qvel
            xpos_out[i] = xpos

    def step(self, ctrl: np.ndarray, nstep: int) -> None:
        """Set every slot's controls to ``ctrl[i]`` and call ``mj_step(model, data, nstep)``.

        (gymnasium's MuJoCo environments then call ``mj_rnePostConstraint``, which only fills
        derived accelerations and forces - ``cacc``, ``cfrc_int``, ``cfrc_ext`` - that nothing
        here reads; it is skipped.)
        """
        ctrl = np.ascontiguousarray(ctrl, dtype=np.float64)
        if self._pool is None:
            for lo, hi in self._chunks:
                self._step_chunk(lo, hi, ctrl, nstep)
            return
        futures = [self._pool.submit(self._step_chunk, lo, hi, ctrl, nstep)
                   for lo, hi in self._chunks[1:]]
        self._step_chunk(*self._chunks[0], ctrl, nstep)  # the calling thread takes one chunk
        for f in futures:
            f.result()

    def reset(self, slots: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """What gymnasium's ``MujocoEnv.reset`` does for the given slots: ``mj_resetData``, then
        ``set_state(qpos[k], qvel[k])`` (which ends with ``mj_forward``)."""
        mj = self._mujoco
        for k, i in enumerate(np.asarray(slots, dtype=np.int64)):
            d = self.datas[i]
            mj.mj_resetData(self.model, d)
            d.qpos[:] = qpos[k]
            d.qvel[:] = qvel[k]
            mj.mj_forward(self.model, d)
            self._gather(int(i))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
