"""The contracts a plugin sees: suites, algorithms, policies, specs and batch types.

Data flows one way. A :class:`Suite` makes batched environments and experts; the runner collects
:class:`Trajectories` with an algorithm's :class:`Policy`; the :class:`Algorithm` updates its
reward model and its generator from expert and generated trajectories; the runner evaluates and
records. Algorithms never step environments and never write files.

Every policy and discriminator takes a context vector ``c`` beside the state. For task-conditioned
methods ``c`` is the task one-hot; for latent-code methods (InfoGAIL) it is the code.
"""

from __future__ import annotations

import abc
import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np
import torch

from mtirl import API_VERSION  # noqa: F401  (re-exported; bumped whenever a contract below
from mtirl.errors import BatchShapeError  #   changes incompatibly: docs/PLUGINS.md lists them)


@dataclass(frozen=True)
class TaskSpec:
    """One task of a suite."""

    name: str
    """Short identifier, used in metric keys (``eval/<name>/success``)."""
    index: int
    """Position in the suite's task list (training tasks first, then the held-out ones); the
    task one-hot has a 1 here."""
    color: tuple[int, int, int]
    """RGB used to draw the task everywhere (recordings, plots)."""
    descriptor: tuple[float, ...] | None = None
    """The task described as numbers (a goal's coordinates, an angle's cosine and sine), for a
    suite that is a family of tasks: algorithms are then given it as the context c instead of
    the one-hot, and a task never trained on has a meaningful c. Every task of a suite has one,
    of one length, or none does."""


def register_task_envs(prefix: str, tasks: tuple[TaskSpec, ...], entry_point: Any) -> list[str]:
    """Register one gymnasium id per task, ``mtirl/<prefix><TaskName>-v0`` (task ``top_right``
    -> ``TopRight``), passing ``task=<index>`` to `entry_point`; idempotent. Returns the ids."""
    ids = []
    for task in tasks:
        env_id = f"mtirl/{prefix}{''.join(p.title() for p in task.name.split('_'))}-v0"
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=entry_point, kwargs={"task": task.index},
                         max_episode_steps=None)
        ids.append(env_id)
    return ids


@dataclass(frozen=True)
class SuiteSpec:
    """What an algorithm needs to know about a suite to build its networks."""

    name: str
    tasks: tuple[TaskSpec, ...]
    observation_space: gym.spaces.Box
    action_space: gym.spaces.Discrete | gym.spaces.Box
    horizon: int
    finite_states: bool = False
    """Observations come from a small finite set (a grid's cells), so a batch repeats the same
    network inputs many times. Networks built by :func:`mtirl.nets.mlp` then evaluate each
    distinct input row once per pass (:class:`mtirl.nets.UniqueRowsMLP`; the run's
    ``run.unique_rows`` turns that off)."""
    held_out: tuple[TaskSpec, ...] = ()
    """Tasks of a descriptor suite that are never demonstrated nor trained on, only evaluated
    (their indices continue after the training tasks'; :meth:`Suite.make_held_out_env` runs
    them). Empty for every one-hot suite."""

    def __post_init__(self) -> None:
        if not self.tasks:
            raise ValueError("a suite needs at least one task")
        for i, task in enumerate(self.tasks + self.held_out):
            if task.index != i:
                raise ValueError(f"task {task.name!r} has index {task.index}, expected {i}")
        names = [t.name for t in self.tasks + self.held_out]
        if len(set(names)) != len(names):
            raise ValueError(f"task names repeat: {names}")
        lengths = {None if t.descriptor is None else len(t.descriptor)
                   for t in self.tasks + self.held_out}
        if len(lengths) != 1 or 0 in lengths:
            raise ValueError("every task needs a descriptor of one length, or none may have one")
        if self.held_out and None in lengths:
            raise ValueError("held-out tasks need descriptors: a one-hot cannot name a new task")
        if len(self.observation_space.shape) != 1:
            raise ValueError(f"observations must be flat vectors, got {self.observation_space.shape}")

    @property
    def n_tasks(self) -> int:
        """The training tasks (held-out ones not counted)."""
        return len(self.tasks)

    @property
    def has_descriptors(self) -> bool:
        """The tasks are described by :attr:`TaskSpec.descriptor` (a task family)."""
        return self.tasks[0].descriptor is not None

    @property
    def context_dim(self) -> int:
        """Width of the task context c: the descriptor's length, or the number of tasks (one-hot)."""
        descriptor = self.tasks[0].descriptor
        return len(descriptor) if descriptor is not None else self.n_tasks

    def contexts(self, task: torch.Tensor) -> torch.Tensor:
        """The task context c [B, context_dim] (float32) of task indices [B]: the one-hot of the
        training tasks, or each task's descriptor (held-out tasks included)."""
        if not self.has_descriptors:
            return torch.nn.functional.one_hot(task, self.n_tasks).to(torch.float32)
        table = torch.tensor([t.descriptor for t in self.tasks + self.held_out],
                             dtype=torch.float32)
        return table[task]

    @property
    def discrete(self) -> bool:
        return isinstance(self.action_space, gym.spaces.Discrete)

    @property
    def obs_dim(self) -> int:
        return int(self.observation_space.shape[0])

    @property
    def action_dim(self) -> int:
        """Number of actions (discrete) or the action vector's length (continuous)."""
        if isinstance(self.action_space, gym.spaces.Discrete):
            return int(self.action_space.n)
        return int(np.prod(self.action_space.shape))

    def task(self, name: str) -> TaskSpec:
        for t in self.tasks + self.held_out:
            if t.name == name:
                return t
        raise KeyError(f"no task {name!r} in suite {self.name!r}")


