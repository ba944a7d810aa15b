"""grid4: a 9 x 9 grid with a 3 x 3 block in the middle and four tasks, one goal per corner.

Observation: a one-hot of the 81 cells. Actions 0 = +x, 1 = +y, 2 = -x, 3 = -y; blocked moves
stay put. Horizon 20. True reward of task k: +1 on the step that enters goal k, 0 on every
other step (it names the task, as the tabular contract asks). Expert: BFS shortest paths, ties broken
with the caller's generator. ``Grid4.tabular()`` gives the grid as an exact finite MDP per task,
for exact methods (``mce-irl``) and the exact reward measures.

Each task is also a single gymnasium environment, ``mtirl/Grid4BottomLeft-v0`` and so on; from a
fresh interpreter name the module too: ``gymnasium.make("mtirl_example.grid4:mtirl/Grid4TopRight-v0")``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from mtirl.plugin import (
    Scene,
    Suite,
    SuiteSpec,
    TabularMDP,
    TaskSpec,
    ValueMapSpec,
    param,
    register_task_envs,
)

MTIRL_API = "0.2"  # the plugin API this module is built for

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


def start_cells(task: int) -> np.ndarray:
    """Every free cell except the task's goal: int [71, 2]."""
    return CELLS[~(CELLS == np.array(GOALS[task])).all(-1)]


def tabular() -> TabularMDP:
    """grid4 as a finite MDP per task: the free cells (``CELLS``, row-major in x), then the
    absorbing state.

    Under task k a step into goal k ends the episode: it leads to the absorbing state, earns +1
    (every other step 0), and succeeds. Steps from the other goals are ordinary moves. Starts are
    uniform over the free cells other than the task's goal.
    """
    n = len(CELLS)
    index = {tuple(c): i for i, c in enumerate(CELLS.tolist())}
    moved = np.stack([[index[tuple(c)] for c in move(CELLS, np.full(n, a)).tolist()]
                      for a in range(4)], -1)  # [n, 4]
    absorbing_state = n
    k = len(GOALS)
    next_state = np.full((k, n + 1, 4), absorbing_state, dtype=np.int64)
    success = np.zeros((k, n + 1, 4), dtype=bool)
    reward = np.zeros((k, n + 1, 4), dtype=np.float32)
    start = np.zeros((k, n + 1))
    for task, goal in enumerate(GOALS):
        into_goal = moved == index[goal]
        next_state[task, :n] = np.where(into_goal, absorbing_state, moved)
        success[task, :n] = into_goal
        reward[task, :n] = into_goal
        start[task, :n] = 1.0
        start[task, index[goal]] = 0.0
        start[task] /= start[task].sum()
    absorbing = np.zeros(n + 1, dtype=bool)
    absorbing[-1] = True
    return TabularMDP(obs=np.concatenate([onehot(CELLS), np.zeros((1, N * N), np.float32)]),
                      absorbing=absorbing, next_state=next_state, reward=reward, success=success,
                      start=start)


class Grid4Env(VectorEnv):
    """All slots stepped at once; ``reset(options={"start_cells": int [num_envs, 2]})`` pins the
    starts."""

    metadata = {"autoreset_mode": AutoresetMode.DISABLED}

    def __init__(self, task_ids: np.ndarray, horizon: int, seed: int | None) -> None:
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
        if options and "start_cells" in options:
            cells = np.asarray(options["start_cells"], dtype=np.int64)
            if cells.shape != (self.num_envs, 2):
                raise ValueError(f"start_cells has shape {cells.shape}, expected ({self.num_envs}, 2)")
            self.pos = cells.copy()
        else:
            self.pos = np.empty((self.num_envs, 2), dtype=np.int64)
            for i, task in enumerate(self.task_ids):
                starts = start_cells(task)
                self.pos[i] = starts[self.rng.integers(len(starts))]
        self.t = np.zeros(self.num_envs, dtype=np.int64)
        self.active = np.ones(self.num_envs, dtype=bool)
        self.reached = (self.pos == self.goals).all(-1)
        return onehot(self.pos), self._info()

    def step(self, actions):
        act = self.active.copy()
        self.pos[act] = move(self.pos[act], np.asarray(actions, dtype=np.int64)[act])
        self.t[act] += 1
        term = act & (self.pos == self.goals).all(-1)
        trunc = act & ~term & (self.t >= self.horizon)
        self.reached |= term
        self.active &= ~(term | trunc)
        reward = term.astype(np.float32)
        return onehot(self.pos), reward, term, trunc, self._info()

    def _info(self):
        return {"success": self.reached.copy(), "position": self.pos.astype(np.float32)}


class Grid4TaskEnv(gym.Env):
    """One task of grid4 as a single gymnasium environment."""

    metadata = {"render_modes": []}

    def __init__(self, task: int = 0, horizon: int = 20) -> None:
        self._vec = Grid4Env(np.array([task]), horizon, None)
        self.observation_space = self._vec.single_observation_space
        self.action_space = self._vec.single_action_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is None and not hasattr(self, "_seeded"):  # draw the first starts from np_random
            seed = int(self.np_random.integers(2**31))
        self._seeded = True
        obs, info = self._vec.reset(seed=seed, options=options)
        return obs[0], {k: v[0] for k, v in info.items()}

    def step(self, action):
        obs, r, term, trunc, info = self._vec.step(np.array([action]))
        return obs[0], float(r[0]), bool(term[0]), bool(trunc[0]), {k: v[0] for k, v in info.items()}


GYMNASIUM_IDS = register_task_envs("Grid4", TASKS, Grid4TaskEnv)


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
        # finite_states: observations are one-hot cells, so the networks evaluate each distinct
        # input row once per pass (the framework's run.unique_rows)
        self.spec = SuiteSpec("grid4", TASKS, gym.spaces.Box(0.0, 1.0, (N * N,), np.float32),
                              gym.spaces.Discrete(4), self.config.horizon, finite_states=True)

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

    def reset_options_all_starts(self) -> tuple[int, dict[str, Any]]:
        starts = [start_cells(t) for t in range(len(TASKS))]
        return len(starts[0]), {"start_cells": np.concatenate(starts)}

    def tabular(self) -> TabularMDP:
        return tabular()
