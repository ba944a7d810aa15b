"""PointMaze suites: a force-actuated ball in gymnasium-robotics' mazes, several goal cells, one start.

Suites on gymnasium-robotics' ``PointMazeEnv`` (MuJoCo), each a set of tasks that share
the maze and the start region and differ only in the goal cell, which the task variable c alone
names (the goal is not in the observation):

- ``maze2``: the U-maze, start cell (2, 3) (the middle of the U's open side), goals cell (1, 1)
  (task ``top_left``) and cell (3, 1) (``bottom_left``), horizon 150. From the start the two
  goals lie in opposite directions, so a policy that ignores c reaches at most one.
- ``maze4``: the Medium maze, start cell (3, 3) (its central corridor), goals in its four
  corners: cells (1, 1) ``top_left``, (1, 6) ``top_right``, (6, 1) ``bottom_left`` and (6, 6)
  ``bottom_right``, each at the end of its own corridor; horizon 300.
- ``maze-goals``: maze4's maze and start with the goal in any free cell, a task family: each task
  is described by its goal's (x, y) / 4 rather than a one-hot; it trains on the 12 cells of the
  start's checkerboard colour and holds out the other 13 (:class:`MazeGoals`).

Cells are gymnasium-robotics' (row i, column j) of the maze map, row 0 at the top; a cell is one
unit wide and cell (i, j)'s centre is at x = j + 0.5 - width / 2, y = height / 2 - (i + 0.5).

Observation: gymnasium-robotics' ``observation`` only, the ball's (x, y, vx, vy), float32; its
``achieved_goal`` and ``desired_goal`` are dropped. Action: force (x, y) in [-1, 1] (clipped by
the environment, times its gear of 100). One step is 0.01 s; the environment clips each
velocity to +-5 before stepping.

Starts: the start cell's centre plus gymnasium-robotics' own uniform noise of +-``start_noise``
(0.25) cell in x and y, drawn from the environment's seeded random stream. The environment adds
the same noise to the goal; here the goal is put back on its cell's centre at every reset, so
each task's goal is fixed.

Success is gymnasium-robotics' ``info["success"]``: the ball within 0.45 of the goal. The episode
terminates on success (absorbing state after it; ``terminate_on_success=false`` runs to the
horizon) or is truncated at the horizon. The true reward is gymnasium-robotics' ``sparse`` one, 1
within 0.45 of the goal and 0 elsewhere (``reward_type=dense`` gives its ``exp(-|ball - goal|)``,
which is straight-line distance and ignores the walls).

The expert is a breadth-first search over free cells from the goal cell and a PD controller
towards the centre of the next cell on the shortest path (the goal itself once in its cell):
``a = clip(10 (target - position) - 1 velocity, -1, 1)``.

Rollout views are top-down: the walls as obstacles, the goals as targets of radius 0.45 (the
success distance) and the ball's path. Episode metrics are the ball's final and minimum distance
to the goal. V(s, c) maps are drawn on a lattice of ``value_map_resolution`` points per cell over
the maze, the ball at rest.

gymnasium-robotics writes every maze it builds to an XML file in the temporary directory and
never removes it; this suite builds each environment inside a private temporary directory that
it deletes as soon as the model is loaded.
"""

from __future__ import annotations

import collections
import colorsys
import contextlib
import functools
import io
import os
import sys
import tempfile
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch
from mtirl_tasks._mujoco_batch import MujocoVectorEnv, make_batch
from mtirl_tasks._rendering import EpisodeRenderer
from mtirl_tasks.settings import Maze4Config, MazeConfig

from mtirl.api import (
    Policy,
    Scene,
    Suite,
    SuiteSpec,
    TaskSpec,
    ValueMapSpec,
    goal_distances,
    register_task_envs,
)
from mtirl.vector import WorkerVectorEnv

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY") and sys.platform == "linux":
    os.environ["MUJOCO_GL"] = "egl"  # offscreen rendering without a display

