"""grid4: a 9 x 9 grid with a 3 x 3 block in the middle and four tasks, one goal per corner.

Observation: a one-hot of the 81 cells. Actions 0 = +x, 1 = +y, 2 = -x, 3 = -y; blocked moves
stay put. Horizon 20. True reward: -1 per step taken. Expert: BFS shortest paths, ties broken
with the caller's generator.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from mtirl.plugin import Scene, Suite, SuiteSpec, TaskSpec, ValueMapSpec, param

N = 9
BLOCK = [(x, y) for x in (3, 4, 5) for y in (3, 4, 5)]
GOALS = ((0, 0), (8, 0), (0, 8), (8, 8))
TASKS = (TaskSpec("bottom_left", 0, (220, 50, 47)), TaskSpec("bottom_right", 1, (133, 153, 0)),
         TaskSpec("top_left", 2, (181, 137, 0)), TaskSpec("top_right", 3, (38, 139, 210)))
MOVES = np.array([(1, 0), (0, 1), (-1, 0), (0, -1)])
FREE = np.ones((N, N), dtype=bool)
for _c in BLOCK:
    FREE[_c] = False


def move(pos: np.ndarray, a: np.ndarray) -> np.ndarray:
    new = pos + MOVES[a]
    ok = ((new >= 0) & (new < N)).all(-1)
    ok &= FREE[np.clip(new[:, 0], 0, N - 1), np.clip(new[:, 1], 0, N - 1)]
    return np.where(ok[:, None], new, pos)


def onehot(pos: np.ndarray) -> np.ndarray:
    out = np.zeros((len(pos), N * N), dtype=np.float32)
    out[np.arange(len(pos)), pos[:, 0] * N + pos[:, 1]] = 1
    return out


def bfs(goal) -> np.ndarray:
    d = np.full((N, N), -1)
    d[goal] = 0
    q = deque([goal])
    while q:
        c = q.popleft()
        for a in range(4):
            (x, y), = move(np.array([c]), np.array([a]))
            if d[x, y] < 0:
                d[x, y] = d[c] + 1
                q.append((int(x), int(y)))
    return d


DIST = np.stack([bfs(g) for g in GOALS])
CELLS = np.argwhere(FREE)


class Grid4Env(VectorEnv):
    metadata = {"autoreset_mode": AutoresetMode.DISABLED}

    def __init__(self, task_ids: np.ndarray, horizon: int, seed: int) -> None:
        self.task_ids = np.asarray(task_ids, dtype=np.int64)
        self.num_envs = len(self.task_ids)
        self.horizon = horizon
        self.single_observation_space = gym.spaces.Box(0.0, 1.0, (N * N,), np.float32)
        self.single_action_space = gym.spaces.Discrete(4)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.goals = np.array(GOALS)[self.task_ids]
        self.rng = np.random.default_rng(seed)

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.pos = np.empty((self.num_envs, 2), dtype=np.int64)
        for i, g in enumerate(self.goals):
            starts = CELLS[~(CELLS == g).all(-1)]
            self.pos[i] = starts[self.rng.integers(len(starts))]
        self.t = np.zeros(self.num_envs, dtype=np.int64)
        self.active = np.ones(self.num_envs, dtype=bool)
        self.reached = np.zeros(self.num_envs, dtype=bool)
        return onehot(self.pos), self._info()

    def step(self, actions):
        act = self.active.copy()
        self.pos[act] = move(self.pos[act], np.asarray(actions, dtype=np.int64)[act])
        self.t[act] += 1
        term = act & (self.pos == self.goals).all(-1)
        trunc = act & ~term & (self.t >= self.horizon)
        self.reached |= term
        self.active &= ~(term | trunc)
        reward = np.where(act, -1.0, 0.0).astype(np.float32)
        return onehot(self.pos), reward, term, trunc, self._info()

    def _info(self):
        return {"success": self.reached.copy(), "position": self.pos.astype(np.float32)}


class BFSExpert:
    def act(self, obs, context, *, deterministic, generator=None):
        idx = obs.argmax(-1).numpy()
        cells = np.stack([idx // N, idx % N], -1)
        task = context.argmax(-1).numpy()
        mask = np.zeros((len(cells), 4), dtype=np.float32)
        for a in range(4):
            nxt = move(cells, np.full(len(cells), a))
            mask[:, a] = DIST[task, nxt[:, 0], nxt[:, 1]] == DIST[task, cells[:, 0], cells[:, 1]] - 1
        mask[mask.sum(-1) == 0] = 1
        m = torch.from_numpy(mask)
        return m.argmax(-1) if deterministic else torch.multinomial(m, 1, generator=generator).squeeze(-1)


@dataclass(frozen=True)
class Grid4Config:
    """Settings of grid4."""

    horizon: int = param(20, "episode length limit", ge=1)


class Grid4(Suite):
    """A 9 x 9 grid with a central block and one task per corner."""

    Config = Grid4Config

    def __init__(self, config: Grid4Config | None = None) -> None:
        super().__init__(config or Grid4Config())
        self.spec = SuiteSpec("grid4", TASKS, gym.spaces.Box(0.0, 1.0, (N * N,), np.float32),
                              gym.spaces.Discrete(4), self.config.horizon)

    def make_env(self, envs_per_task: int, seed: int) -> Grid4Env:
        return Grid4Env(np.repeat(np.arange(len(TASKS)), envs_per_task), self.config.horizon, seed)

    def expert(self):
        return BFSExpert()

    def scene(self) -> Scene:
        return Scene(bounds=(-0.5, -0.5, N - 0.5, N - 0.5),
                     obstacles=np.array([(2.5, 2.5, 3.0, 3.0)], dtype=np.float32),
                     targets=np.array(GOALS, dtype=np.float32))

    def value_map(self) -> ValueMapSpec:
        ys, xs = np.meshgrid(np.arange(N - 1, -1, -1), np.arange(N), indexing="ij")
        cells = np.stack([xs.ravel(), ys.ravel()], -1)
        return ValueMapSpec(obs=onehot(cells), mask=FREE[xs, ys])