def _check(name: str, x: torch.Tensor, shape: tuple[int | None, ...], dtype: torch.dtype) -> None:
    if x.dtype != dtype:
        raise BatchShapeError(f"{name} has dtype {x.dtype}, expected {dtype}")
    if x.dim() != len(shape) or any(s is not None and s != d for s, d in zip(shape, x.shape)):
        raise BatchShapeError(f"{name} has shape {tuple(x.shape)}, expected {shape}")


@dataclass(frozen=True)
class Steps:
    """A flat batch of transitions (B = number of steps), as :meth:`Trajectories.flat` makes it.

    Fields:
        obs: float32 [B, d], the state s (zeros where ``absorbing``).
        actions: int64 [B] or float32 [B, a], the action a (0 in the absorbing state).
        context: float32 [B, k], the context c of the step's episode.
        absorbing: bool [B], s is the absorbing state.
        next_obs: float32 [B, d], the next state s' (zeros when it is absorbing or padding).
        next_absorbing: bool [B], s' is the absorbing state.
        done: bool [B], nothing follows this step (s' is not to be valued).
    """

    obs: torch.Tensor
    actions: torch.Tensor
    context: torch.Tensor
    absorbing: torch.Tensor
    next_obs: torch.Tensor
    next_absorbing: torch.Tensor
    done: torch.Tensor

    def __post_init__(self) -> None:
        if self.obs.dim() != 2:
            raise BatchShapeError(f"obs must be [B, d], got shape {tuple(self.obs.shape)}")
        b, d = self.obs.shape
        _check("obs", self.obs, (b, d), torch.float32)
        _check("next_obs", self.next_obs, (b, d), torch.float32)
        if self.actions.dtype == torch.int64:
            _check("actions", self.actions, (b,), torch.int64)
        else:
            _check("actions", self.actions, (b, None), torch.float32)
        _check("context", self.context, (b, None), torch.float32)
        for name in ("absorbing", "next_absorbing", "done"):
            _check(name, getattr(self, name), (b,), torch.bool)

    def __len__(self) -> int:
        return self.obs.shape[0]

    def take(self, idx: torch.Tensor | slice) -> Steps:
        """The sub-batch of the given indices (or boolean mask)."""
        return Steps(*(getattr(self, f.name)[idx] for f in dataclasses.fields(self)))

    def with_context(self, context: torch.Tensor) -> Steps:
        return dataclasses.replace(self, context=context)


