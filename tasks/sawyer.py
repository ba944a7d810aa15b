"""Meta-World suites: multitask goals for the Sawyer arm, with Meta-World's own scripted experts.

Three suites, each a family of tasks on Meta-World's (v3) MuJoCo Sawyer environments with every
task's configuration fixed, so that only the task variable c says which goal to pursue:

- ``mw-reach2``: reach-v3, the hand to (-0.3, 0.75, 0.2) (task ``left``) or (0.3, 0.75, 0.2)
  (``right``).
- ``mw-push2``: push-v3, the puck from (0, 0.6, 0.02) to (-0.2, 0.8, 0.02) (``left``) or
  (0.2, 0.8, 0.02) (``right``).
- ``mw-mt10``: the ten MT10 environments as ten tasks (c = which environment), each with its
  default configuration: the centre of the environment's own random range of object and goal
  positions (Meta-World draws them uniformly from that range; here they are fixed).

Observation: Meta-World's 39 numbers without the goal ``[36:39]`` (the task variable alone names
it, as in reacher2), cast to float32: hand xyz, gripper opening, the objects' positions and
quaternions, and the same 18 numbers of the previous step; the positions multiplied by
``position_scale`` (10: decimetres, the default). Action: Meta-World's 4 numbers in [-1, 1]
(hand displacement xyz, gripper).

Defaults for the algorithms (``algo_defaults``): log pi in the absorbing state is minus the
policy's entropy (``generator.absorbing_log_pi=entropy``), and the generator starts warm, cloned
from the demonstrations (``generator.init=bc``), see :class:`SawyerSuite`. The decimetres and
the absorbing log pi come from S-GAIL on mw-reach2 (results/metaworld/README.md): with metres
and log pi = 0 its policies came to the edge of the success ball and stopped or drifted past it;
with both it held the bar. The warm start comes from mw-push2 and MT10, which a cold start does
not solve.

Starts. With the configuration frozen, Meta-World's resets are deterministic (``reset(seed=)`` is
ignored), so the variety comes from this suite's own seeded random stream: the hand's start moves
by up to +-``hand_jitter_x`` in x and +-``hand_jitter_yz`` in y and z, and where the object is
not itself what defines the goal (reach, push, pick-place, peg-insert-side) the object's xy by up
to +-``object_jitter``.

Success is Meta-World's own ``info["success"]`` reached at any step (the push expert reaches the
goal in every episode, but the puck sometimes slides off afterwards); the episode terminates on
success (absorbing state after it) or is truncated at the horizon. The true reward is
Meta-World's (its v2 reward, 0..10 per step).

The experts are Meta-World's scripted policies (``SawyerReachV3Policy`` and so on), given the
task's true goal in the observation slot this suite removes.

Rollout views are top-down: ``info["position"]`` is the point that must reach the goal (the
tool centre for reach, the object otherwise; xyz, of which xy is drawn) over every task's goal;
episode metrics are that point's final and minimum distance to the goal (3-D, the distance
Meta-World's success tests).
"""

from __future__ import annotations

import copy
import functools
import os
import pickle
import sys
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch
from mtirl_tasks._rendering import EpisodeRenderer
from mtirl_tasks._sawyer_batch import KERNELS, SawyerBatchVectorEnv, batched
from mtirl_tasks.settings import SawyerConfig

from mtirl.api import Policy, Scene, Suite, SuiteSpec, TaskSpec, goal_distances, register_task_envs
from mtirl.errors import MtirlError
from mtirl.vector import WorkerVectorEnv

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY") and sys.platform == "linux":
    os.environ["MUJOCO_GL"] = "egl"  # offscreen rendering without a display

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    import metaworld  # noqa: F401  (registers Meta-World's own gymnasium ids)
    import metaworld.policies as mw_policies
    import mujoco
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS
    from metaworld.types import Task

OBS_DIM = 36
"""Meta-World's 39 observation numbers less the goal's three."""
POSITION_DIMS = (0, 1, 2, 4, 5, 6, 11, 12, 13, 18, 19, 20, 22, 23, 24, 29, 30, 31)
"""The observation's positions (m): hand, first and second object, in this and the last frame."""


def observation_scale(position_scale: float) -> np.ndarray:
    """float64 [36]: the factor of each observation number (`position_scale` on positions)."""
    scale = np.ones(OBS_DIM)
    scale[list(POSITION_DIMS)] = position_scale
    return scale