# gymnasium-robotics 1.4.2 prints, on import, a notice about its Adroit environments' rewards
# (not used here) to stderr; it would follow every command that lists the suites.
with warnings.catch_warnings(), contextlib.redirect_stderr(io.StringIO()):
    warnings.simplefilter("ignore")
    from gymnasium_robotics.envs.maze.maps import MEDIUM_MAZE, U_MAZE
    from gymnasium_robotics.envs.maze.point_maze import PointMazeEnv

OBS_DIM = 4
SUCCESS_DISTANCE = 0.45
"""gymnasium-robotics' success test: the ball within this distance of the goal."""
KP, KD = 10.0, 1.0
"""The expert's PD gains on position and velocity."""


@dataclass(frozen=True)
class MazeLayout:
    """A suite's maze: gymnasium-robotics' map (1 = wall), the start cell and the goal cells."""

    maze_map: tuple[tuple[int, ...], ...]
    start: tuple[int, int]
    goals: tuple[tuple[int, int], ...]

    @property
    def walls(self) -> np.ndarray:
        """bool [rows, cols]: wall cells."""
        return np.array(self.maze_map) == 1

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.maze_map), len(self.maze_map[0])

    def centre(self, cells: np.ndarray) -> np.ndarray:
        """xy [..., 2] of the centres of cells (row, col) [..., 2] (gymnasium-robotics' layout)."""
        rows, cols = self.shape
        cells = np.asarray(cells, dtype=np.float64)
        return np.stack([cells[..., 1] + 0.5 - cols / 2, rows / 2 - (cells[..., 0] + 0.5)], -1)

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """int (row, col) [..., 2] of the cells that contain points xy [..., 2]."""
        rows, cols = self.shape
        xy = np.asarray(xy, dtype=np.float64)
        row = np.floor(rows / 2 - xy[..., 1]).astype(np.int64)
        col = np.floor(xy[..., 0] + cols / 2).astype(np.int64)
        return np.stack([np.clip(row, 0, rows - 1), np.clip(col, 0, cols - 1)], -1)


def _plain(maze_map: list[list[Any]]) -> tuple[tuple[int, ...], ...]:
    return tuple(tuple(1 if v == 1 else 0 for v in row) for row in maze_map)


def _checkerboard(maze_map: tuple[tuple[int, ...], ...], start: tuple[int, int]
                  ) -> tuple[tuple[tuple[int, int], ...], tuple[tuple[int, int], ...]]:
    """The free cells but the start, split like a checkerboard: (row + col) even (the start's
    colour) for training, odd held out, each in row-major order."""
    free = [(r, c) for r, row in enumerate(maze_map) for c, v in enumerate(row)
            if v == 0 and (r, c) != start]
    return (tuple(x for x in free if sum(x) % 2 == sum(start) % 2),
            tuple(x for x in free if sum(x) % 2 != sum(start) % 2))


GOAL_CELLS = _checkerboard(_plain(MEDIUM_MAZE), (3, 3))
"""maze-goals' training and held-out goal cells (12 and 13 of the Medium maze's 25 free cells
other than the start): every held-out cell's free neighbours are training cells or the start."""


def _goal_task(index: int, cell: tuple[int, int], held_out: bool) -> TaskSpec:
    """A maze-goals task: named ``t<row><col>`` (``h`` when held out), coloured by the goal's
    direction from the maze's centre (held-out ones paler), described by the goal's centre over
    half the maze's width, c = (x, y) / 4, within (-1, 1)."""
    xy = LAYOUTS["maze4"].centre(np.array(cell))
    r, g, b = colorsys.hsv_to_rgb((np.arctan2(xy[1], xy[0]) / (2 * np.pi)) % 1.0,
                                  0.45 if held_out else 0.85, 0.85 if held_out else 0.8)
    return TaskSpec(f"{'h' if held_out else 't'}{cell[0]}{cell[1]}", index,
                    (int(255 * r), int(255 * g), int(255 * b)),
                    (float(xy[0] / 4), float(xy[1] / 4)))


