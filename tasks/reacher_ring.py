"""reacher-ring: reacher2's arm with its target anywhere on a circle, a family of tasks.

The arm, its observation, reward, horizon and success test are reacher2's
(:mod:`mtirl_tasks.reacher2`); only the target moves, and the shoulder starts anywhere on the
circle, theta1 ~ U(-pi, pi) (reacher2's [-3.0, 1.3] rad never starts in 74.5-188 degrees, which
left the targets there farther from every start than the others). Task ``theta`` puts it at
``radius (cos theta, sin theta)`` (radius 0.15 m by default; the fingertip reaches 0.01-0.21 m),
and the task is described to the algorithms by its descriptor c = (cos theta, sin theta) instead
of a one-hot, so that a task never demonstrated has a meaningful c.

- Training tasks: ``suite.train_tasks`` = K angles, evenly spaced over ``suite.arc`` degrees
  centred on 0: with the whole circle (360, the default) at 360 k / K; with a shorter arc from
  -arc/2 to +arc/2, both ends included; or the angles ``suite.angles`` names. Named
  ``t<degrees>`` (``t045``); each has expert demonstrations.
- Held-out tasks: ``suite.held_out`` = 16 angles at (i + 1/2) 360/16 degrees, named
  ``h<degrees>`` (``h011``), never demonstrated nor trained on, evaluated like the training
  tasks (:class:`mtirl.evaluation.HeldOutEvaluation`). With the whole circle and K in 2, 4, 8,
  16 each lies between two training angles (interpolation); with a shorter arc those outside it
  test extrapolation.

The expert is reacher2's: inverse kinematics to the target the context names, here
``radius * c``, then joint PD control.
"""

from __future__ import annotations

import colorsys

import gymnasium as gym
import numpy as np
import torch
from mtirl_tasks._rendering import EpisodeRenderer
from mtirl_tasks.reacher2 import (
    OBS_DIM,
    RENDER_CAMERA,
    IKExpert,
    Reacher2,
    Reacher2Env,
    Reacher2VectorEnv,
)
from mtirl_tasks.settings import ReacherRingConfig

from mtirl.api import Policy, Scene, Suite, SuiteSpec, TaskSpec, goal_distances
from mtirl.errors import ConfigError


def train_angles(k: int, arc: float) -> np.ndarray:
    """The K training angles (degrees): 360 i / K on the whole circle, else evenly from -arc/2
    to +arc/2, both ends included (0 alone when K = 1)."""
    if arc >= 360.0:
        return 360.0 * np.arange(k) / k
    if k == 1:
        return np.zeros(1)
    return np.linspace(-arc / 2, arc / 2, k)


def held_out_angles(n: int) -> np.ndarray:
    """The n held-out angles (degrees): (i + 1/2) 360 / n."""
    return (np.arange(n) + 0.5) * 360.0 / n


def _colour(degrees: float, held_out: bool) -> tuple[int, int, int]:
    """The angle as a hue (held-out tasks paler)."""
    r, g, b = colorsys.hsv_to_rgb((degrees % 360.0) / 360.0, 0.45 if held_out else 0.85,
                                  0.85 if held_out else 0.8)
    return int(255 * r), int(255 * g), int(255 * b)


def _tasks(train: np.ndarray, held: np.ndarray) -> tuple[tuple[TaskSpec, ...], tuple[TaskSpec, ...]]:
    def spec(i: int, deg: float, prefix: str) -> TaskSpec:
        rad = np.deg2rad(deg)
        return TaskSpec(f"{prefix}{round(deg % 360.0):03d}", i, _colour(deg, prefix == "h"),
                        (float(np.cos(rad)), float(np.sin(rad))))

    tasks = tuple(spec(i, d, "t") for i, d in enumerate(train))
    held_out = tuple(spec(len(train) + i, d, "h") for i, d in enumerate(held))
    names = [t.name for t in tasks + held_out]
    if len(set(names)) != len(names):
        raise ConfigError(f"reacher-ring: target angles closer than a degree give one name twice "
                          f"({len(train)} training, {len(held)} held-out angles)")
    clash = [t.name for t in tasks if np.isclose(np.abs(((train[t.index] - held + 180) % 360) - 180),
                                                 0.0, atol=1e-9).any()]
    if clash:
        raise ConfigError(f"reacher-ring: training angle {clash[0]} is also a held-out angle; "
                          "choose other training angles, or suite.held_out=0")
    return tasks, held_out