@dataclass(frozen=True)
class Trajectories:
    """N episodes collected in lock-step, time-major, padded to T = the suite's horizon.

    Terminal handling is explicit. When an episode reaches a terminal state before T, the
    remaining steps are filled according to the run's ``terminal`` mode: in ``absorbing`` mode
    (default) with the absorbing state (``absorbing`` True, obs zeros, action 0) that the
    learner values like any other state, so no reward stops at the goal; in ``goal_row`` mode with
    one more (goal state, action) row and then nothing; in ``none`` mode with nothing.

    Worked example: horizon T = 5, one episode that reaches the goal g on its third step
    (s0 -a0-> s1 -a1-> s2 -a2-> g). Rows are steps t = 0..4, then obs[5]; ``A`` is the
    absorbing state (zeros), ``-`` padding that is not data (valid False, zeros)::

        t                 0    1    2    3    4  | obs[5]
        absorbing  obs    s0   s1   s2   A    A  | A
                   valid  T    T    T    T    T
                   done   .    .    .    .    .      (nothing ends: A continues to T)
        goal_row   obs    s0   s1   s2   g    -  | -
                   valid  T    T    T    T    .
                   done   .    .    .    T    .      (the extra row (g, a3) ends it)
        none       obs    s0   s1   s2   -    -  | -
                   valid  T    T    T    .    .
                   done   .    .    T    .    .

    So the goal state itself is never observed as s' in ``absorbing`` mode (step 2's next state
    is A) nor in ``none`` mode (step 2's next state is padding, and done stops the bootstrap);
    only ``goal_row`` records it, as the state of its extra row. ``done`` marks the last step
    whose successor is not to be valued. An episode the environment *truncates* (a time limit
    shorter than T) is not done: its ``obs[t+1]`` is the real next state, bootstrapped from, and
    the rest is padding. An episode still running at T is bootstrapped from ``obs[T]``.

    Fields (T = horizon, N = episodes, d = observation size, k = context size):
        obs: float32 [T+1, N, d], the state at each step; ``obs[T]`` bootstraps the last value.
        actions: int64 [T, N] (discrete) or float32 [T, N, a] (continuous).
        task: int64 [N], the task of each episode.
        context: float32 [N, k], the context c the policy was given.
        valid: bool [T, N], step t is data (the agent acted or sat in the absorbing state).
        absorbing: bool [T+1, N], state t is the absorbing state.
        done: bool [T, N], the episode ends after step t with nothing to bootstrap.
        reward: float32 [T, N], the suite's true reward (0 where not valid).
        success: bool [N], the episode achieved its task.
        length: int64 [N], environment steps taken.
    """

    obs: torch.Tensor
    actions: torch.Tensor
    task: torch.Tensor
    context: torch.Tensor
    valid: torch.Tensor
    absorbing: torch.Tensor
    done: torch.Tensor
    reward: torch.Tensor
    success: torch.Tensor
    length: torch.Tensor

    def __post_init__(self) -> None:
        if self.obs.dim() != 3:
            raise BatchShapeError(f"obs must be [T+1, N, d], got shape {tuple(self.obs.shape)}")
        t1, n, d = self.obs.shape
        t = t1 - 1
        _check("obs", self.obs, (t1, n, d), torch.float32)
        if self.actions.dtype == torch.int64:
            _check("actions", self.actions, (t, n), torch.int64)
        else:
            _check("actions", self.actions, (t, n, None), torch.float32)
        _check("task", self.task, (n,), torch.int64)
        _check("context", self.context, (n, None), torch.float32)
        for name in ("valid", "done"):
            _check(name, getattr(self, name), (t, n), torch.bool)
        _check("absorbing", self.absorbing, (t1, n), torch.bool)
        _check("reward", self.reward, (t, n), torch.float32)
        _check("success", self.success, (n,), torch.bool)
        _check("length", self.length, (n,), torch.int64)

    @property
    def horizon(self) -> int:
        return self.obs.shape[0] - 1

    @property
    def n_episodes(self) -> int:
        return self.obs.shape[1]

    @property
    def acted(self) -> torch.Tensor:
        """bool [T, N]: steps where the agent chose an action in a real (non-absorbing) state."""
        return self.valid & ~self.absorbing[:-1]

    @property
    def env_steps(self) -> int:
        """Environment transitions in the batch (absorbing padding and extra goal rows excluded)."""
        return int(self.length.sum())

    def flat(self, mask: torch.Tensor | None = None, context: torch.Tensor | None = None) -> Steps:
        """The steps where `mask` [T, N] is True (default: every valid step), flattened in
        time-major order, each with its transition (s, a, s', done) and the episode's context.

        `context` [N, k] replaces the batch's own contexts (e.g. an algorithm's expert context).
        """
        T = self.horizon
        m = self.valid if mask is None else mask
        ctx = self.context if context is None else context
        return Steps(obs=self.obs[:T][m], actions=self.actions[m],
                     context=ctx.unsqueeze(0).expand(T, -1, -1)[m],
                     absorbing=self.absorbing[:T][m], next_obs=self.obs[1:][m],
                     next_absorbing=self.absorbing[1:][m], done=self.done[m])

    def select(self, episodes: torch.Tensor) -> Trajectories:
        """The sub-batch of the given episode indices (or boolean mask)."""
        return Trajectories(
            obs=self.obs[:, episodes], actions=self.actions[:, episodes], task=self.task[episodes],
            context=self.context[episodes], valid=self.valid[:, episodes],
            absorbing=self.absorbing[:, episodes], done=self.done[:, episodes],
            reward=self.reward[:, episodes], success=self.success[episodes],
            length=self.length[episodes],
        )

    def with_context(self, context: torch.Tensor) -> Trajectories:
        return dataclasses.replace(self, context=context)

    def to_numpy(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name).numpy() for f in dataclasses.fields(self)}

    @classmethod
    def zeros(cls, horizon: int, n: int, obs_dim: int, action_dim: int | None,
              context_dim: int) -> Trajectories:
        """`n` episodes of all zeros (nothing valid) padded to `horizon`, to be filled in;
        `action_dim` None for discrete actions (int64, one per step)."""
        actions = (torch.zeros(horizon, n, dtype=torch.int64) if action_dim is None
                   else torch.zeros(horizon, n, action_dim))
        return cls(obs=torch.zeros(horizon + 1, n, obs_dim), actions=actions,
                   task=torch.zeros(n, dtype=torch.int64), context=torch.zeros(n, context_dim),
                   valid=torch.zeros(horizon, n, dtype=torch.bool),
                   absorbing=torch.zeros(horizon + 1, n, dtype=torch.bool),
                   done=torch.zeros(horizon, n, dtype=torch.bool), reward=torch.zeros(horizon, n),
                   success=torch.zeros(n, dtype=torch.bool), length=torch.zeros(n, dtype=torch.int64))

    @classmethod
    def from_numpy(cls, arrays: Mapping[str, np.ndarray]) -> Trajectories:
        missing = [f.name for f in dataclasses.fields(cls) if f.name not in arrays]
        if missing:
            raise BatchShapeError(f"trajectory arrays lack {', '.join(missing)}")
        return cls(**{f.name: torch.from_numpy(np.array(arrays[f.name]))
                      for f in dataclasses.fields(cls)})