MIN_OBJECT_GOAL_XY = 0.15
"""reach-v3, push-v3 and pick-place-v3 redraw their configuration until the object is at least
this far (xy) from the goal; with the configuration frozen their ``reset()`` would loop forever."""
_REDRAWING = ("reach-v3", "push-v3", "pick-place-v3")


@dataclass(frozen=True)
class SawyerTask:
    """One task: a Meta-World environment with its configuration vector fixed.

    Attributes:
        env_name: Meta-World's name (``reach-v3``).
        rand_vec: the environment's configuration vector (object and goal positions, in
            Meta-World's per-environment layout).
        object_jitter: which entries of `rand_vec` the start jitter moves (1 = by up to
            +-``object_jitter``, 0 = fixed).
        point: what must reach the goal, drawn and measured: ``tcp`` (the hand's tool centre) or
            ``object`` (the first object's position).
        policy: the class name of Meta-World's scripted expert for it.
    """

    env_name: str
    rand_vec: tuple[float, ...]
    object_jitter: tuple[float, ...]
    point: str
    policy: str


_OBJ_XY = (1.0, 1.0, 0.0, 0.0, 0.0, 0.0)
_FIXED3 = (0.0, 0.0, 0.0)


def _centre(env_name: str) -> tuple[float, ...]:
    space = ALL_V3_ENVIRONMENTS[env_name]()._random_reset_space
    return tuple(float(v) for v in (space.low + space.high) / 2)


REACH2 = (SawyerTask("reach-v3", (0.0, 0.6, 0.02, -0.3, 0.75, 0.2), _OBJ_XY, "tcp", "SawyerReachV3Policy"),
          SawyerTask("reach-v3", (0.0, 0.6, 0.02, 0.3, 0.75, 0.2), _OBJ_XY, "tcp", "SawyerReachV3Policy"))
PUSH2 = (SawyerTask("push-v3", (0.0, 0.6, 0.02, -0.2, 0.8, 0.02), _OBJ_XY, "object", "SawyerPushV3Policy"),
         SawyerTask("push-v3", (0.0, 0.6, 0.02, 0.2, 0.8, 0.02), _OBJ_XY, "object", "SawyerPushV3Policy"))
MT10_ENVS = (
    ("reach-v3", _OBJ_XY, "tcp", "SawyerReachV3Policy"),
    ("push-v3", _OBJ_XY, "object", "SawyerPushV3Policy"),
    ("pick-place-v3", _OBJ_XY, "object", "SawyerPickPlaceV3Policy"),
    ("door-open-v3", _FIXED3, "object", "SawyerDoorOpenV3Policy"),
    ("drawer-open-v3", _FIXED3, "object", "SawyerDrawerOpenV3Policy"),
    ("drawer-close-v3", _FIXED3, "object", "SawyerDrawerCloseV3Policy"),
    ("button-press-topdown-v3", _FIXED3, "object", "SawyerButtonPressTopdownV3Policy"),
    ("peg-insert-side-v3", _OBJ_XY, "object", "SawyerPegInsertionSideV3Policy"),
    ("window-open-v3", _FIXED3, "object", "SawyerWindowOpenV3Policy"),
    ("window-close-v3", _FIXED3, "object", "SawyerWindowCloseV3Policy"),
)
_PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (0, 95, 95), (148, 103, 189),
            (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))


@functools.cache
def mt10_tasks() -> tuple[SawyerTask, ...]:
    return tuple(SawyerTask(name, _centre(name), jitter, point, policy)
                 for name, jitter, point, policy in MT10_ENVS)


SUITE_TASKS = {
    "mw-reach2": lambda: REACH2,
    "mw-push2": lambda: PUSH2,
    "mw-mt10": mt10_tasks,
}
TASK_SPECS = {
    # not red: the Sawyer arm is red in the rendered frames
    "mw-reach2": (TaskSpec("left", 0, (0, 158, 115)), TaskSpec("right", 1, (51, 102, 230))),
    "mw-push2": (TaskSpec("left", 0, (0, 158, 115)), TaskSpec("right", 1, (51, 102, 230))),
    "mw-mt10": tuple(TaskSpec(name.removesuffix("-v3").replace("-", "_"), i, _PALETTE[i])
                     for i, (name, *_) in enumerate(MT10_ENVS)),
}

