"""reacher2: the S-GAIL paper's two-target arm reaching on Gymnasium's MuJoCo Reacher-v5.

A two-link arm on a table reaches a red target at (0.1, 0.1) (task ``red``, top-right) or a blue
one at (-0.1, -0.1) (``blue``, bottom-left). Each task's target is fixed and coloured to match;
it is not in the observation, so only the task variable c says which one to reach. The
observation is the paper's six numbers: cos q1, cos q2, sin q1, sin q2, q1dot, q2dot (q1 the
shoulder angle, q2 the elbow angle relative to link 1), the two velocities times
``velocity_scale`` (0.1 by default, so that all six are of order one; 1 gives raw rad/s).
Starts: q1 ~ U(-3.0, 1.3), q2 = 0, at rest. Episodes last the horizon (50 steps of 0.02 s);
Reacher never terminates early.

The simulation is Gymnasium's ``ReacherEnv`` (MuJoCo) unchanged but for its reset (fixed target,
the paper's start distribution) and observation; actions are clipped to [-1, 1] before they reach
it. The true reward is Reacher's own, ``-|tip - target| - |a|^2`` per step. Its step's Python
bookkeeping is rewritten for speed (tests compare it with Reacher-v5's own reward).

Success (``info["success"]``): the fingertip within ``success_radius`` (0.02) of the task's
target at the last step. The authors' code tested an L1 distance <= 0.018 (contact is at 0.019).

The expert knows the target: analytic two-link inverse kinematics gives the joint angles that put
the fingertip on it (of the two elbow solutions, the one nearer the current angles), and joint PD
control ``a = clip(kp (q* - q) - kd qdot, -1, 1)`` drives the arm there.
"""

from __future__ import annotations

import math
import os
import sys
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorWrapper
from mtirl_tasks._mujoco_batch import MujocoVectorEnv, make_batch
from mtirl_tasks._rendering import EpisodeRenderer
from mtirl_tasks.settings import THETA1_RANGE, VELOCITY_SCALE, Reacher2Config

from mtirl.api import Policy, Scene, Suite, SuiteSpec, TaskSpec, goal_distances, register_task_envs


def _import_reacher() -> type:
    """Gymnasium's ReacherEnv, importable whatever OpenGL this machine has.

    Without a display MuJoCo renders offscreen with EGL, so ``MUJOCO_GL`` defaults to ``egl``
    here. If the backend ``MUJOCO_GL`` names cannot load (``osmesa`` without libOSMesa makes
    ``import mujoco`` itself fail), MuJoCo is imported with rendering disabled and the suite
    skips its images with a warning.
    """
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY") and sys.platform == "linux":
        os.environ["MUJOCO_GL"] = "egl"
    try:
        from gymnasium.envs.mujoco.reacher_v5 import ReacherEnv
    except Exception as exc:
        if isinstance(exc, ModuleNotFoundError) and exc.name in ("mujoco", "imageio"):
            raise ImportError("reacher2 needs MuJoCo: pip install 'gymnasium[mujoco]'") from exc
        backend = os.environ.get("MUJOCO_GL")
        for name in [m for m in sys.modules
                     if m.split(".")[0] in ("mujoco", "OpenGL") or m.startswith("gymnasium.envs.mujoco")]:
            del sys.modules[name]
        os.environ["MUJOCO_GL"] = "disable"
        warnings.warn(f"reacher2: MUJOCO_GL={backend} cannot load ({type(exc).__name__}: {exc}); "
                      "MuJoCo runs with rendering disabled", RuntimeWarning, stacklevel=2)
        from gymnasium.envs.mujoco.reacher_v5 import ReacherEnv
    return ReacherEnv


ReacherEnv = _import_reacher()

RENDER_CAMERA = {"distance": 0.7, "elevation": -90.0, "azimuth": 90.0, "lookat": np.zeros(3)}
"""Top-down view of the arena, +x to the right and +y up (as the recordings' 2-D views)."""

TASKS = (TaskSpec("red", 0, (230, 51, 51)), TaskSpec("blue", 1, (51, 102, 230)))
TARGETS = np.array([(0.1, 0.1), (-0.1, -0.1)])
RGBA = ((0.9, 0.2, 0.2, 1.0), (0.2, 0.4, 0.9, 1.0))
LINK1, LINK2 = 0.1, 0.11
"""Shoulder-to-elbow and elbow-to-fingertip lengths in the Reacher model."""
OBS_DIM = 6