LAYOUTS = {
    "maze2": MazeLayout(_plain(U_MAZE), (2, 3), ((1, 1), (3, 1))),
    "maze4": MazeLayout(_plain(MEDIUM_MAZE), (3, 3), ((1, 1), (1, 6), (6, 1), (6, 6))),
}
LAYOUTS["maze-goals"] = MazeLayout(_plain(MEDIUM_MAZE), (3, 3), GOAL_CELLS[0] + GOAL_CELLS[1])
TASK_SPECS = {
    "maze2": (TaskSpec("top_left", 0, (230, 51, 51)), TaskSpec("bottom_left", 1, (51, 102, 230))),
    "maze4": (TaskSpec("top_left", 0, (230, 51, 51)), TaskSpec("top_right", 1, (51, 102, 230)),
              TaskSpec("bottom_left", 2, (44, 160, 44)), TaskSpec("bottom_right", 3, (230, 140, 20))),
    "maze-goals": tuple(_goal_task(i, cell, i >= len(GOAL_CELLS[0]))
                        for i, cell in enumerate(GOAL_CELLS[0] + GOAL_CELLS[1])),
}
"""Every task of each suite, training tasks first (maze-goals' held-out ones follow them)."""


def next_targets(layout: MazeLayout, goal: tuple[int, int]) -> np.ndarray:
    """float [rows, cols, 2]: where the expert steers from each free cell towards `goal`: the
    centre of the neighbouring cell one step nearer on a shortest path (breadth-first search
    over free cells, 4-connected), or the goal itself in the goal cell; NaN in walls and in
    cells that cannot reach the goal."""
    walls = layout.walls
    rows, cols = walls.shape
    dist = np.full((rows, cols), np.inf)
    dist[goal] = 0
    queue = collections.deque([goal])
    moves = ((1, 0), (-1, 0), (0, 1), (0, -1))
    while queue:
        r, c = queue.popleft()
        for dr, dc in moves:
            n = (r + dr, c + dc)
            if 0 <= n[0] < rows and 0 <= n[1] < cols and not walls[n] and dist[n] == np.inf:
                dist[n] = dist[r, c] + 1
                queue.append(n)
    out = np.full((rows, cols, 2), np.nan)
    for r in range(rows):
        for c in range(cols):
            if walls[r, c] or dist[r, c] == np.inf:
                continue
            if (r, c) == goal:
                out[r, c] = layout.centre(np.array(goal))
                continue
            best = min(((r + dr, c + dc) for dr, dc in moves
                        if 0 <= r + dr < rows and 0 <= c + dc < cols), key=lambda n: dist[n])
            out[r, c] = layout.centre(np.array(best))
    return out


@contextlib.contextmanager
def _private_tempdir() -> Iterator[None]:
    """Route gymnasium-robotics' maze XML into a temporary directory removed on exit."""
    with tempfile.TemporaryDirectory(prefix="mtirl-maze-") as private:
        previous = tempfile.tempdir
        tempfile.tempdir = private
        try:
            yield
        finally:
            tempfile.tempdir = previous