GOAL_MARKED = {"mw-reach2": 0.05, "mw-push2": 0.05}
"""Suites whose rendered goal is drawn as a translucent ball of the success radius (metres)."""


_COMPILED: dict[str, mujoco.MjModel] = {}
"""Each Meta-World scene's compiled model, by XML path: compiling takes 160 ms, a copy 14 ms."""


_SHARING: tuple[dict[Any, mujoco.MjModel], int] | None = None
"""While a :class:`SawyerTaskEnv` with a `model_pool` is being built: the pool and its task."""


def _initialize_simulation(self: Any) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """Gymnasium's ``MujocoEnv._initialize_simulation`` with the compiled model copied from a
    per-process cache instead of compiled again from the XML (the same model, bit for bit); an
    environment built with a model pool takes its task's model from the pool (one copy per task,
    its own ``MjData``)."""
    if _SHARING is not None:
        pool, task = _SHARING
        shared = pool.get((self.fullpath, task))
        if shared is not None:
            return shared, mujoco.MjData(shared)
    base = _COMPILED.get(self.fullpath)
    if base is None:
        base = _COMPILED[self.fullpath] = mujoco.MjModel.from_xml_path(self.fullpath)
    model = copy.deepcopy(base)
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
    if _SHARING is not None:
        _SHARING[0][(self.fullpath, _SHARING[1])] = model
    return model, mujoco.MjData(model)


@functools.cache
def _environment_class(env_name: str) -> type:
    """Meta-World's class for `env_name`, building its model from the cache."""
    cls = ALL_V3_ENVIRONMENTS[env_name]
    return type(cls.__name__, (cls,), {"_initialize_simulation": _initialize_simulation,
                                       "__module__": __name__})


def check_configuration(task: SawyerTask, object_jitter: float) -> None:
    """Refuse, in one line, a configuration whose reset would never return."""
    if task.env_name not in _REDRAWING:
        return
    vec = np.asarray(task.rand_vec)
    reach = object_jitter * float(np.hypot(*np.asarray(task.object_jitter)[:2]))
    gap = float(np.hypot(*(vec[:2] - vec[3:5])))
    if gap - reach < MIN_OBJECT_GOAL_XY:
        raise MtirlError(f"{task.env_name}: object within {MIN_OBJECT_GOAL_XY} (xy) of the goal "
                         f"(gap {gap:.3f}, start jitter up to {reach:.3f}); Meta-World's reset "
                         "would loop forever")


