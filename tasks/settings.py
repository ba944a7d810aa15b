"""The config dataclasses of the built-in suites (and the few constants their defaults use).

Each suite's file holds its environment, expert and scene, and names its config here (``Config =
Grid2Config``); this module imports neither torch, numpy nor a simulator, so ``mtirl describe``
shows a suite's settings without loading its physics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from mtirl.config import param

Layout = Literal["plus", "shifted"]
"""grid2's puddle layouts (``mtirl_tasks.grid2.LAYOUTS``)."""
Encoding = Literal["xy", "onehot"]
"""grid2's observation encodings."""


@dataclass(frozen=True)
class Grid2Config:
    """Settings of the grid2 suite."""

    horizon: int = param(25, "episode length limit", ge=1)
    encoding: Encoding = param(
        "onehot", "observation: onehot = one-hot of the 121 cells (default), xy = (x, y) / 10 as "
        "the authors' code fed its networks")
    layout: Layout = param(
        "plus", "puddles: plus = the paper's '+' of walls (default), shifted = every wall moved "
        "(the changed dynamics learned rewards are tested on)")


VELOCITY_SCALE = 0.1
"""reacher2: joint velocities (up to about 15 rad/s along expert paths) enter the observation times
this, so that all six numbers are of order one for the networks."""
THETA1_RANGE = (-3.0, 1.3)
"""reacher2: the range of the initial shoulder angle (rad)."""


@dataclass(frozen=True)
class Reacher2Config:
    """Settings of the reacher2 suite."""

    horizon: int = param(50, "episode length (steps of 0.02 s)", ge=1)
    success_radius: float = param(0.02, "fingertip-target distance at the last step that counts "
                                  "as success", gt=0.0)
    theta1_low: float = param(THETA1_RANGE[0], "lower end of the initial shoulder angle (rad)")
    theta1_high: float = param(THETA1_RANGE[1], "upper end of the initial shoulder angle (rad)")
    velocity_scale: float = param(VELOCITY_SCALE, "factor on the joint velocities in the "
                                  "observation (1 = raw rad/s)", gt=0.0)
    render_size: int = param(240, "side of rendered evaluation frames (pixels)", ge=16)
    threads: int = param(0, "threads (or processes) stepping the MuJoCo slots (0 = the cores the "
                         "run may use, at most 2); the episodes do not depend on it", ge=0)
    stepping: Literal["threads", "processes"] = param(
        "processes", "how the slots are split: threads of this process, or this process and forked "
        "worker processes (Linux; no wait for Python's lock; threads, with a warning, if the fork is "
        "refused); the episodes do not depend on it",
        choices=("threads", "processes"))


@dataclass(frozen=True)
class ReacherRingConfig(Reacher2Config):
    """Settings of the reacher-ring suite (reacher2's arm, targets on a circle)."""

    # the shoulder starts anywhere on the circle (reacher2 keeps the paper's [-3.0, 1.3] rad), so
    # that no target angle is farther from every start than another
    theta1_low: float = param(-math.pi, "lower end of the initial shoulder angle (rad)")
    theta1_high: float = param(math.pi, "upper end of the initial shoulder angle (rad)")
    train_tasks: int = param(8, "training target angles (each a task with demonstrations), evenly "
                             "spaced over the arc", ge=1, le=360)
    arc: float = param(360.0, "degrees of the circle the training angles span, centred on 0 "
                       "(360: the whole circle, every held-out angle between two training ones; "
                       "less: the held-out angles outside the arc test extrapolation)",
                       gt=0.0, le=360.0)
    angles: tuple[float, ...] = param((), "the training angles themselves, in degrees "
                                      "(comma-separated; replace train_tasks and arc when given), "
                                      "e.g. 11.25 to retrain a reward on one held-out angle")
    held_out: int = param(16, "held-out target angles, evaluated only, at (i + 1/2) 360/n "
                          "degrees", ge=0, le=360)
    radius: float = param(0.15, "radius of the target circle (m; the fingertip reaches 0.01 to "
                          "0.21 from the shoulder)", gt=0.02, lt=0.2)