def observation(qpos: np.ndarray, qvel: np.ndarray, velocity_scale: float = 1.0) -> np.ndarray:
    """The paper's state: cos q1, cos q2, sin q1, sin q2, q1dot, q2dot (float32), the velocities
    multiplied by `velocity_scale`."""
    q = qpos[..., :2]
    return np.concatenate([np.cos(q), np.sin(q), velocity_scale * qvel[..., :2]],
                          -1).astype(np.float32)


def fingertip(q: np.ndarray) -> np.ndarray:
    """Forward kinematics: joint angles [..., 2] -> fingertip xy [..., 2]."""
    q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
    return np.stack([LINK1 * np.cos(q1) + LINK2 * np.cos(q12),
                     LINK1 * np.sin(q1) + LINK2 * np.sin(q12)], -1)


def wrap(angle: np.ndarray) -> np.ndarray:
    """Angles to [-pi, pi)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def inverse_kinematics(target: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Joint angles [N, 2] that put the fingertip on `target` [N, 2], elbow solution nearest `q`.

    cos q2 = (|p|^2 - l1^2 - l2^2) / (2 l1 l2);  q1 = atan2(py, px) - atan2(l2 sin q2, l1 + l2 cos q2).
    """
    x, y = target[:, 0], target[:, 1]
    c2 = np.clip((x**2 + y**2 - LINK1**2 - LINK2**2) / (2 * LINK1 * LINK2), -1.0, 1.0)
    best = None
    best_cost = None
    for sign in (1.0, -1.0):
        q2 = sign * np.arccos(c2)
        q1 = np.arctan2(y, x) - np.arctan2(LINK2 * np.sin(q2), LINK1 + LINK2 * np.cos(q2))
        # q1 is unlimited (take the nearest turn); q2 is limited to +-3 rad (no wrapping).
        q1 = q[:, 0] + wrap(q1 - q[:, 0])
        sol = np.stack([q1, q2], -1)
        cost = np.abs(sol - q).sum(-1)
        if best is None:
            best, best_cost = sol, cost
        else:
            nearer = cost < best_cost
            best = np.where(nearer[:, None], sol, best)
            best_cost = np.minimum(cost, best_cost)
    assert best is not None
    return best