class RingExpert(IKExpert):
    """reacher2's expert, aiming at the point the descriptor names: radius * (cos, sin)."""

    def __init__(self, radius: float, velocity_scale: float) -> None:
        super().__init__(velocity_scale=velocity_scale)
        self.radius = float(radius)

    def target(self, context: torch.Tensor) -> np.ndarray:
        return self.radius * context.numpy().astype(np.float64)[:, :2]


class ReacherRing(Reacher2):
    """reacher2's arm reaching a target anywhere on a circle, described by (cos, sin).

    See the module docstring; its settings, bar, units, ``_kwargs`` and ``versions`` are
    reacher2's."""

    Config = ReacherRingConfig

    def __init__(self, config: ReacherRingConfig | None = None) -> None:
        Suite.__init__(self, config or ReacherRingConfig())
        c = self.config
        train = np.asarray(c.angles, dtype=np.float64) if c.angles else train_angles(c.train_tasks, c.arc)
        self.tasks, self.held = _tasks(train, held_out_angles(c.held_out))
        all_tasks = self.tasks + self.held
        self.targets = c.radius * np.array([t.descriptor for t in all_tasks], dtype=np.float64)
        self.spec = SuiteSpec(
            name="reacher-ring", tasks=self.tasks, held_out=self.held,
            observation_space=gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32),
            action_space=gym.spaces.Box(-1.0, 1.0, (2,), np.float32), horizon=c.horizon)
        self._renderer = EpisodeRenderer("reacher-ring")

    def _env(self, tasks: tuple[TaskSpec, ...], envs_per_task: int, seed: int) -> Reacher2VectorEnv:
        ids = np.repeat([t.index for t in tasks], envs_per_task)
        env = Reacher2VectorEnv(ids, **self._kwargs(), threads=self.config.threads,
                                stepping=self.config.stepping, targets=self.targets)
        env.reset(seed=seed)
        return env

    def make_env(self, envs_per_task: int, seed: int) -> Reacher2VectorEnv:
        return self._env(self.tasks, envs_per_task, seed)

    def make_held_out_env(self, envs_per_task: int, seed: int) -> Reacher2VectorEnv | None:
        return self._env(self.held, envs_per_task, seed) if self.held else None

    def expert(self) -> Policy:
        return RingExpert(self.config.radius, self.config.velocity_scale)

    def scene(self) -> Scene:
        return Scene(bounds=(-0.25, -0.25, 0.25, 0.25), obstacles=np.zeros((0, 4), np.float32),
                     targets=self.targets[: len(self.tasks)].astype(np.float32),
                     target_radius=self.config.success_radius, line_radius=0.002)

    def episode_metrics(self, positions: np.ndarray | None, length: np.ndarray,
                        task: np.ndarray) -> dict[str, np.ndarray]:
        """Final and minimum fingertip-target distance of each episode."""
        return goal_distances(positions, self.targets[task], length)

    def render(self, policy: Policy, context: torch.Tensor, task: int, seed: int) -> np.ndarray | None:
        """uint8 frames [T+1, H, W, 3] of one greedy episode, or None when no OpenGL is available."""
        size = self.config.render_size
        spec = (self.tasks + self.held)[task]
        rgba = (*(v / 255 for v in spec.color), 1.0)
        return self._renderer(
            lambda: Reacher2Env(0, **self._kwargs(), target=self.targets[task], rgba=rgba,
                                render_mode="rgb_array", width=size, height=size,
                                default_camera_config=RENDER_CAMERA),
            policy, context, seed, self.config.horizon)