@runtime_checkable
class Policy(Protocol):
    """Something that acts: actions for a batch of states given their contexts."""

    def act(self, obs: torch.Tensor, context: torch.Tensor, *, deterministic: bool,
            generator: torch.Generator | None = None) -> torch.Tensor:
        """obs [N, d] float32, context [N, k] float32 -> actions [N] int64 or [N, a] float32."""
        ...


@dataclass(frozen=True)
class Scene:
    """A suite's 2-D arena, drawn under evaluation rollouts in recordings.

    Coordinates are the suite's own (grid cells, metres); y points up.
    """

    bounds: tuple[float, float, float, float]
    """(x_min, y_min, x_max, y_max)."""
    obstacles: np.ndarray
    """float [M, 4]: (x_min, y_min, width, height) of each obstacle box."""
    targets: np.ndarray
    """float [n_tasks, 2]: each task's goal position."""
    target_radius: float = 0.3
    line_radius: float = 0.06
    """Width of the drawn paths (start points are drawn twice as wide)."""


@dataclass(frozen=True)
class ValueMapSpec:
    """States on a regular 2-D lattice at which to draw V(s, c) as an image."""

    obs: np.ndarray
    """float32 [H * W, d]: observation of each lattice cell (row-major, row 0 at the top)."""
    mask: np.ndarray
    """bool [H, W]: cells that are real states (obstacles are False)."""