class Reacher2Env(ReacherEnv):
    """One reacher2 task as a gymnasium environment (``mtirl/Reacher2Red-v0``, ``...Blue-v0``).

    Gymnasium's MuJoCo ``ReacherEnv`` with the task's target fixed (the target geom coloured to
    match), starts q1 ~ U(`theta1_range`), q2 = 0 at rest, the 6-number observation, and
    ``truncated`` after `horizon` steps. ``info`` holds ``position`` (fingertip xy) and
    ``success`` (within `success_radius` of the target at the last step).
    """

    def __init__(self, task: int = 0, horizon: int = 50, success_radius: float = 0.02,
                 theta1_range: tuple[float, float] = THETA1_RANGE,
                 velocity_scale: float = VELOCITY_SCALE, *, target: Any = None,
                 rgba: Any = None, **kwargs: Any) -> None:
        """`target` (xy) and `rgba` replace the task's own (reacher-ring's targets)."""
        self.velocity_scale = float(velocity_scale)
        super().__init__(**kwargs)
        self.task = int(task)
        self.target = (TARGETS[self.task] if target is None else np.asarray(target, float)).copy()
        self.horizon = int(horizon)
        self.success_radius = float(success_radius)
        self.theta1_range = tuple(theta1_range)
        target = self.model.geom("target").id
        self.model.geom_rgba[target] = RGBA[self.task] if rgba is None else rgba
        if kwargs.get("render_mode") is not None:
            # Drawn only (the target has no contacts): a translucent disc of the success radius
            # above the arm, so that it stays visible and the fingertip shows through it.
            import mujoco  # (imported by now, with whichever OpenGL _import_reacher settled on)

            self.model.geom_type[target] = mujoco.mjtGeom.mjGEOM_CYLINDER
            self.model.geom_size[target] = (success_radius, 0.001, 0.0)
            self.model.geom_pos[target, 2] = 0.03
            self.model.geom_rbound[target] = 2 * success_radius
            self.model.geom_rgba[target, 3] = 0.6
        self.info_in_step = True
        """False when a Reacher2VectorEnv builds the info of all its slots at once."""
        self._tip_body = self.model.body("fingertip").id
        self._target_body = self.model.body("target").id
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._t = 0

    def reset_model(self) -> np.ndarray:
        qpos = self.init_qpos.copy()
        qpos[0] = self.np_random.uniform(*self.theta1_range)
        qpos[1] = 0.0
        qpos[2:4] = self.target  # the target's slide joints equal its world xy
        self.set_state(qpos, np.zeros_like(self.init_qvel))
        self._t = 0
        return self._get_obs()

    def _get_obs(self) -> np.ndarray:
        qpos, qvel, k = self.data.qpos, self.data.qvel, self.velocity_scale
        q1, q2 = float(qpos[0]), float(qpos[1])
        return np.array([math.cos(q1), math.cos(q2), math.sin(q1), math.sin(q2),
                         k * qvel[0], k * qvel[1]], dtype=np.float32)

    def _tip(self) -> np.ndarray:
        return self.data.xpos[self._tip_body, :2].copy()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, _ = super().reset(seed=seed, options=options)
        return obs, self._info(self._tip(), False)

    def step(self, action):
        """ReacherEnv.step with its bookkeeping written for speed: the same simulation call
        (``do_simulation``) and the same reward ``-|tip - target| - |a|^2`` (its ``_get_rew``)."""
        a0 = min(max(float(action[0]), -1.0), 1.0)
        a1 = min(max(float(action[1]), -1.0), 1.0)
        self.do_simulation(np.array((a0, a1)), self.frame_skip)
        self._t += 1
        xpos = self.data.xpos
        tip, target = xpos[self._tip_body], xpos[self._target_body]
        dx, dy, dz = (float(tip[0] - target[0]), float(tip[1] - target[1]),
                      float(tip[2] - target[2]))
        # products, exactly rounded (libm's pow behind x ** 2 can be off by one bit)
        reward_dist = -math.sqrt(dx * dx + dy * dy + dz * dz)
        reward_ctrl = -(a0 * a0 + a1 * a1)
        reward = reward_dist * self._reward_dist_weight + reward_ctrl * self._reward_control_weight
        last = self._t >= self.horizon
        return self._get_obs(), reward, False, last, self._info(tip[:2].copy(), last)

    def _info(self, tip: np.ndarray, last: bool) -> dict[str, Any]:
        if not self.info_in_step:
            return {}
        if not last:
            return {"position": tip, "success": False}
        distance = math.hypot(float(tip[0] - self.target[0]), float(tip[1] - self.target[1]))
        return {"position": tip, "success": distance < self.success_radius}


GYMNASIUM_IDS = register_task_envs("Reacher2", TASKS, Reacher2Env)