class SawyerTaskEnv(gym.Env):
    """One task of a Meta-World suite as a gymnasium environment (``mtirl/MwReach2Left-v0`` ...).

    Observation float32 [36] (Meta-World's without the goal), action float32 [4] in [-1, 1],
    terminated on Meta-World's success, truncated after `horizon` steps; ``info`` holds
    ``success`` and ``position`` (the task's point, xyz). ``reset(seed=)`` seeds the start jitter.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, task: int = 0, suite: str = "mw-reach2", horizon: int = 150,
                 hand_jitter: tuple[float, float, float] = (0.05, 0.025, 0.025),
                 object_jitter: float = 0.03, terminate_on_success: bool = True,
                 position_scale: float = 1.0, render_mode: str | None = None,
                 camera: str = "corner", size: int = 240,
                 model_pool: dict[Any, Any] | None = None) -> None:
        """`model_pool` (a dict, empty at first): environments built with the same pool share
        one ``MjModel`` per task (each keeps its own ``MjData``). Meta-World's resets write the
        task's goal and object bodies into the model, the same values for every start of a task
        (the start jitter moves only the hand and the object's joints), so the episodes are
        unchanged; a model is 20 MB, and the batched stepping holds every slot in one process."""
        global _SHARING
        self.spec_task = SUITE_TASKS[suite]()[task]
        colour = TASK_SPECS[suite][task].color
        check_configuration(self.spec_task, object_jitter)
        self.task = int(task)
        self.horizon = int(horizon)
        self.terminate_on_success = bool(terminate_on_success)
        self._scale = observation_scale(position_scale)  # x * 1.0 is x: metres stay bit-exact
        self.render_mode = render_mode
        self.camera = camera
        cls = _environment_class(self.spec_task.env_name)
        kwargs = ({"render_mode": "rgb_array", "camera_name": camera, "width": size, "height": size}
                  if render_mode == "rgb_array" else {})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if model_pool is not None and render_mode is None:
                _SHARING = (model_pool, int(task))
            try:
                self.env = cls(**kwargs)
            finally:
                _SHARING = None
            # Meta-World's own task format, built here in memory (never read from disk).
            self.env.set_task(Task(env_name=self.spec_task.env_name, data=pickle.dumps(dict(
                rand_vec=np.asarray(self.spec_task.rand_vec, dtype=np.float64),
                env_cls=ALL_V3_ENVIRONMENTS[self.spec_task.env_name],
                partially_observable=True))))
        self.env.max_path_length = self.horizon + 1  # this wrapper truncates, never Meta-World
        model = self.env.model
        if "goal" in [model.site(i).name for i in range(model.nsite)]:  # not every scene has one
            goal = model.site("goal").id
            model.site_rgba[goal] = (*np.asarray(colour, dtype=np.float64) / 255, 1.0)
            if render_mode == "rgb_array" and suite in GOAL_MARKED:
                # drawn only (sites have no contacts): a translucent ball of the success radius,
                # visible in a small frame, with the hand or the puck showing through it
                model.site_size[goal, 0] = GOAL_MARKED[suite]
                model.site_rgba[goal, 3] = 0.45
        self.env.model.vis.quality.offsamples = 0  # no multisampling: software OpenGL is slow
        self._hand0 = np.asarray(self.env.hand_init_pos, dtype=np.float64).copy()
        self._vec0 = np.asarray(self.spec_task.rand_vec, dtype=np.float64)
        self._hand_jitter = np.asarray(hand_jitter, dtype=np.float64)
        self._vec_jitter = object_jitter * np.asarray(self.spec_task.object_jitter)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        self._t = 0
        self._viewer_set = False

    @property
    def goal(self) -> np.ndarray:
        """The task's goal (xyz) as Meta-World placed it at the last reset."""
        return np.asarray(self.env._target_pos, dtype=np.float64).copy()

    def _point(self, raw: np.ndarray) -> np.ndarray:
        if self.spec_task.point == "tcp":
            return np.asarray(self.env.tcp_center, dtype=np.float64).copy()
        return raw[4:7].astype(np.float64)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        self.env.hand_init_pos = self._hand0 + rng.uniform(-1.0, 1.0, 3) * self._hand_jitter
        self.env._last_rand_vec = self._vec0 + rng.uniform(-1.0, 1.0, self._vec0.size) * self._vec_jitter
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            raw, _ = self.env.reset()
        self._t = 0
        self._reached = False
        return self._obs(raw), {"success": False, "position": self._point(raw)}

    def _obs(self, raw: np.ndarray) -> np.ndarray:
        return (raw[:OBS_DIM] * self._scale).astype(np.float32)

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        raw, reward, _, _, info = self.env.step(a)  # (Meta-World's step itself does not warn)
        self._t += 1
        success = bool(info["success"])
        self._reached |= success
        return (self._obs(raw), float(reward),
                success and self.terminate_on_success, self._t >= self.horizon,
                {"success": self._reached, "position": self._point(raw)})

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        if not self._viewer_set:  # shadows and reflections cost 2/3 of a frame in software GL
            viewer = self.env.mujoco_renderer._get_viewer("rgb_array")
            viewer.scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            viewer.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
            self._viewer_set = True
        img = self.env.render()
        # Meta-World's corner cameras are upside down (a half turn; a flip alone would mirror).
        return img[::-1, ::-1].copy() if self.camera.startswith("corner") else img

    def close(self) -> None:
        self.env.close()


class _Reach2Env(SawyerTaskEnv):
    def __init__(self, task: int = 0, **kwargs: Any) -> None:
        super().__init__(task, "mw-reach2", **kwargs)


class _Push2Env(SawyerTaskEnv):
    def __init__(self, task: int = 0, **kwargs: Any) -> None:
        super().__init__(task, "mw-push2", **kwargs)


class _MT10Env(SawyerTaskEnv):
    def __init__(self, task: int = 0, **kwargs: Any) -> None:
        super().__init__(task, "mw-mt10", **kwargs)


GYMNASIUM_IDS = (register_task_envs("MwReach2", TASK_SPECS["mw-reach2"], _Reach2Env)
                 + register_task_envs("MwPush2", TASK_SPECS["mw-push2"], _Push2Env)
                 + register_task_envs("MwMt10", TASK_SPECS["mw-mt10"], _MT10Env))


@functools.cache
def task_goal(suite: str, task: int) -> tuple[float, float, float]:
    """Where Meta-World puts task `task`'s goal (it does not depend on the start jitter)."""
    env = SawyerTaskEnv(task, suite, object_jitter=0.0, hand_jitter=(0.0, 0.0, 0.0))
    try:
        env.reset(seed=0)
        return tuple(float(v) for v in env.goal)
    finally:
        env.close()


class MetaWorldExpert:
    """Meta-World's scripted policy of each task, given the true goal (stochastic=False: the
    scripts are deterministic; `deterministic` is accepted and ignored)."""

    def __init__(self, suite: str, position_scale: float = 1.0) -> None:
        tasks = SUITE_TASKS[suite]()
        self.policies = [getattr(mw_policies, t.policy)() for t in tasks]
        self.goals = np.array([task_goal(suite, i) for i in range(len(tasks))])
        self.scale = observation_scale(position_scale)

    def act(self, obs: torch.Tensor, context: torch.Tensor, *, deterministic: bool,
            generator: torch.Generator | None = None) -> torch.Tensor:
        o = obs.numpy().astype(np.float64) / self.scale  # Meta-World's own numbers
        task = context.argmax(-1).numpy()
        actions = np.zeros((len(o), 4))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for i, (row, k) in enumerate(zip(o, task)):
                actions[i] = self.policies[k].get_action(np.concatenate([row, self.goals[k]]))
        return torch.as_tensor(np.clip(actions, -1.0, 1.0), dtype=torch.float32)


MIN_SLOTS_PER_WORKER = 4


class SawyerSuite(Suite):
    """A Meta-World suite (see the module docstring); subclasses name it."""

    Config = SawyerConfig
    name: ClassVar[str]
    can_render = True
    metric_units: ClassVar[dict[str, str]] = {"final_distance": "m", "min_distance": "m"}
    run_defaults: ClassVar[dict[str, Any]] = {
        "envs_per_task": 16, "success_bar": 0.95, "eval_every": 10, "render_every": 50}
    """16 episodes of up to 150 steps per task and iteration; 38/40 per task counts as solved."""
    algo_defaults: ClassVar[Mapping[str, str]] = {"generator.absorbing_log_pi": "entropy",
                                                  "generator.init": "bc"}
    """Episodes end at the first success here, and the policy is a density over 4 continuous
    actions: with log pi = 0 in the absorbing state, S-GAIL's reward f - (1 - beta) log pi paid
    every step before the goal about beta x (-H) = 3.7 more on average than a step after it (at
    the width of a trained mw-reach2 policy), a premium on not finishing; minus the entropy
    there gives both the same expected term. And a warm start (``generator.init=bc``): from a
    cold start S-GAIL's policy never moves the puck on mw-push2 (0/40 on both goals after 120
    iterations) and solves 2 of MT10's tasks at best; warm, it held 38/40 on both push goals
    from its first evaluation in 3 seeds of 3 and ended 8-10 MT10 tasks at 36/40 or more
    (results/metaworld/README.md). InfoGAIL declines it (no task labels to clone under)."""
    target_radius: ClassVar[float] = 0.05

    def __init__(self, config: SawyerConfig | None = None) -> None:
        super().__init__(config or SawyerConfig())
        c = self.config
        for task in SUITE_TASKS[self.name]():
            check_configuration(task, c.object_jitter)
        if c.stepping == "batched" and not batched(SUITE_TASKS[self.name]()):
            missing = sorted({t.env_name for t in SUITE_TASKS[self.name]()} - set(KERNELS))
            raise MtirlError(f"{self.name}: suite.stepping=batched has no kernel for "
                             f"{', '.join(missing)}; use suite.stepping=metaworld")
        self.spec = SuiteSpec(
            name=self.name, tasks=TASK_SPECS[self.name],
            observation_space=gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32),
            action_space=gym.spaces.Box(-1.0, 1.0, (4,), np.float32), horizon=c.horizon)
        self._renderer = EpisodeRenderer(self.name)
        self.batched = c.stepping == "batched" or (c.stepping == "auto"
                                                   and batched(SUITE_TASKS[self.name]()))

    def _kwargs(self) -> dict[str, Any]:
        c = self.config
        return {"suite": self.name, "horizon": c.horizon,
                "hand_jitter": (c.hand_jitter_x, c.hand_jitter_yz, c.hand_jitter_yz),
                "object_jitter": c.object_jitter, "terminate_on_success": c.terminate_on_success,
                "position_scale": c.position_scale}

    def versions(self) -> dict[str, str]:
        from importlib.metadata import version

        return {"mujoco": mujoco.__version__, "metaworld": version("metaworld")}

    def make_env(self, envs_per_task: int, seed: int) -> WorkerVectorEnv | SawyerBatchVectorEnv:
        """``suite.stepping=batched``: a :class:`~mtirl_tasks._sawyer_batch.SawyerBatchVectorEnv`
        (the same episodes as Meta-World's environments, at several times the speed);
        ``metaworld``: Meta-World's environments in a :class:`~mtirl.vector.WorkerVectorEnv`."""
        task_ids = np.repeat(np.arange(self.spec.n_tasks), envs_per_task)
        if self.batched:
            kwargs = self._kwargs() | {"model_pool": {}}
            env = SawyerBatchVectorEnv(lambda t: SawyerTaskEnv(t, **kwargs), task_ids,
                                       threads=self.config.threads)
            env.reset(seed=seed)
            return env
        factories = [functools.partial(SawyerTaskEnv, int(t), **self._kwargs()) for t in task_ids]
        workers = min(self.config.workers, len(task_ids) // MIN_SLOTS_PER_WORKER)
        env = WorkerVectorEnv(factories, task_ids, workers=workers, preload=[__name__])
        env.reset(seed=seed)
        return env

    def expert(self) -> Policy:
        return MetaWorldExpert(self.name, self.config.position_scale)

    def goals(self) -> np.ndarray:
        """float [n_tasks, 3]: each task's goal."""
        return np.array([task_goal(self.name, i) for i in range(self.spec.n_tasks)])

    def scene(self) -> Scene:
        return Scene(bounds=(-0.5, 0.35, 0.5, 1.0), obstacles=np.zeros((0, 4), np.float32),
                     targets=self.goals()[:, :2].astype(np.float32),
                     target_radius=self.target_radius, line_radius=0.004)

    def episode_metrics(self, positions: np.ndarray | None, length: np.ndarray,
                        task: np.ndarray) -> dict[str, np.ndarray]:
        """Final and minimum distance (3-D, as Meta-World's success test) of the task's point
        (tool centre or object) to its goal."""
        if positions is None:
            return {}
        return goal_distances(positions, self.goals()[task], length)

    def render(self, policy: Policy, context: torch.Tensor, task: int, seed: int) -> np.ndarray | None:
        """uint8 frames [F, H, W, 3] of one greedy episode to its end (the start, every
        ``render_stride``-th step and the last), or None without OpenGL."""
        return self._renderer(
            lambda: SawyerTaskEnv(task, **self._kwargs(), render_mode="rgb_array",
                                  camera=self.config.camera, size=self.config.render_size),
            policy, context, seed, self.config.horizon, self.config.render_stride)


class MWReach2(SawyerSuite):
    """reach-v3 with two fixed goals, left (-0.3, 0.75, 0.2) and right (0.3, 0.75, 0.2)."""

    name = "mw-reach2"


class MWPush2(SawyerSuite):
    """push-v3: the puck from (0, 0.6) to left (-0.2, 0.8) or right (0.2, 0.8)."""

    name = "mw-push2"


class MWMT10(SawyerSuite):
    """The ten MT10 environments as ten tasks, each at the centre of its configuration range."""

    name = "mw-mt10"
    run_defaults: ClassVar[dict[str, Any]] = {
        "envs_per_task": 8, "success_bar": 0.95, "eval_every": 25, "render_every": 100}
    """8 episodes per task and iteration (80 in all); an evaluation (40 greedy and 40 sampled
    episodes per task, up to 120,000 steps) every 25 iterations; renders every 100."""


def compare_with_metaworld(suite: str, starts: int, steps: int, seed: int = 0,
                           threads: int = 0, episodes: int = 2) -> dict[str, Any]:
    """Step `starts` slots per task of `suite` in a :class:`SawyerBatchVectorEnv` and, beside it,
    in Meta-World's own environments (:class:`~mtirl_tasks.sawyer.SawyerTaskEnv` slots of a
    :class:`~mtirl.vector.WorkerVectorEnv` in this process): `episodes` episodes of up to `steps`
    steps (the horizon), the first from ``reset(seed=seed)``, the next from ``reset()`` (each
    slot goes on with its own stream). Every other slot takes random actions in [-1.5, 1.5]
    (clipped by both); the others follow Meta-World's scripted expert with noise, so that
    episodes end in success and the terminations are compared too. Raises AssertionError at the
    first difference in an observation, a flag, ``success`` or ``position``; returns the largest
    reward difference in units in the last place of the reward (``reward_ulps``, and by
    environment with the two rewards where it occurred) and in absolute terms (``reward_abs``),
    the slot-steps compared and the terminations."""
    kw = dict(suite=suite, horizon=steps, hand_jitter=(0.05, 0.025, 0.025), object_jitter=0.03,
              terminate_on_success=True, position_scale=10.0)
    n_tasks = len(SUITE_TASKS[suite]())
    task_ids = np.repeat(np.arange(n_tasks), starts)
    pool: dict[Any, Any] = {}
    batch = SawyerBatchVectorEnv(lambda t: SawyerTaskEnv(t, **kw, model_pool=pool), task_ids,
                                 threads=threads)
    ref = WorkerVectorEnv([functools.partial(SawyerTaskEnv, int(t), **kw) for t in task_ids],
                          task_ids, workers=0)
    expert = MetaWorldExpert(suite, 10.0)
    context = torch.nn.functional.one_hot(torch.as_tensor(task_ids), n_tasks).float()
    rng = np.random.default_rng(seed)
    led = (np.arange(len(task_ids)) % 2 == 0)[:, None]
    stats: dict[str, Any] = {"reward_ulps": 0.0, "reward_abs": 0.0, "slot_steps": 0,
                             "terminations": 0}
    names = [t.env_name for t in SUITE_TASKS[suite]()]
    by_env: dict[str, tuple[float, float, float]] = {}

    def episode(number: int) -> None:
        first = seed if number == 0 else None
        got, want = batch.reset(seed=first), ref.reset(seed=first)
        assert np.array_equal(got[0], want[0]), f"episode {number}: reset observations differ"
        assert np.array_equal(got[1]["position"], want[1]["position"])
        obs, running = want[0], np.ones(len(task_ids), dtype=bool)
        for t in range(steps):
            scripted = expert.act(torch.as_tensor(obs), context, deterministic=True).numpy()
            noise = rng.uniform(-1.5, 1.5, scripted.shape)
            actions = np.where(led, scripted + 0.3 * noise, noise).astype(np.float32)
            got, want = batch.step(actions), ref.step(actions)
            where = f"episode {number}, step {t}"
            for k, name in ((0, "observation"), (2, "terminated"), (3, "truncated")):
                assert np.array_equal(got[k], want[k]), f"{where}: {name} differs"
            for key in ("success", "position"):
                assert np.array_equal(got[4][key], want[4][key]), f"{where}: {key} differs"
            ulps = np.abs(got[1] - want[1]) / np.spacing(np.maximum(np.abs(want[1]), 1e-300))
            stats["reward_ulps"] = max(stats["reward_ulps"], float(ulps.max()))
            stats["reward_abs"] = max(stats["reward_abs"], float(np.abs(got[1] - want[1]).max()))
            for i in np.flatnonzero(ulps > 0):
                name = names[task_ids[i]]
                if ulps[i] > by_env.get(name, (0.0,))[0]:
                    by_env[name] = (float(ulps[i]), float(got[1][i]), float(want[1][i]))
            stats["slot_steps"] += int(running.sum())
            stats["terminations"] += int(want[2].sum())
            running &= ~(want[2] | want[3])
            obs = want[0]

    try:
        for number in range(episodes):
            episode(number)
    finally:
        batch.close()
        ref.close()
    stats["reward_ulps_by_env"] = {k: v[0] for k, v in sorted(by_env.items())}
    stats["reward_examples"] = {k: v[1:] for k, v in sorted(by_env.items())}
    return stats