@dataclass(frozen=True)
class TabularMDP:
    """A suite's finite MDP, exactly: what exact algorithms (MCE-IRL, value iteration) and exact
    reward measures (EPIC) need, and nothing they would have to sample.

    States are the suite's real states followed by its absorbing state (the last index), in
    which every episode that ended at a terminal state continues, as in ``absorbing`` mode.
    Dynamics are per task, because where an episode ends depends on the task: under task k, a
    step that ends the episode (reaching the goal) leads to the absorbing state, which leads to
    itself. :meth:`shared_next_state` joins them into one MDP in which every task's goal ends
    the episode (the reward measures' primary dynamics: a reward must pick its own goal there).

    The true reward is the suite's own per-step reward, 0 in the absorbing state, and it must
    **name the task**: ``reward[k]`` differs from ``reward[j]`` on the steps that achieve task k
    (for a goal task, for example, +1 on the step that enters goal k and 0 elsewhere). Two tasks
    whose true rewards are one table cannot be told apart by any reward measure, and a reward
    that ignores the task would score perfectly on both. :func:`mtirl.testing.check_suite`
    checks it.

    Fields (K = tasks, S = states with the absorbing one, A = actions, d = observation size):
        obs: float32 [S, d], the observation of each state (zeros for the absorbing state).
        absorbing: bool [S], True for the absorbing state only.
        next_state: int64 [K, S, A], the successor of each state and action under each task.
        reward: float32 [K, S, A], the true reward of each step under each task.
        success: bool [K, S, A], the step achieves task k (the episode succeeds by it).
        start: float64 [K, S], each task's start distribution (rows sum to 1).
    """

    obs: np.ndarray
    absorbing: np.ndarray
    next_state: np.ndarray
    reward: np.ndarray
    success: np.ndarray
    start: np.ndarray

    def __post_init__(self) -> None:
        s, d = np.shape(self.obs)
        k, s2, a = np.shape(self.next_state)
        want = {"absorbing": (s,), "next_state": (k, s, a), "reward": (k, s, a),
                "success": (k, s, a), "start": (k, s)}
        for name, shape in want.items():
            got = np.shape(getattr(self, name))
            if got != shape:
                raise BatchShapeError(f"TabularMDP.{name} has shape {got}, expected {shape} "
                                      f"(obs is [{s}, {d}], next_state [{k}, {s2}, {a}])")
        if not self.absorbing[-1] or self.absorbing[:-1].any():
            raise BatchShapeError("TabularMDP: the absorbing state must be the last, and only it")
        if (np.asarray(self.next_state) < 0).any() or (np.asarray(self.next_state) >= s).any():
            raise BatchShapeError(f"TabularMDP.next_state holds indices outside 0..{s - 1}")
        if not np.allclose(np.sum(self.start, -1), 1.0):
            raise BatchShapeError("TabularMDP.start rows must sum to 1")

    @property
    def n_tasks(self) -> int:
        return int(np.shape(self.next_state)[0])

    @property
    def n_states(self) -> int:
        return int(np.shape(self.obs)[0])

    @property
    def n_actions(self) -> int:
        return int(np.shape(self.next_state)[2])

    def shared_next_state(self) -> np.ndarray | None:
        """The tasks' dynamics as one MDP, int64 [S, A]: a step that ends the episode under any
        task leads to the absorbing state, every other step to the successor the tasks agree on.
        None where two tasks disagree on a successor that is not the absorbing state (their
        dynamics differ beyond where episodes end)."""
        cached = self.__dict__.get("_shared", False)
        if cached is not False:
            return cached
        nxt = np.asarray(self.next_state)
        absorbing_state = self.n_states - 1
        ends = (nxt == absorbing_state).any(0)
        live = np.where(nxt == absorbing_state, -1, nxt)
        first = live.max(0)
        agree = ((live == first[None]) | (live < 0)).all(0)
        shared = None if not agree[~ends].all() else np.where(ends, absorbing_state, first)
        object.__setattr__(self, "_shared", shared)
        return shared

    def index(self, obs: np.ndarray, absorbing: np.ndarray | None = None) -> np.ndarray:
        """State indices [B] of observations [B, d] (absorbing flags [B] take precedence);
        an observation that is no state of the table is an error."""
        lookup = self.__dict__.get("_lookup")
        if lookup is None:
            lookup = {row.tobytes(): i for i, row in enumerate(np.asarray(self.obs[:-1],
                                                                          dtype=np.float32))}
            object.__setattr__(self, "_lookup", lookup)
        obs = np.asarray(obs, dtype=np.float32)
        out = np.empty(len(obs), dtype=np.int64)
        for i, row in enumerate(obs):
            if absorbing is not None and absorbing[i]:
                out[i] = self.n_states - 1
            elif (j := lookup.get(row.tobytes())) is not None:
                out[i] = j
            else:
                raise KeyError(f"observation {i} is not a state of this table")
        return out