class Reacher2VectorEnv(MujocoVectorEnv):
    """All tasks' Reacher arms in one vector env: a :class:`~mtirl_tasks._mujoco_batch.MjBatch`
    of Reacher-v5's MuJoCo model stepped on `threads` threads (or processes, `stepping`),
    observations, rewards and infos computed over all slots at once.

    Slot i behaves exactly as ``Reacher2Env(task_ids[i], ...)`` in gymnasium's
    ``SyncVectorEnv``: ``reset(seed=s)`` seeds slot i's generator with s + i, as SyncVectorEnv
    does, and draws its start from it the same way; a step clips the actions, sets the controls
    and calls ``mj_step`` with Reacher's frame skip; the reward is Reacher-v5's
    ``-|tip - target| - |a|^2`` from the same body positions. tests/unit/test_reacher2_batch.py
    checks the states, observations and rewards bit for bit against both.

    ``autoreset_mode`` is DISABLED (the runner resets every slot itself); every slot truncates
    together at the horizon. ``info`` carries ``success`` and ``position`` (fingertip xy) as
    arrays.
    """

    def __init__(self, task_ids: np.ndarray, *, horizon: int, success_radius: float,
                 theta1_range: tuple[float, float], velocity_scale: float,
                 threads: int = 0, stepping: str = "threads",
                 targets: np.ndarray | None = None) -> None:
        """`targets` [tasks, 2]: each task index's target (default reacher2's two)."""
        super().__init__(task_ids, OBS_DIM, 2)
        n = self.num_envs
        self.horizon, self.success_radius = int(horizon), float(success_radius)
        self.theta1_range, self.velocity_scale = tuple(theta1_range), float(velocity_scale)
        template = Reacher2Env(0, horizon, success_radius, theta1_range, velocity_scale)
        self.model, self.frame_skip = template.model, template.frame_skip
        self._init_qpos = template.init_qpos.copy()
        self._weights = (template._reward_dist_weight, template._reward_control_weight)
        tip, target = template._tip_body, template._target_body
        template.close()
        self.batch = make_batch(self.model, n, (tip, target), threads, stepping)
        self.model = self.batch.model  # the same model, each MjData's arena smaller
        self._targets = (TARGETS if targets is None else np.asarray(targets))[self.task_ids]
        self._t = 0

    def _obs(self) -> np.ndarray:
        q, qdot = self.batch.qpos[:, :2], self.batch.qvel[:, :2]
        return np.concatenate([np.cos(q), np.sin(q), self.velocity_scale * qdot],
                              -1).astype(np.float32)

    def _info(self) -> dict[str, Any]:
        tips = self._xpos[:, 0, :2].copy()
        last = self._t >= self.horizon
        distance = np.hypot(*(tips - self._targets).T)
        return {"position": tips, "success": last & (distance < self.success_radius)}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self._seed_slots(seed)
        qpos = np.repeat(self._init_qpos[None], self.num_envs, 0)
        qpos[:, 0] = [rng.uniform(*self.theta1_range) for rng in self._rngs]
        qpos[:, 1] = 0.0
        qpos[:, 2:4] = self._targets  # the target's slide joints equal its world xy
        self.batch.reset(np.arange(self.num_envs), qpos, np.zeros((self.num_envs, self.model.nv)))
        self._xpos = self.batch.body_xpos()
        self._t = 0
        return self._obs(), self._info()

    def step(self, actions):
        a = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.num_envs, 2), -1.0, 1.0)
        self.batch.step(a, self.frame_skip)
        self._t += 1
        self._xpos = xpos = self.batch.body_xpos()
        d = xpos[:, 0] - xpos[:, 1]
        # Reacher-v5's _get_rew, the terms in Reacher2Env.step's order
        reward_dist = -np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
        reward_ctrl = -(a[:, 0] * a[:, 0] + a[:, 1] * a[:, 1])
        reward = reward_dist * self._weights[0] + reward_ctrl * self._weights[1]
        truncated = np.full(self.num_envs, self._t >= self.horizon)
        return (self._obs(), reward, np.zeros(self.num_envs, dtype=bool), truncated,
                self._info())

    def close(self, **kwargs: Any) -> None:
        self.batch.close()


class Reacher2SyncVectorEnv(VectorWrapper):
    """The reference: every task's :class:`Reacher2Env` in gymnasium's ``SyncVectorEnv`` (what
    :class:`Reacher2VectorEnv` replaced; the tests and benchmarks compare the two).

    ``autoreset_mode`` is DISABLED; adds ``task_ids``; ``info`` carries ``success`` and
    ``position`` (fingertip xy) as arrays.
    """

    def __init__(self, task_ids: np.ndarray, *, horizon: int, success_radius: float,
                 theta1_range: tuple[float, float], velocity_scale: float) -> None:
        task_ids = np.asarray(task_ids, dtype=np.int64)
        fns = [lambda t=int(t): Reacher2Env(t, horizon, success_radius, theta1_range,
                                            velocity_scale)
               for t in task_ids]
        super().__init__(SyncVectorEnv(fns, autoreset_mode=AutoresetMode.DISABLED))
        self.task_ids = task_ids
        # The info of all slots is built here in one pass: gymnasium merging one dict per slot
        # per step cost more than the step's own Python bookkeeping.
        self._raw = [e.unwrapped for e in self.env.envs]
        for e in self._raw:
            e.info_in_step = False
        self._targets = TARGETS[task_ids]
        self._radius = success_radius

    def _info(self) -> dict[str, Any]:
        tips = np.array([e.data.xpos[e._tip_body, :2] for e in self._raw])
        last = np.array([e._t >= e.horizon for e in self._raw])
        distance = np.hypot(*(tips - self._targets).T)
        return {"position": tips, "success": last & (distance < self._radius)}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, _ = self.env.reset(seed=seed, options=options)
        return obs, self._info()

    def step(self, actions):
        obs, reward, terminated, truncated, _ = self.env.step(actions)
        return obs, reward, terminated, truncated, self._info()


