"""A vector environment whose slots are stepped in worker processes, for suites whose single
environment is slow enough (MuJoCo arms, hundreds of physics steps per second of simulated time)
that one core cannot feed a training run.

:class:`WorkerVectorEnv` follows the contract of :meth:`mtirl.api.Suite.make_env`: gymnasium's
vector API with ``autoreset_mode`` DISABLED (a finished slot is not stepped again until the next
``reset``: it repeats its last observation and info with reward 0 and both flags False), a
``task_ids`` attribute, and ``info`` merged into arrays (every key the single environments give,
stacked over slots). Slots are split into contiguous blocks, one per worker; each worker steps
its block in turn while the others do theirs. With ``workers=0`` the blocks are stepped in this
process, with identical results: a slot's episode depends only on its own seed, never on which
process steps it.

Workers are forked on Linux: they start at once, with every module already imported, and a
script that builds environments at import time (no ``if __name__ == "__main__"`` guard) works as
it does without workers. A worker only builds and steps its environments (no torch, no OpenGL).
Elsewhere they start with ``forkserver``, importing the modules named in `preload` once.
"""

from __future__ import annotations

import multiprocessing as mp
import multiprocessing.connection
import sys
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

EnvFactory = Callable[[], gym.Env]


class _Block:
    """Some slots' environments, stepped in turn; finished slots are skipped."""

    def __init__(self, factories: Sequence[EnvFactory]) -> None:
        self.envs = [f() for f in factories]
        self.n = len(self.envs)
        self.done = np.ones(self.n, dtype=bool)
        self.last_obs: list[Any] = [None] * self.n
        self.last_info: list[dict[str, Any]] = [{}] * self.n

    def reset(self, seeds: Sequence[int | None], options: dict[str, Any] | None):
        for i, (env, seed) in enumerate(zip(self.envs, seeds)):
            self.last_obs[i], self.last_info[i] = env.reset(seed=seed, options=options)
        self.done[:] = False
        return np.stack(self.last_obs), _merge(self.last_info)

    def step(self, actions: np.ndarray):
        reward = np.zeros(self.n)
        term = np.zeros(self.n, dtype=bool)
        trunc = np.zeros(self.n, dtype=bool)
        for i, env in enumerate(self.envs):
            if self.done[i]:
                continue
            obs, r, te, tr, info = env.step(actions[i])
            self.last_obs[i], self.last_info[i] = obs, info
            reward[i], term[i], trunc[i] = r, te, tr
            self.done[i] = te or tr
        return np.stack(self.last_obs), reward, term, trunc, _merge(self.last_info)

    def close(self) -> None:
        for env in self.envs:
            env.close()


def _merge(infos: Sequence[dict[str, Any]]) -> dict[str, np.ndarray]:
    """One dict of arrays [n, ...] from n per-slot dicts with the same keys."""
    return {key: np.stack([np.asarray(info[key]) for info in infos]) for key in infos[0]}


def _serve(conn: mp.connection.Connection, factories: Sequence[EnvFactory]) -> None:
    """A worker's loop: build the block, then answer reset/step/close until told to stop."""
    try:
        block = _Block(factories)
        conn.send(("ok", None))
    except BaseException:
        conn.send(("error", traceback.format_exc()))
        return
    while True:
        try:
            command, payload = conn.recv()
        except EOFError:  # the parent went away
            block.close()
            return
        try:
            if command == "close":
                block.close()
                conn.send(("ok", None))
                return
            result = block.reset(*payload) if command == "reset" else block.step(payload)
            conn.send(("ok", result))
        except BaseException:
            conn.send(("error", traceback.format_exc()))


class WorkerError(RuntimeError):
    """An environment raised inside a worker process (the message holds its traceback)."""


