"""The learned reward as an object: a finished run's reward, loaded once, usable anywhere.

:func:`load_run` rebuilds a run folder's algorithm from its ``config.json`` and
``checkpoint.pt`` (read with ``weights_only=True``), and :class:`LearnedReward` puts that
algorithm's reward for one task behind a ``gymnasium.Wrapper``, so that any reinforcement-learning
library that trains on a gymnasium environment (Stable-Baselines3, CleanRL scripts, RLlib, ...)
can train a policy on it without knowing anything of mtirl::

    env = LearnedReward(gymnasium.make("mtirl_tasks.grid2:mtirl/Grid2TopRight-v0"),
                        "runs/grid2/sgail/seed0", task=1)
    stable_baselines3.PPO("MlpPolicy", env).learn(50_000)

The reward is :meth:`mtirl.api.Algorithm.reward` of each transition under the context standing
for the task (its one-hot, or for latent-code methods the code the run's last evaluation assigned
to it: :func:`reward_context`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
import torch

from mtirl import registry
from mtirl.api import Algorithm, Suite
from mtirl.config import from_dict
from mtirl.errors import MtirlError, UnknownNameError
from mtirl.eval_setup import task_context
from mtirl.runner import RunConfig, RunSpec, build_algorithm, load_checkpoint


@dataclass(frozen=True)
class LoadedRun:
    """A run folder's objects, rebuilt from its ``config.json`` and ``checkpoint.pt``."""

    path: Path
    """The run folder."""
    run_spec: RunSpec
    """The run's identity and resolved configs, as :func:`mtirl.runner.resolve` made them."""
    suite: Suite
    """The run's suite, built from its config."""
    algo: Algorithm
    """The algorithm in the state of the checkpoint."""
    assignment: list[int] | None
    """Latent-code methods: the code of each task at the checkpoint (else None)."""
    iteration: int
    """Iterations the checkpoint had completed."""

    def task_index(self, task: int | str) -> int:
        """The index of `task` (an index or a task name) in the run's suite."""
        spec = self.suite.spec
        if isinstance(task, str):
            names = [t.name for t in spec.tasks]
            if task not in names:
                raise MtirlError(f"no task {task!r} in suite {spec.name!r} (tasks: {', '.join(names)})")
            return names.index(task)
        if not 0 <= int(task) < spec.n_tasks:
            raise MtirlError(f"task {task} is out of range: suite {spec.name!r} has tasks "
                             f"0..{spec.n_tasks - 1}")
        return int(task)


def _run_spec(path: Path, config: dict[str, Any]) -> RunSpec:
    """The RunSpec whose ``resolved()`` is `config` (a config.json), rebuilt with the registry."""
    if config.get("algo") == "retrain":
        source = config.get("algorithm", {}).get("source", "its source run")
        raise MtirlError(f"{path} is a retrain's folder, whose reward is its source's: use the "
                         f"source run ({source})")
    try:
        algo, suite = config["algo"], config["suite"]
        algo_cls, suite_cls = registry.load_algorithm(algo), registry.load_suite(suite)
        label = config.get("label", algo)
        return RunSpec(algo, suite, int(config["seed"]), from_dict(RunConfig, config["run"]),
                       from_dict(algo_cls.Config, config["algorithm"]),
                       from_dict(suite_cls.Config, config["suite_config"]),
                       label="" if label == algo else label)
    except MtirlError as exc:  # first: the registry's unknown-name errors are KeyErrors too
        hint = (" (is the package that registers it installed?)"
                if isinstance(exc, UnknownNameError) else "")
        raise MtirlError(f"{path / 'config.json'}: {exc}{hint}") from None
    except KeyError as exc:
        raise MtirlError(f"{path / 'config.json'} lacks the key {exc}; it is not an mtirl run "
                         "config") from None