@dataclass(frozen=True)
class MazeConfig:
    """Settings of a PointMaze suite."""

    horizon: int = param(150, "episode length (steps of 0.01 s)", ge=1)
    start_noise: float = param(0.25, "uniform noise on the start position, +- this (cells)", ge=0.0,
                               le=0.4)
    reward_type: Literal["sparse", "dense"] = param(
        "sparse", "the true reward: sparse (1 within 0.45 of the goal) or dense (exp(-distance), "
        "ignoring the walls)", choices=("sparse", "dense"))
    terminate_on_success: bool = param(True, "end the episode on success (absorbing state after "
                                       "it); false: run to the horizon")
    workers: int = param(0, "processes stepping one gymnasium-robotics environment per slot (0 = "
                         "none: the batched MuJoCo env of this process, the same episodes)", ge=0)
    threads: int = param(0, "threads (or processes) stepping the batched env's slots (0 = the "
                         "cores the run may use, at most 2); the episodes do not depend on it",
                         ge=0)
    stepping: Literal["threads", "processes"] = param(
        "processes", "how the batched env's slots are split: threads of this process, or this "
        "process and forked worker processes (Linux; threads, with a warning, if the fork is "
        "refused); the episodes do not depend on it",
        choices=("threads", "processes"))
    value_map_resolution: int = param(4, "V(s, c) lattice points per cell side", ge=1)
    render_size: int = param(240, "side of rendered evaluation frames (pixels)", ge=16)
    render_stride: int = param(2, "render every k-th step of an episode (the last step is always "
                               "drawn)", ge=1)


@dataclass(frozen=True)
class Maze4Config(MazeConfig):
    """Settings of maze4 (a longer horizon: the far corner takes the expert ~120 steps)."""

    horizon: int = param(300, "episode length (steps of 0.01 s)", ge=1)


@dataclass(frozen=True)
class SawyerConfig:
    """Settings of a Meta-World suite."""

    horizon: int = param(150, "episode length (Meta-World steps of 12.5 ms)", ge=1)
    hand_jitter_x: float = param(0.05, "start hand x moves by up to +- this (m)", ge=0.0)
    hand_jitter_yz: float = param(0.025, "start hand y and z move by up to +- this (m)", ge=0.0)
    object_jitter: float = param(0.03, "start object xy moves by up to +- this (m) where the "
                                 "object does not define the goal", ge=0.0)
    terminate_on_success: bool = param(True, "end the episode at the first success (absorbing "
                                       "state after it); false: run to the horizon")
    position_scale: float = param(
        10.0, "observed positions (hand, objects) multiplied by this: 10 (default) gives "
        "decimetres, so the few millimetres that separate a success at the 5 cm radius from a "
        "miss are a visible difference to the networks; 1 = Meta-World's metres", gt=0.0)
    stepping: Literal["auto", "batched", "metaworld"] = param(
        "auto", "batched: every slot's physics on threads and the observations, rewards and "
        "successes in array operations (tasks/_sawyer_batch.py; the same episodes); metaworld: "
        "Meta-World's own environments, in `workers` processes (the reference); auto: batched "
        "where every task of the suite has a kernel there (all ten MT10 environments do), else "
        "metaworld", choices=("auto", "batched", "metaworld"))
    threads: int = param(0, "threads stepping the batched slots (0 = the cores the run may use, "
                         "at most 2); the episodes do not depend on it", ge=0)
    workers: int = param(2, "processes stepping Meta-World's environments with stepping=metaworld "
                         "(0 = this process; vector envs of fewer than 8 slots always run here)",
                         ge=0)
    camera: str = param("corner", "Meta-World camera for rendered episodes (corner, corner2, "
                        "corner3, topview, behindGripper, gripperPOV)")
    render_size: int = param(240, "side of rendered evaluation frames (pixels)", ge=16)
    render_stride: int = param(2, "render every k-th step of an episode (a frame costs ~30 ms "
                               "in software OpenGL; the last step is always drawn)", ge=1)