class WorkerVectorEnv(VectorEnv):
    """Slots from picklable environment factories, stepped in `workers` processes (0 = here).

    Args:
        factories: one callable per slot returning that slot's ``gym.Env`` (module-level classes
            or ``functools.partial`` of them, so that they can be sent to a worker).
        task_ids: int [num_envs], each slot's task.
        workers: worker processes; at most one per slot; 0 steps every slot in this process.
        preload: modules the fork server imports once for all workers.

    ``reset(seed=s)`` seeds slot i with ``s + i`` (as gymnasium's ``SyncVectorEnv``);
    ``reset(seed=None)`` lets every slot continue its own random stream.
    """

    def __init__(self, factories: Sequence[EnvFactory], task_ids: np.ndarray, *, workers: int = 0,
                 preload: Sequence[str] = ()) -> None:
        self.num_envs = len(factories)
        if self.num_envs == 0:
            raise ValueError("a vector environment needs at least one slot")
        self.task_ids = np.asarray(task_ids, dtype=np.int64)
        if self.task_ids.shape != (self.num_envs,):
            raise ValueError(f"task_ids has shape {self.task_ids.shape}, expected ({self.num_envs},)")
        self.metadata = {"autoreset_mode": AutoresetMode.DISABLED}
        self.workers = max(0, min(int(workers), self.num_envs))
        bounds = np.linspace(0, self.num_envs, max(self.workers, 1) + 1).round().astype(int)
        self._slices = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]
        self._local: list[_Block] = []
        self._conns: list[mp.connection.Connection] = []
        self._procs: list[mp.process.BaseProcess] = []
        self.closed = False
        probe = factories[0]()  # the spaces, from one environment built here
        self.single_observation_space = probe.observation_space
        self.single_action_space = probe.action_space
        probe.close()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        if self.workers == 0:
            self._local = [_Block(factories)]
            return
        if "fork" in mp.get_all_start_methods() and sys.platform.startswith("linux"):
            ctx = mp.get_context("fork")
        else:
            ctx = mp.get_context("forkserver")
            if preload:
                ctx.set_forkserver_preload(list(preload))
        try:
            for sl in self._slices:
                parent, child = ctx.Pipe()
                proc = ctx.Process(target=_serve, args=(child, list(factories[sl])), daemon=True)
                proc.start()
                child.close()
                self._conns.append(parent)
                self._procs.append(proc)
            self._gather()  # every block built (or the first error)
        except BaseException:
            self.close()
            raise

    def _gather(self) -> list[Any]:
        results, error = [], None
        for conn in self._conns:
            try:
                status, payload = conn.recv()
            except EOFError:
                status, payload = "error", "the worker process died"
            if status == "error" and error is None:
                error = payload
            results.append(payload)
        if error is not None:
            raise WorkerError(f"an environment failed in a worker process:\n{error}")
        return results

    def _call(self, command: str, payloads: list[Any]) -> list[Any]:
        if self.closed:
            raise RuntimeError("the vector environment is closed")
        if self._local:
            block = self._local[0]
            return [block.reset(*payloads[0]) if command == "reset" else block.step(payloads[0])]
        for conn, payload in zip(self._conns, payloads):
            conn.send((command, payload))
        return self._gather()

    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None):
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
        slices = self._slices if not self._local else [slice(0, self.num_envs)]
        parts = self._call("reset", [(seeds[sl], options) for sl in slices])
        obs = np.concatenate([p[0] for p in parts])
        return obs, _concat([p[1] for p in parts])

    def step(self, actions):
        actions = np.asarray(actions)
        slices = self._slices if not self._local else [slice(0, self.num_envs)]
        parts = self._call("step", [actions[sl] for sl in slices])
        obs, reward, term, trunc = (np.concatenate([p[k] for p in parts]) for k in range(4))
        return obs, reward, term, trunc, _concat([p[4] for p in parts])

    def close(self, **kwargs: Any) -> None:
        if self.closed:
            return
        self.closed = True
        for block in self._local:
            block.close()
        for conn in self._conns:
            try:
                conn.send(("close", None))
                conn.recv()
            except (EOFError, BrokenPipeError, OSError):
                pass
            conn.close()
        for proc in self._procs:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.kill()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass


def _concat(parts: Sequence[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