class MazeTaskEnv(gym.Env):
    """One task of a PointMaze suite as a gymnasium environment (``mtirl/Maze2TopLeft-v0`` ...).

    Observation float32 (x, y, vx, vy), action float32 [2] in [-1, 1], terminated on success,
    truncated after `horizon` steps; ``info`` holds ``success`` and ``position`` (the ball's xy).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, task: int = 0, suite: str = "maze2", horizon: int = 150,
                 start_noise: float = 0.25, reward_type: str = "sparse",
                 terminate_on_success: bool = True, render_mode: str | None = None,
                 size: int = 240) -> None:
        self.layout = LAYOUTS[suite]
        self.task = int(task)
        self.goal_cell = self.layout.goals[self.task]
        self.goal = self.layout.centre(np.array(self.goal_cell))
        self.horizon = int(horizon)
        self.terminate_on_success = bool(terminate_on_success)
        self.render_mode = render_mode
        kwargs = ({"render_mode": "rgb_array", "width": size, "height": size}
                  if render_mode == "rgb_array" else {})
        with _private_tempdir():
            self.env = PointMazeEnv(maze_map=[list(r) for r in self.layout.maze_map],
                                    continuing_task=False, reward_type=reward_type, **kwargs)
        self.env.position_noise_range = float(start_noise)
        model = self.env.point_env.model
        colour = np.asarray(TASK_SPECS[suite][self.task].color, dtype=np.float64) / 255
        model.site_rgba[self.env.target_site_id] = (*colour, 0.8)
        model.vis.quality.offsamples = 0  # no multisampling: software OpenGL is slow
        rows, cols = self.layout.shape
        self.env.point_env.mujoco_renderer.default_cam_config = {
            "distance": 1.2 * max(rows, cols) + 1.5, "elevation": -90.0, "azimuth": 90.0,
            "lookat": np.zeros(3)}
        self._options = {"goal_cell": np.array(self.goal_cell), "reset_cell": np.array(self.layout.start)}
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._t = 0
        self._reached = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        obs, _ = self.env.reset(seed=seed, options=self._options)
        # gymnasium-robotics moved the goal by its noise: back to the cell's centre
        self.env.goal = self.goal.copy()
        self.env.update_target_site_pos()
        self._t = 0
        xy = obs["observation"][:2].copy()
        self._reached = bool(np.linalg.norm(xy - self.goal) <= SUCCESS_DISTANCE)
        return obs["observation"].astype(np.float32), {"success": self._reached, "position": xy}

    def step(self, action):
        obs, reward, _, _, info = self.env.step(np.asarray(action, dtype=np.float64))
        self._t += 1
        success = bool(info["success"])
        self._reached |= success
        return (obs["observation"].astype(np.float32), float(reward),
                success and self.terminate_on_success, self._t >= self.horizon,
                {"success": self._reached, "position": obs["observation"][:2].copy()})

    def render(self) -> np.ndarray | None:
        return self.env.render() if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        self.env.close()


class MazeVectorEnv(MujocoVectorEnv):
    """All tasks' balls of one maze in one vector env: a
    :class:`~mtirl_tasks._mujoco_batch.MjBatch` of the maze's MuJoCo model, stepped on
    `threads` threads, observations, rewards and infos over all slots at once.

    Slot i behaves exactly as ``MazeTaskEnv(task_ids[i], ...)`` in a
    :class:`~mtirl.vector.WorkerVectorEnv` (tests/unit/test_pointmaze_batch.py compares them bit
    for bit): ``reset(seed=s)`` seeds slot i's generator with s + i and draws from it what
    gymnasium-robotics' reset draws (the goal's noise, discarded as the goal goes back to its
    cell's centre, then the start's); a step clips the action and the velocities (to +-5, as
    gymnasium-robotics' ``PointEnv`` does before it steps), sets the controls and calls
    ``mj_step``; a finished slot is not stepped until the next reset (it repeats its last
    observation and info, reward 0, both flags False).
    """

    def __init__(self, task_ids: np.ndarray, *, suite: str, horizon: int, start_noise: float,
                 reward_type: str, terminate_on_success: bool, threads: int = 0,
                 stepping: str = "threads") -> None:
        super().__init__(task_ids, OBS_DIM, 2)
        n = self.num_envs
        if reward_type not in ("sparse", "dense"):
            raise ValueError(f"reward_type must be sparse or dense, got {reward_type!r}")
        self.horizon, self.reward_type = int(horizon), reward_type
        self.terminate_on_success = bool(terminate_on_success)
        self.start_noise = float(start_noise)
        template = MazeTaskEnv(0, suite, horizon, start_noise, reward_type, terminate_on_success)
        point, maze = template.env.point_env, template.env.maze
        self.model, self.frame_skip = point.model, point.frame_skip
        self._scale = maze.maze_size_scaling
        self._start_xy = maze.cell_rowcol_to_xy(np.array(LAYOUTS[suite].start))
        self._init_qpos, self._init_qvel = point.init_qpos.copy(), point.init_qvel.copy()
        self.batch = make_batch(self.model, n, (), threads, stepping)
        self.model = self.batch.model  # the same model, each MjData's arena smaller
        template.close()
        layout = LAYOUTS[suite]
        self._goals = layout.centre(np.array(layout.goals))[self.task_ids]
        self._t = 0
        self._done = np.ones(n, dtype=bool)
        self._reached = np.zeros(n, dtype=bool)

    def _obs(self) -> np.ndarray:
        return np.concatenate([self.batch.qpos, self.batch.qvel], -1).astype(np.float32)

    def _info(self) -> dict[str, Any]:
        return {"success": self._reached.copy(), "position": self.batch.qpos[:, :2].copy()}

    def _distance(self) -> np.ndarray:
        """Each ball's distance to its goal, as gymnasium-robotics' reward computes it."""
        return np.linalg.norm(self.batch.qpos[:, :2] - self._goals, axis=-1)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        n = self.num_envs
        self._seed_slots(seed)
        r = self.start_noise
        qpos = np.repeat(self._init_qpos[None], n, 0)
        for i, rng in enumerate(self._rngs):
            # gymnasium-robotics' MazeEnv.reset: noise on the goal (x, y), then on the start
            rng.uniform(low=-r, high=r)
            rng.uniform(low=-r, high=r)
            xy = self._start_xy.copy()
            xy[0] += rng.uniform(low=-r, high=r) * self._scale
            xy[1] += rng.uniform(low=-r, high=r) * self._scale
            qpos[i, :2] = xy
        self.batch.reset(np.arange(n), qpos, np.repeat(self._init_qvel[None], n, 0))
        self._t = 0
        self._done[:] = False
        distance = self._distance()
        self._reached = distance <= SUCCESS_DISTANCE
        return self._obs(), self._info()

    def step(self, actions):
        n = self.num_envs
        running = ~self._done
        a = np.clip(np.asarray(actions, dtype=np.float64).reshape(n, 2), -1.0, 1.0)
        self.batch.step(a, self.frame_skip, active=running,
                        qvel=np.clip(self.batch.qvel, -5.0, 5.0))
        self._t += 1
        distance = self._distance()
        success = distance <= SUCCESS_DISTANCE
        if self.reward_type == "dense":
            reward = np.exp(-distance)
        else:
            reward = success.astype(np.float64)
        reward = np.where(running, reward, 0.0)
        term = running & success & self.terminate_on_success
        trunc = running & (self._t >= self.horizon)
        self._reached |= running & success
        self._done |= term | trunc
        return self._obs(), reward, term, trunc, self._info()

    def close(self, **kwargs: Any) -> None:
        self.batch.close()


class _Maze2Env(MazeTaskEnv):
    def __init__(self, task: int = 0, **kwargs: Any) -> None:
        super().__init__(task, "maze2", **kwargs)


class _Maze4Env(MazeTaskEnv):
    def __init__(self, task: int = 0, **kwargs: Any) -> None:
        super().__init__(task, "maze4", **kwargs)


GYMNASIUM_IDS = (register_task_envs("Maze2", TASK_SPECS["maze2"], _Maze2Env)
                 + register_task_envs("Maze4", TASK_SPECS["maze4"], _Maze4Env))


class MazeExpert:
    """Shortest path over cells and PD control towards the next cell's centre (deterministic)."""

    def __init__(self, suite: str, kp: float = KP, kd: float = KD,
                 descriptors: np.ndarray | None = None) -> None:
        self.layout = LAYOUTS[suite]
        self.targets = np.stack([next_targets(self.layout, g) for g in self.layout.goals])
        self.kp, self.kd = kp, kd
        self.descriptors = None if descriptors is None else np.asarray(descriptors, np.float64)
        """Each goal's descriptor, for a suite whose contexts are descriptors (the goal is the
        one nearest the context); None: contexts are one-hots."""

    def act(self, obs: torch.Tensor, context: torch.Tensor, *, deterministic: bool,
            generator: torch.Generator | None = None) -> torch.Tensor:
        o = obs.numpy().astype(np.float64)
        pos, vel = o[:, :2], o[:, 2:4]
        cell = self.layout.cell_of(pos)
        if self.descriptors is None:
            goal = context.argmax(-1).numpy()
        else:
            c = context.numpy().astype(np.float64)
            goal = ((c[:, None] - self.descriptors[None]) ** 2).sum(-1).argmin(-1)
        target = self.targets[goal, cell[:, 0], cell[:, 1]]
        action = np.clip(self.kp * (target - pos) - self.kd * vel, -1.0, 1.0)
        return torch.as_tensor(np.nan_to_num(action), dtype=torch.float32)


class PointMazeSuite(Suite):
    """A PointMaze suite (see the module docstring); subclasses name it."""

    Config: ClassVar[type] = MazeConfig
    name: ClassVar[str]
    can_render = True
    run_defaults: ClassVar[dict[str, Any]] = {"success_bar": 0.95}
    metric_units: ClassVar[dict[str, str]] = {"final_distance": "m", "min_distance": "m"}
    """38/40 per task counts as solved."""
    algo_defaults: ClassVar[dict[str, str]] = {"generator.init": "bc"}
    """A warm start, the generator cloned from the demonstrations (``generator.init=bc``): from
    a cold start S-GAIL on maze4 learned the far corner's route late and then lost the
    top-right one to it (0/40 from iteration 90 of 150); warm, every goal held 36/40 or more
    from its first evaluation after the start in 3 seeds of 3 (results/pointmaze/README.md).
    InfoGAIL declines it (no task labels to clone under)."""

    def __init__(self, config: MazeConfig | None = None) -> None:
        super().__init__(config or self.Config())
        self.layout = LAYOUTS[self.name]
        self.spec = SuiteSpec(
            name=self.name, tasks=TASK_SPECS[self.name],
            observation_space=gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32),
            action_space=gym.spaces.Box(-1.0, 1.0, (2,), np.float32), horizon=self.config.horizon)
        self._renderer = EpisodeRenderer(self.name)

    def _kwargs(self) -> dict[str, Any]:
        c = self.config
        return {"suite": self.name, "horizon": c.horizon, "start_noise": c.start_noise,
                "reward_type": c.reward_type, "terminate_on_success": c.terminate_on_success}

    def versions(self) -> dict[str, str]:
        from importlib.metadata import version

        import mujoco

        return {"mujoco": mujoco.__version__, "gymnasium-robotics": version("gymnasium-robotics")}

    def make_env(self, envs_per_task: int, seed: int) -> MazeVectorEnv | WorkerVectorEnv:
        return self._env(np.arange(self.spec.n_tasks), envs_per_task, seed)

    def _env(self, tasks: np.ndarray, envs_per_task: int, seed: int) -> MazeVectorEnv | WorkerVectorEnv:
        """`envs_per_task` slots of each task index in `tasks` (training or held-out ones)."""
        task_ids = np.repeat(tasks, envs_per_task)
        kwargs = self._kwargs()
        if self.config.workers == 0:
            env: MazeVectorEnv | WorkerVectorEnv = MazeVectorEnv(
                task_ids, **kwargs, threads=self.config.threads, stepping=self.config.stepping)
        else:
            factories = [functools.partial(MazeTaskEnv, int(t), **kwargs) for t in task_ids]
            env = WorkerVectorEnv(factories, task_ids,
                                  workers=min(self.config.workers, len(task_ids)),
                                  preload=[__name__])
        env.reset(seed=seed)
        return env

    def expert(self) -> Policy:
        return MazeExpert(self.name)

    def goals(self) -> np.ndarray:
        """float [n_tasks, 2]: each task's goal (its cell's centre)."""
        return self.layout.centre(np.array(self.layout.goals))

    def scene(self) -> Scene:
        rows, cols = self.layout.shape
        walls = np.argwhere(self.layout.walls)
        corners = self.layout.centre(walls) - 0.5
        obstacles = np.concatenate([corners, np.ones_like(corners)], -1).astype(np.float32)
        return Scene(bounds=(-cols / 2, -rows / 2, cols / 2, rows / 2), obstacles=obstacles,
                     targets=self.goals().astype(np.float32), target_radius=SUCCESS_DISTANCE,
                     line_radius=0.03)

    def value_map(self) -> ValueMapSpec:
        """The ball at rest at `value_map_resolution` x `value_map_resolution` points per cell;
        row 0 of the image is the top of the maze."""
        rows, cols = self.layout.shape
        k = self.config.value_map_resolution
        ys = rows / 2 - (np.arange(rows * k) + 0.5) / k
        xs = (np.arange(cols * k) + 0.5) / k - cols / 2
        yy, xx = np.meshgrid(ys, xs, indexing="ij")
        xy = np.stack([xx.ravel(), yy.ravel()], -1)
        obs = np.concatenate([xy, np.zeros_like(xy)], -1).astype(np.float32)
        cells = self.layout.cell_of(xy)
        mask = ~self.layout.walls[cells[:, 0], cells[:, 1]]
        return ValueMapSpec(obs=obs, mask=mask.reshape(rows * k, cols * k))

    def episode_metrics(self, positions: np.ndarray | None, length: np.ndarray,
                        task: np.ndarray) -> dict[str, np.ndarray]:
        """Final and minimum distance of the ball to the goal."""
        if positions is None:
            return {}
        return goal_distances(positions, self.goals()[task], length)

    def render(self, policy: Policy, context: torch.Tensor, task: int, seed: int) -> np.ndarray | None:
        """uint8 frames [F, H, W, 3] of one greedy episode, top-down (the start, every
        ``render_stride``-th step and the last), or None without OpenGL."""
        return self._renderer(
            lambda: MazeTaskEnv(task, **self._kwargs(), render_mode="rgb_array",
                                size=self.config.render_size),
            policy, context, seed, self.config.horizon, self.config.render_stride)