class Suite(abc.ABC):
    """A family of tasks sharing observation and action spaces.

    Subclasses set ``Config`` (a frozen dataclass; see :mod:`mtirl.config`) and ``spec``.
    Capabilities are declared on the class, never probed: ``can_render`` says whether
    :meth:`render` is implemented.
    """

    Config: ClassVar[type]
    spec: SuiteSpec
    can_render: ClassVar[bool] = False
    """True when :meth:`render` draws episodes (it may still return None on a machine without
    OpenGL)."""
    metric_units: ClassVar[Mapping[str, str]] = {}
    """The unit of each :meth:`episode_metrics` number that has one (``{"final_distance": "m"}``),
    shown in its plot's title."""
    run_defaults: ClassVar[Mapping[str, Any]] = {}
    """Run settings (:class:`mtirl.runner.RunConfig` fields) this suite changes from the common
    defaults, e.g. ``{"success_bar": 0.95}``; ``--set run.<key>=...`` still overrides them."""
    algo_defaults: ClassVar[Mapping[str, str]] = {}
    """Algorithm settings this suite changes from the algorithms' own defaults, as ``--set`` keys
    and values (``{"disc_lr": "1e-4"}``): applied to every algorithm whose config has the key
    (others ignore it), recorded in the run's config; ``--set key=...`` still overrides them."""

    def __init__(self, config: Any) -> None:
        self.config = config

    @abc.abstractmethod
    def make_env(self, envs_per_task: int, seed: int) -> gym.vector.VectorEnv:
        """A batched environment over all tasks, ``envs_per_task`` copies of each.

        Follows gymnasium's vector-env API with ``autoreset_mode`` DISABLED: after an episode ends,
        its slot ignores actions until the next ``reset``. It has an attribute ``task_ids``
        (int64 [num_envs]); ``info["success"]`` (bool [num_envs]) says whether each episode has
        achieved its task so far. Observations are float32. A suite with a :meth:`scene` also
        gives ``info["position"]`` (float [num_envs, 2], or [num_envs, 3] with a height that
        :meth:`episode_metrics` may use), whose x and y are drawn in the scene; for
        other suites it is optional. Rewards are the suite's true reward.
        """

    def make_held_out_env(self, envs_per_task: int, seed: int) -> gym.vector.VectorEnv | None:
        """The held-out tasks (:attr:`SuiteSpec.held_out`) as :meth:`make_env` gives the training
        ones: ``envs_per_task`` slots of each, ``task_ids`` their indices (after the training
        tasks'). None (the default) for suites without held-out tasks."""
        return None

    @abc.abstractmethod
    def expert(self) -> Policy:
        """The demonstrator: acts for any task, given the task one-hot as context."""

    def scene(self) -> Scene | None:
        """The arena to draw rollouts in, or None."""
        return None

    def value_map(self) -> ValueMapSpec | None:
        """Lattice states for value-function images, or None when the state space is not 2-D."""
        return None

    def reset_options_all_starts(self) -> tuple[int, dict[str, Any]] | None:
        """Start one episode from every start state, when there are finitely many.

        Returns ``(envs_per_task, options)``: the runner makes ``make_env(envs_per_task, 0)``
        and calls ``reset(options=options)``, after which slot i of task k must start from the
        i-th start state of task k (every start state once). Evaluation then reports
        ``eval/<task>/success_all_starts``, the fraction of start states solved. None (the
        default) for continuous or very large start sets; the column is then absent.
        """
        return None

    def episode_metrics(self, positions: np.ndarray | None, length: np.ndarray,
                        task: np.ndarray) -> dict[str, np.ndarray]:
        """Extra per-episode evaluation numbers (name -> float [N]) from the drawn positions
        [T+1, N, 2 or 3] (None when the environment gives no ``info["position"]``), episode lengths
        [N] and tasks [N]; reported as ``eval/<task>/<name>``."""
        return {}

    def render(self, policy: Policy, context: torch.Tensor, task: int,
               seed: int) -> np.ndarray | None:
        """uint8 frames [T+1, H, W, 3] of one greedy episode of `task` under `context` [1, k], or
        None when no renderer is available on this machine. Set ``can_render = True`` when
        overriding it."""
        return None

    def evaluators(self, setup: Any) -> list[Any]:
        """Further :class:`mtirl.evaluation.Evaluator` objects for this suite's runs, appended
        after the built-in ones; `setup` is the run's :class:`mtirl.evaluation.EvalSetup`."""
        return []

    def tabular(self) -> TabularMDP | None:
        """The suite's finite MDP with its true rewards, or None (continuous suites)."""
        return None

    def versions(self) -> dict[str, str]:
        """Versions of the simulators the suite's trajectories depend on (``{"mujoco": "3.3.0"}``).

        Part of the demonstration cache key: the same expert actions give different observations
        under another MuJoCo, so demonstrations cached under one version are never reused under
        another. Empty (the default) for suites simulated in pure Python."""
        return {}

    def transfer_variants(self) -> dict[str, Suite]:
        """Suites with the same tasks and observations but dynamics the demonstrator never saw
        (name -> suite), on which the learned reward is tested; none by default."""
        return {}


