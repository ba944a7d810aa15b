"""grid2: the S-GAIL paper's two-goal 11 x 11 grid world.

Layout from the authors' code: twelve puddle cells form a "+" of walls, three cells long from each
edge; the centre is open. Goals are (0, 0) (task ``bottom_left``) and (10, 10) (``top_right``).
Actions 0 = +x, 1 = +y, 2 = -x, 3 = -y; a move into a puddle or off the grid leaves the agent in
place. An episode ends at the goal or after the horizon (25). Starts are uniform over free cells
other than the task's goal.

Observation (``suite.encoding``): by default a one-hot of the cell (121 numbers). The authors'
code fed its networks (x, y) / 10 (``encoding=xy``). With that smooth input the discriminator's f
and the policy generalise the usual direction of travel across the grid, and every adversarial
learner we ran stopped at the cells whose shortest path must first move away from the goal
(about 82% of starts; the imitation library's AIRL plateaued at the same place). The one-hot
encoding removes that bias; the paper does not say which input it used.

True reward of task k: +1 on the step that enters goal k, 0 on every other step, so the true
return of an episode is 1 when it succeeds and 0 when it does not, and with the discount gamma
the optimal policy takes a shortest path to goal k. It is the task's reward because it pays for
exactly what the task asks (reach goal k) and nothing else, and it names the task: task j's
reward pays for goal j instead, so on the shared dynamics of the reward measures, where either
goal ends the episode, the other task's reward leads to the wrong goal. (An earlier version paid
-1 per step on both tasks: one table for both, which no reward measure could tell apart.)
"""

from __future__ import annotations

import dataclasses
from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from mtirl_tasks.settings import Encoding, Grid2Config, Layout

from mtirl.api import (
    Policy,
    Scene,
    Suite,
    SuiteSpec,
    TabularMDP,
    TaskSpec,
    ValueMapSpec,
    register_task_envs,
)

SIZE = 11
PUDDLES = ((5, 0), (5, 1), (5, 2), (5, 8), (5, 9), (5, 10),
           (0, 5), (1, 5), (2, 5), (8, 5), (9, 5), (10, 5))
GOALS = ((0, 0), (10, 10))
TASKS = (TaskSpec("bottom_left", 0, (220, 50, 47)), TaskSpec("top_right", 1, (38, 139, 210)))
MOVES = np.array([(1, 0), (0, 1), (-1, 0), (0, -1)], dtype=np.int64)

LAYOUTS = {
    "plus": PUDDLES,
    # every wall moved: the vertical ones to x = 3 (bottom) and x = 7 (top), the horizontal ones
    # to y = 7 (left) and y = 3 (right); goals unchanged, every free cell still within 20 steps
    "shifted": ((3, 0), (3, 1), (3, 2), (7, 8), (7, 9), (7, 10),
                (0, 7), (1, 7), (2, 7), (8, 3), (9, 3), (10, 3)),
}
"""Puddle layouts: ``plus`` is the paper's; ``shifted`` is a grid the demonstrator never saw, on
which learned rewards are tested (``suite.layout=shifted`` trains there too)."""


def free_mask(layout: str = "plus") -> np.ndarray:
    """bool [x, y]: cells that are not puddles."""
    free = np.ones((SIZE, SIZE), dtype=bool)
    for x, y in LAYOUTS[layout]:
        free[x, y] = False
    return free


FREE = free_mask("plus")  # indexed [x, y]


def move(pos: np.ndarray, actions: np.ndarray, free: np.ndarray = FREE) -> np.ndarray:
    """Deterministic moves for int positions [N, 2]; blocked moves stay put."""
    new = pos + MOVES[actions]
    inside = ((new >= 0) & (new < SIZE)).all(-1)
    clipped = np.clip(new, 0, SIZE - 1)
    ok = inside & free[clipped[:, 0], clipped[:, 1]]
    return np.where(ok[:, None], new, pos)


def obs_dim(encoding: Encoding) -> int:
    return 2 if encoding == "xy" else SIZE * SIZE


def to_obs(pos: np.ndarray, encoding: Encoding = "xy") -> np.ndarray:
    """int cells [N, 2] -> observations: (x, y) / 10, or a one-hot of the cell x * 11 + y."""
    pos = np.asarray(pos)
    if encoding == "xy":
        return (pos / (SIZE - 1)).astype(np.float32)
    out = np.zeros((len(pos), SIZE * SIZE), dtype=np.float32)
    out[np.arange(len(pos)), pos[:, 0] * SIZE + pos[:, 1]] = 1.0
    return out