class Maze2(PointMazeSuite):
    """The U-maze: from the middle of its open side to the top-left or the bottom-left cell."""

    name = "maze2"


class Maze4(PointMazeSuite):
    """The Medium maze: from its central corridor to any of its four corners."""

    name = "maze4"
    Config = Maze4Config


class MazeGoals(PointMazeSuite):
    """The Medium maze with a goal in any free cell, described by its (x, y): a task family.

    From maze4's start (its central corridor) to a goal cell; c = the goal's centre (x, y) / 4.
    It trains on the 12 cells of the start's checkerboard colour and evaluates, as held-out
    tasks never demonstrated, the other 13 (:data:`GOAL_CELLS`), each next to training cells.
    The expert is maze4's, steering to the cell the context names."""

    name = "maze-goals"
    Config = Maze4Config

    def __init__(self, config: Maze4Config | None = None) -> None:
        super().__init__(config)
        n = len(GOAL_CELLS[0])
        every = TASK_SPECS[self.name]
        self.spec = replace(self.spec, tasks=every[:n], held_out=every[n:])

    def make_held_out_env(self, envs_per_task: int, seed: int) -> MazeVectorEnv | WorkerVectorEnv:
        return self._env(np.array([t.index for t in self.spec.held_out]), envs_per_task, seed)

    def expert(self) -> Policy:
        return MazeExpert(self.name, descriptors=np.array(
            [t.descriptor for t in self.spec.tasks + self.spec.held_out]))

    def scene(self) -> Scene:
        """maze4's, with the training goals only as targets."""
        scene = super().scene()
        return replace(scene, targets=scene.targets[:self.spec.n_tasks])