CORES_ENV = "MTIRL_CORES"
"""Environment variable that caps :func:`available_cores` (``mtirl matrix`` sets it for the runs it
runs side by side, so that their threads share the machine instead of oversubscribing it)."""


def available_cores() -> int:
    """The cores one run may use: ``$MTIRL_CORES`` when set, else the CPUs this process may run
    on. Suites that step in threads and the runner's update threads take their default from it."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    cap = os.environ.get(CORES_ENV, "")
    if cap.strip():
        try:
            cores = min(cores, int(cap))
        except ValueError:
            pass
    return max(1, cores)


def goal_distances(positions: np.ndarray, goals: np.ndarray,
                   length: np.ndarray) -> dict[str, np.ndarray]:
    """``final_distance`` and ``min_distance`` [N] of drawn positions [T+1, N, d] to each
    episode's goal `goals` [N, d], over the steps 0..length of each episode (for
    :meth:`Suite.episode_metrics`)."""
    dist = np.linalg.norm(positions - goals[None], axis=-1)  # [T+1, N]
    inside = np.arange(len(positions))[:, None] <= length[None]
    final = dist[np.minimum(length, len(positions) - 1), np.arange(len(goals))]
    return {"final_distance": final, "min_distance": np.where(inside, dist, np.inf).min(0)}


@dataclass(frozen=True)
class AlgorithmContext:
    """What the runner tells an algorithm when it builds it."""

    spec: SuiteSpec
    seed: int
    total_iterations: int
    tabular: TabularMDP | None = None
    """The suite's finite MDP where it has one (:meth:`Suite.tabular`), for exact methods."""