def load_run(run_dir: Path | str, *, need_reward: bool = True) -> LoadedRun:
    """Rebuild the run in `run_dir` (a folder ``mtirl run`` wrote) from its ``config.json`` and
    ``checkpoint.pt``.

    The algorithm is built as the runner builds it (:func:`mtirl.runner.build_algorithm`:
    ``Algorithm(algorithm_context(run_spec, suite), config)`` with the run's layer options),
    then given the checkpoint's state. With
    `need_reward` (the default) an algorithm that learns no reward (``learns_reward = False``,
    e.g. bc) is refused before its checkpoint is read. Every failure is one
    :class:`~mtirl.errors.MtirlError` line.
    """
    path = Path(run_dir)
    if not path.is_dir():
        raise MtirlError(f"{path} is not a folder (give a run folder, e.g. runs/grid2/sgail/seed0)")
    for name in ("config.json", "checkpoint.pt"):
        if not (path / name).is_file():
            raise MtirlError(f"{path} holds no {name}: it is not a finished or checkpointed mtirl "
                             "run folder")
    try:
        config = json.loads((path / "config.json").read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MtirlError(f"{path / 'config.json'} is unreadable ({type(exc).__name__})") from None
    if not isinstance(config, dict):
        raise MtirlError(f"{path / 'config.json'} is not an mtirl run config")
    run_spec = _run_spec(path, config)
    algo_cls = registry.load_algorithm(run_spec.algo)
    if need_reward and not algo_cls.learns_reward:
        raise MtirlError(f"{run_spec.algo} learns no reward (learns_reward = False): the run in "
                         f"{path} has no reward to use")
    suite = registry.load_suite(run_spec.suite)(run_spec.suite_config)
    checkpoint = load_checkpoint(path / "checkpoint.pt")
    algo = build_algorithm(algo_cls, run_spec, suite)
    try:
        algo.load_state_dict(checkpoint["algorithm"])
    except (KeyError, RuntimeError, ValueError, TypeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise MtirlError(f"checkpoint {path / 'checkpoint.pt'} does not fit {run_spec.algo} "
                         f"as configured in config.json ({type(exc).__name__}: {first})") from None
    loop = checkpoint.get("loop", {})
    return LoadedRun(path, run_spec, suite, algo, loop.get("assignment"), int(loop.get("iteration", 0)))


def reward_context(loaded: LoadedRun, task: int | str, n: int) -> torch.Tensor:
    """The context [n, k] standing for `task` in the loaded run: its one-hot, or for latent-code
    methods (InfoGAIL) the code the run's evaluation assigned to it
    (:func:`mtirl.evaluation.task_context` with the checkpoint's assignment)."""
    return task_context(loaded.algo, loaded.task_index(task), n, loaded.assignment)


def _require_reward(loaded: LoadedRun) -> None:
    if not loaded.algo.learns_reward:
        raise MtirlError(f"{loaded.run_spec.algo} learns no reward (learns_reward = False): the "
                         f"run in {loaded.path} has no reward to use")


def terminal_successor(terminal: str, next_obs: torch.Tensor) -> tuple[torch.Tensor, bool, bool]:
    """(s', next_absorbing, done) of a step that reached a terminal state, as the runner records
    it in `terminal` mode (see :class:`mtirl.api.Trajectories`): ``absorbing`` - s' is the
    absorbing state (zeros) and the episode is not done (the absorbing state follows);
    ``none`` - s' is padding (zeros) and the step is done; ``goal_row`` - s' is the goal state
    itself, not done (the extra (goal, action) row, which the runner adds and marks done, has no
    gymnasium step to stand for it)."""
    if terminal == "absorbing":
        return torch.zeros_like(next_obs), True, False
    if terminal == "none":
        return torch.zeros_like(next_obs), False, True
    return next_obs, False, False


class LearnedReward(gym.Wrapper):
    """A single-task gymnasium environment whose reward is a run's learned reward for one task.

    ``LearnedReward(env, run_dir, task)``: `env` is one task of the run's suite as a gymnasium
    environment (observations of the suite's observation space, e.g.
    ``gymnasium.make("mtirl_tasks.grid2:mtirl/Grid2TopRight-v0")``); `run_dir` a run folder (or a
    :class:`LoadedRun`, to share one); `task` the task's index or name in the suite. Each step's
    reward is ``algo.reward(s, a, s', done, c)`` of the step's transition, computed under
    ``torch.no_grad`` with c = :func:`reward_context` of the task; the environment's own reward is
    kept in ``info["true_reward"]``. It is an ordinary wrapper: any RL library that trains on a
    gymnasium environment trains on it.

    Transitions are given to the reward exactly as the runner gave them to the algorithm while it
    learned, so that the reward is evaluated on the inputs it was trained on: s is the previous
    observation (from ``reset`` or the last ``step``), s' the new one, ``done`` False, the action
    an int64 [1] (discrete) or a float32 [1, a] (continuous). A step that ends the episode
    (``terminated``) leads, in the runner's default ``absorbing`` terminal mode, to the absorbing
    state: s' is then zeros with ``next_absorbing=True`` and ``done`` stays False, as in the run's
    trajectories (the absorbing state follows it; a reward that reads s', such as a shaped
    g + gamma h(s') - h(s), needs that state, not the goal's observation it was never shown as s').
    Runs in the other terminal modes get their own convention (:func:`terminal_successor`). A
    truncated step keeps its real s' and is not done, as in the runner.

    What the wrapper does not give: after a terminal step the run's generator kept collecting the
    absorbing state's reward r(A, 0, A) until the horizon, while a gymnasium episode ends there.
    The environment's termination is kept as it is, so the termination itself carries signal: a
    reward that is negative on every real state draws an agent to the goal by ending the episode,
    whatever its shape, and one that is positive pushes it away.
    """

    def __init__(self, env: gym.Env, run_dir: Path | str | LoadedRun, task: int | str) -> None:
        super().__init__(env)
        loaded = run_dir if isinstance(run_dir, LoadedRun) else load_run(run_dir)
        _require_reward(loaded)
        spec = loaded.suite.spec
        self.loaded = loaded
        self.task = loaded.task_index(task)
        space = env.observation_space
        if not isinstance(space, gym.spaces.Box) or space.shape != spec.observation_space.shape:
            raise MtirlError(f"the environment observes {space}, but the run's suite {spec.name!r} "
                             f"observes {spec.observation_space}: wrap one task of that suite "
                             "(with the run's encoding)")
        discrete = isinstance(env.action_space, gym.spaces.Discrete)
        if discrete != spec.discrete or (
                discrete and int(env.action_space.n) != spec.action_dim) or (
                not discrete and int(np.prod(env.action_space.shape)) != spec.action_dim):
            raise MtirlError(f"the environment acts in {env.action_space}, but the run's suite "
                             f"{spec.name!r} acts in {spec.action_space}")
        self._discrete = discrete
        self._terminal = loaded.run_spec.run.terminal
        self._context = reward_context(loaded, self.task, 1)
        self._obs: torch.Tensor | None = None
        self._memo: dict[tuple[bytes, bytes, bytes, bool], float] | None = \
            {} if spec.finite_states else None
        """A finite suite's rewards by transition: its few transitions recur, and the frozen
        reward of each is computed once (None for a continuous suite)."""

    @staticmethod
    def _as_obs(obs: Any) -> torch.Tensor:
        return torch.as_tensor(np.asarray(obs, dtype=np.float32)).reshape(1, -1)

    def _as_action(self, action: Any) -> torch.Tensor:
        if self._discrete:
            return torch.tensor([int(np.asarray(action).item())], dtype=torch.int64)
        return torch.as_tensor(np.asarray(action, dtype=np.float32)).reshape(1, -1)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = self._as_obs(obs)
        return obs, info

    @torch.no_grad()
    def learned_reward(self, obs: torch.Tensor, action: Any, next_obs: torch.Tensor,
                       terminated: bool) -> float:
        """The learned reward of one transition (obs and next_obs [1, d], as observed)."""
        next_absorbing, done = False, False
        if terminated:
            next_obs, next_absorbing, done = terminal_successor(self._terminal, next_obs)
        r = self.loaded.algo.reward(
            obs, self._as_action(action), next_obs, torch.tensor([done]), self._context,
            absorbing=torch.zeros(1, dtype=torch.bool),
            next_absorbing=torch.tensor([next_absorbing]))
        return float(r.reshape(-1)[0])

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._obs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        obs, true_reward, terminated, truncated, info = self.env.step(action)
        next_obs = self._as_obs(obs)
        key = None if self._memo is None else (
            self._obs.numpy().tobytes(), np.asarray(action).tobytes(), next_obs.numpy().tobytes(),
            bool(terminated))
        reward = None if key is None else self._memo.get(key)
        if reward is None:
            reward = self.learned_reward(self._obs, action, next_obs, bool(terminated))
            if key is not None:
                self._memo[key] = reward
        self._obs = next_obs
        return obs, reward, terminated, truncated, {**info, "true_reward": true_reward}