class IKExpert:
    """Inverse kinematics to the task's target, then joint PD control (deterministic)."""

    def __init__(self, kp: float = 1.0, kd: float = 0.1,
                 velocity_scale: float = VELOCITY_SCALE) -> None:
        self.kp, self.kd, self.velocity_scale = kp, kd, velocity_scale

    def target(self, context: torch.Tensor) -> np.ndarray:
        """The target [N, 2] each context names (reacher2: the one-hot's task)."""
        return TARGETS[context.argmax(-1).numpy()]

    def act(self, obs: torch.Tensor, context: torch.Tensor, *, deterministic: bool,
            generator: torch.Generator | None = None) -> torch.Tensor:
        o = obs.numpy().astype(np.float64)
        q = np.arctan2(o[:, 2:4], o[:, 0:2])
        qdot = o[:, 4:6] / self.velocity_scale
        goal = inverse_kinematics(self.target(context), q)
        err = goal - q
        err[:, 0] = wrap(err[:, 0])
        action = np.clip(self.kp * err - self.kd * qdot, -1.0, 1.0)
        return torch.as_tensor(action, dtype=torch.float32)


class Reacher2(Suite):
    """The S-GAIL paper's two-target arm reaching on Gymnasium's MuJoCo Reacher-v5."""

    Config = Reacher2Config
    run_defaults = {"success_bar": 0.95}
    metric_units = {"final_distance": "m", "min_distance": "m"}
    can_render = True
    """38/40 successes per task count as solved."""

    def __init__(self, config: Reacher2Config | None = None) -> None:
        super().__init__(config or Reacher2Config())
        self.spec = SuiteSpec(
            name="reacher2", tasks=TASKS,
            observation_space=gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32),
            action_space=gym.spaces.Box(-1.0, 1.0, (2,), np.float32), horizon=self.config.horizon)
        self._renderer = EpisodeRenderer("reacher2")

    def _kwargs(self) -> dict[str, Any]:
        c = self.config
        return {"horizon": c.horizon, "success_radius": c.success_radius,
                "theta1_range": (c.theta1_low, c.theta1_high), "velocity_scale": c.velocity_scale}

    def versions(self) -> dict[str, str]:
        import mujoco

        return {"mujoco": mujoco.__version__}

    def make_env(self, envs_per_task: int, seed: int) -> Reacher2VectorEnv:
        env = Reacher2VectorEnv(np.repeat(np.arange(len(TASKS)), envs_per_task), **self._kwargs(),
                                threads=self.config.threads, stepping=self.config.stepping)
        env.reset(seed=seed)
        return env

    def expert(self) -> Policy:
        return IKExpert(velocity_scale=self.config.velocity_scale)

    def scene(self) -> Scene:
        return Scene(bounds=(-0.25, -0.25, 0.25, 0.25), obstacles=np.zeros((0, 4), np.float32),
                     targets=TARGETS.astype(np.float32), target_radius=self.config.success_radius,
                     line_radius=0.002)

    def episode_metrics(self, positions: np.ndarray | None, length: np.ndarray,
                        task: np.ndarray) -> dict[str, np.ndarray]:
        """Final and minimum fingertip-target distance of each episode."""
        return goal_distances(positions, TARGETS[task], length)

    def render(self, policy: Policy, context: torch.Tensor, task: int, seed: int) -> np.ndarray | None:
        """uint8 frames [T+1, H, W, 3] of one greedy episode, or None when no OpenGL is available."""
        size = self.config.render_size
        return self._renderer(
            lambda: Reacher2Env(task, **self._kwargs(), render_mode="rgb_array", width=size,
                                height=size, default_camera_config=RENDER_CAMERA),
            policy, context, seed, self.config.horizon)