def to_cells(obs: np.ndarray) -> np.ndarray:
    """Observations of either encoding -> int cells [N, 2]."""
    obs = np.asarray(obs)
    if obs.shape[-1] == 2:
        return np.rint(obs * (SIZE - 1)).astype(np.int64)
    idx = obs.argmax(-1)
    return np.stack([idx // SIZE, idx % SIZE], -1).astype(np.int64)


def distances(goal: tuple[int, int], layout: str = "plus") -> np.ndarray:
    """Shortest-path length from every cell to `goal` by BFS ([x, y]; -1 for puddles)."""
    free = free_mask(layout)
    dist = np.full((SIZE, SIZE), -1, dtype=np.int64)
    dist[goal] = 0
    queue = deque([goal])
    while queue:
        cell = queue.popleft()
        for a in range(4):
            (nx, ny), = move(np.array([cell]), np.array([a]), free)
            if dist[nx, ny] < 0:
                dist[nx, ny] = dist[cell] + 1
                queue.append((int(nx), int(ny)))
    return dist


DIST = np.stack([distances(g) for g in GOALS])  # [task, x, y]
FREE_CELLS = np.argwhere(FREE)  # [109, 2]


def start_cells(task: int, layout: str = "plus") -> np.ndarray:
    """Every free cell except the task's goal: [108, 2]."""
    free_cells = np.argwhere(free_mask(layout))
    keep = ~(free_cells == np.array(GOALS[task])).all(-1)
    return free_cells[keep]


def tabular(encoding: Encoding = "onehot", layout: str = "plus") -> tuple[TabularMDP, np.ndarray]:
    """The grid as a finite MDP per task (:class:`mtirl.api.TabularMDP`), and the (x, y) of each
    real state [S - 1, 2] (the free cells, row-major in x).

    Under task k a step into goal k ends the episode: it leads to the absorbing state, earns the
    task's reward +1 (every other step 0), and succeeds. Steps from the other goal are ordinary
    moves. Starts are uniform over the free cells other than the task's goal.
    """
    free = free_mask(layout)
    cells = np.argwhere(free)
    n = len(cells)
    index = {tuple(c): i for i, c in enumerate(cells)}
    moved = np.zeros((n, 4), dtype=np.int64)
    for a in range(4):
        moved[:, a] = [index[tuple(c)] for c in move(cells, np.full(n, a), free)]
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
    obs = np.concatenate([to_obs(cells, encoding), np.zeros((1, obs_dim(encoding)), np.float32)])
    absorbing = np.zeros(n + 1, dtype=bool)
    absorbing[-1] = True
    return TabularMDP(obs=obs, absorbing=absorbing, next_state=next_state, reward=reward,
                      success=success, start=start), cells


class GridVectorEnv(VectorEnv):
    """All episodes of all tasks stepped at once in array operations.

    Gymnasium vector-env conventions with ``autoreset_mode`` DISABLED: a finished slot ignores
    its actions and returns its last observation until ``reset``. ``reset(options=...)`` accepts
    ``{"start_cells": int array [num_envs, 2]}`` to pin the starts.
    """

    metadata = {"autoreset_mode": AutoresetMode.DISABLED}

    def __init__(self, task_ids: np.ndarray, horizon: int, seed: int | None = None,
                 encoding: Encoding = "xy", layout: Layout = "plus") -> None:
        self.encoding = encoding
        self.layout = layout
        self.free = free_mask(layout)
        self.task_ids = np.asarray(task_ids, dtype=np.int64)
        self.num_envs = len(self.task_ids)
        self.horizon = horizon
        self.single_observation_space = gym.spaces.Box(0.0, 1.0, (obs_dim(encoding),), np.float32)
        self.single_action_space = gym.spaces.Discrete(4)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.goals = np.array(GOALS, dtype=np.int64)[self.task_ids]
        self._rng = np.random.default_rng(seed)
        self._starts = [start_cells(t, layout) for t in range(len(GOALS))]
        self.pos = np.zeros((self.num_envs, 2), dtype=np.int64)
        self.t = np.zeros(self.num_envs, dtype=np.int64)
        self.active = np.zeros(self.num_envs, dtype=bool)
        self.reached = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if options and "start_cells" in options:
            cells = np.asarray(options["start_cells"], dtype=np.int64)
            if cells.shape != (self.num_envs, 2):
                raise ValueError(f"start_cells has shape {cells.shape}, expected ({self.num_envs}, 2)")
            self.pos = cells.copy()
        else:
            self.pos = np.empty((self.num_envs, 2), dtype=np.int64)
            for task, starts in enumerate(self._starts):
                slots = np.flatnonzero(self.task_ids == task)
                self.pos[slots] = starts[self._rng.integers(len(starts), size=len(slots))]
        self.t[:] = 0
        self.active[:] = True
        self.reached[:] = (self.pos == self.goals).all(-1)
        return to_obs(self.pos, self.encoding), self._info()

    def step(self, actions):
        actions = np.asarray(actions, dtype=np.int64)
        act = self.active.copy()
        self.pos[act] = move(self.pos[act], actions[act], self.free)
        self.t[act] += 1
        reached = act & (self.pos == self.goals).all(-1)
        self.reached |= reached
        terminated = reached
        truncated = act & ~reached & (self.t >= self.horizon)
        reward = reached.astype(np.float32)
        self.active &= ~(terminated | truncated)
        return to_obs(self.pos, self.encoding), reward, terminated, truncated, self._info()

    def _info(self) -> dict[str, Any]:
        return {"success": self.reached.copy(), "position": self.pos.astype(np.float32)}


class GridEnv(gym.Env):
    """One task of grid2 as a single gymnasium environment (``mtirl/Grid2BottomLeft-v0``...),
    observing the suite's default one-hot cells unless ``encoding="xy"`` is passed to make."""

    metadata = {"render_modes": []}

    def __init__(self, task: int = 0, horizon: int = 25, encoding: Encoding = "onehot",
                 layout: Layout = "plus") -> None:
        self._vec = GridVectorEnv(np.array([task]), horizon, encoding=encoding, layout=layout)
        self.observation_space = self._vec.single_observation_space
        self.action_space = self._vec.single_action_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is None and not hasattr(self, "_seeded"):
            seed = int(self.np_random.integers(2**31))
        self._seeded = True
        obs, info = self._vec.reset(seed=seed, options=options)
        return obs[0], {k: v[0] for k, v in info.items()}

    def step(self, action):
        obs, r, term, trunc, info = self._vec.step(np.array([action]))
        return obs[0], float(r[0]), bool(term[0]), bool(trunc[0]), {k: v[0] for k, v in info.items()}


GYMNASIUM_IDS = register_task_envs("Grid2", TASKS, GridEnv)


class BFSExpert:
    """Shortest paths by BFS; among equally short moves, one is drawn with the caller's RNG."""

    def __init__(self, layout: Layout = "plus") -> None:
        self._optimal = np.zeros((len(GOALS), SIZE, SIZE, 4), dtype=bool)
        cells = np.argwhere(np.ones((SIZE, SIZE), dtype=bool))
        free = free_mask(layout)
        for task in range(len(GOALS)):
            d = distances(GOALS[task], layout)
            for a in range(4):
                nxt = move(cells, np.full(len(cells), a), free)
                ok = d[nxt[:, 0], nxt[:, 1]] == d[cells[:, 0], cells[:, 1]] - 1
                self._optimal[task, cells[:, 0], cells[:, 1], a] = ok & (d[cells[:, 0], cells[:, 1]] > 0)

    def act(self, obs, context, *, deterministic, generator=None):
        cells = to_cells(obs.numpy())
        task = context.argmax(-1).numpy()
        mask = torch.from_numpy(self._optimal[task, cells[:, 0], cells[:, 1]].astype(np.float32))
        mask[mask.sum(-1) == 0] = 1.0  # at the goal (or a puddle): any action
        if deterministic:
            return mask.argmax(-1)
        return torch.multinomial(mask, 1, generator=generator).squeeze(-1)


class Grid2(Suite):
    """The S-GAIL paper's two-goal 11 x 11 grid world with a "+" of puddles."""

    Config = Grid2Config

    def __init__(self, config: Grid2Config | None = None) -> None:
        super().__init__(config or Grid2Config())
        self.spec = SuiteSpec(
            name="grid2", tasks=TASKS,
            observation_space=gym.spaces.Box(0.0, 1.0, (obs_dim(self.config.encoding),), np.float32),
            action_space=gym.spaces.Discrete(4), horizon=self.config.horizon, finite_states=True)

    def make_env(self, envs_per_task: int, seed: int) -> GridVectorEnv:
        return GridVectorEnv(np.repeat(np.arange(len(TASKS)), envs_per_task),
                             self.config.horizon, seed, self.config.encoding, self.config.layout)

    def expert(self) -> Policy:
        return BFSExpert(self.config.layout)

    def scene(self) -> Scene:
        obstacles = np.array([(x - 0.5, y - 0.5, 1.0, 1.0) for x, y in LAYOUTS[self.config.layout]],
                             dtype=np.float32)
        return Scene(bounds=(-0.5, -0.5, SIZE - 0.5, SIZE - 0.5), obstacles=obstacles,
                     targets=np.array(GOALS, dtype=np.float32), target_radius=0.35)

    def value_map(self) -> ValueMapSpec:
        # Row 0 of the image is the top of the grid (y = 10).
        ys, xs = np.meshgrid(np.arange(SIZE - 1, -1, -1), np.arange(SIZE), indexing="ij")
        cells = np.stack([xs.ravel(), ys.ravel()], -1)
        return ValueMapSpec(obs=to_obs(cells, self.config.encoding),
                            mask=free_mask(self.config.layout)[xs, ys])

    def reset_options_all_starts(self) -> tuple[int, dict[str, Any]]:
        starts = [start_cells(t, self.config.layout) for t in range(len(TASKS))]
        return len(starts[0]), {"start_cells": np.concatenate(starts)}

    def tabular(self) -> TabularMDP:
        return tabular(self.config.encoding, self.config.layout)[0]

    def transfer_variants(self) -> dict[str, Suite]:
        """The other layouts: same goals and observations, walls the demonstrator never saw."""
        return {name: Grid2(dataclasses.replace(self.config, layout=name))
                for name in LAYOUTS if name != self.config.layout}