class Algorithm(abc.ABC):
    """An imitation learner. Subclasses set ``Config``, a frozen dataclass of its settings.

    Capabilities are class attributes, declared once and read by the runner, the evaluators and
    the conformance checks (never probed by calling a method): ``uses_rollouts``,
    ``learns_reward``, ``has_value``, ``requires_tabular`` and ``n_codes``.
    """

    Config: ClassVar[type]
    uses_rollouts: ClassVar[bool] = True
    """False for methods that learn from the demonstrations alone (BC): no rollouts are
    collected and ``update`` receives ``generated=None``."""
    learns_reward: ClassVar[bool] = True
    """False for methods without a reward model; their :meth:`reward` raises."""
    has_value: ClassVar[bool] = False
    """True when :meth:`value` gives V(s, c) (value maps are drawn for it)."""
    requires_tabular: ClassVar[bool] = False
    """True for exact methods that need the suite's finite MDP (``setup.tabular``); the runner
    refuses them on suites without one."""
    declines_suite_defaults: ClassVar[frozenset[str]] = frozenset()
    """Keys of a suite's ``algo_defaults`` that do not apply to this algorithm although its config
    has them (InfoGAIL declines ``generator.init``: a warm start clones the demonstrations
    under their task's context, and InfoGAIL is given no task labels). ``--set`` still sets them."""
    takes_descriptors: ClassVar[bool] = False
    """True for methods that take the context c as given, so that a new task's descriptor can be
    handed to them (S-GAIL, cGAIL, BC). The runner refuses the others (one model per task, latent
    codes) on suites whose tasks have descriptors, in one line; a matrix marks them unsupported."""
    n_codes: int | None = None
    """Latent-code methods (InfoGAIL) set the number of codes K. Their :meth:`context` draws codes
    for collection, and evaluation runs every code (:meth:`code_context`) on every task and
    reports success under the best one-to-one assignment of codes to tasks."""

    def __init__(self, setup: AlgorithmContext, config: Any) -> None:
        self.setup = setup
        self.spec = setup.spec
        self.config = config

    def code_context(self, code: torch.Tensor) -> torch.Tensor:
        """The context of latent code k for every entry of `code` (latent-code methods only)."""
        raise NotImplementedError(f"{type(self).__name__} has no latent codes")

    @abc.abstractmethod
    def update(self, expert: Trajectories, generated: Trajectories | None) -> dict[str, float]:
        """One training iteration; returns metrics named ``group/name`` (``disc/loss``...)."""

    def warm_start(self, expert: Trajectories) -> dict[str, float]:
        """Called once in a fresh run, before the first collection (default: nothing); e.g. a
        behaviour-cloning start, so that the first batch is the started policy's own. Its
        metrics join the first iteration's row."""
        return {}

    @abc.abstractmethod
    def policy(self) -> Policy:
        """The current generator."""

    def context(self, task: torch.Tensor) -> torch.Tensor:
        """The context vector c given to the policy for episodes of these tasks (default: the
        suite's, :meth:`SuiteSpec.contexts`: one-hot, or the tasks' descriptors)."""
        return self.spec.contexts(task)

    @abc.abstractmethod
    def reward(self, obs: torch.Tensor, actions: torch.Tensor, next_obs: torch.Tensor,
               done: torch.Tensor, context: torch.Tensor, *, absorbing: torch.Tensor | None = None,
               next_absorbing: torch.Tensor | None = None) -> torch.Tensor:
        """The learned reward r(s, a, s', c) [B] of flat transitions: obs and next_obs [B, d],
        actions [B] or [B, a], done [B] bool, context [B, k]; `absorbing` / `next_absorbing`
        [B] flag absorbing states (default: none). Each method documents which of its
        quantities this is; methods that learn none set ``learns_reward = False`` and raise."""

    def value(self, obs: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """V(s, c) [B] for value maps (methods with ``has_value = True``)."""
        raise NotImplementedError(f"{type(self).__name__} has no value function")

    def evaluators(self, setup: Any) -> list[Any]:
        """Further :class:`mtirl.evaluation.Evaluator` objects for this algorithm's runs,
        appended after the built-in and the suite's ones (`setup`: the run's
        :class:`mtirl.evaluation.EvalSetup`)."""
        return []

    @abc.abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue training: networks, optimisers, schedule position."""

    @abc.abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> None: ...


def steps_of(obs: torch.Tensor, actions: torch.Tensor, next_obs: torch.Tensor, done: torch.Tensor,
             context: torch.Tensor, absorbing: torch.Tensor | None = None,
             next_absorbing: torch.Tensor | None = None) -> Steps:
    """A :class:`Steps` batch from :meth:`Algorithm.reward`'s arguments (absorbing flags default
    to False)."""
    none = torch.zeros(obs.shape[0], dtype=torch.bool)
    return Steps(obs, actions, context, none if absorbing is None else absorbing, next_obs,
                 none if next_absorbing is None else next_absorbing, done)
