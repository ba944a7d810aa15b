"""Demonstrations to and from Minari datasets (Farama's offline-data standard, D4RL's successor).

Optional: ``pip install 'mtirl[minari]'``. Datasets live in Minari's local folder
(``$MINARI_DATASETS_PATH``, default ``~/.minari/datasets``).

**Export** (:func:`export_demos`, ``mtirl demos --suite S --export-minari NAME``): one Minari
episode per demonstration, as the environment stepped it: ``observations`` [L+1, d] (the last
one the real state reached, also where the episode terminated), ``actions`` [L], ``rewards``,
``terminations``, ``truncations`` [L], and per step (L+1 rows, the reset's first) the infos
``task`` (int64, the task's index in the suite), ``context`` (float32 [k], the one-hot the
expert was given) and ``success`` (bool, so far). The dataset's metadata: the suite's spaces,
``algorithm_name`` = the suite's expert, ``ref_max_score`` = the demonstrations' mean return,
``ref_min_score`` = a uniformly random policy's mean return over the same starts, and a
description naming the suite, its tasks (index -> name and gymnasium id) and this layout. A
multitask suite has one gymnasium id per task, so the dataset's own ``env_spec`` is left empty.

**Import** (:func:`load_minari`, ``--set run.demo_file=minari:NAME``): each episode becomes one
column of :class:`mtirl.api.Trajectories`, padded to the suite's horizon by the run's terminal
mode exactly as :func:`mtirl.rollout.collect` pads an episode it collected, so a round trip
gives the same tensors bit for bit. Dict observations use their ``observation`` entry. The task
of each episode comes from ``run.demo_tasks``:

- ``""`` (default): the ``task`` info (an index, as exported);
- ``"task=<name>"``: every episode is that task;
- ``"goal"`` (or ``"goal:<radius>"``): the task whose goal (the suite's ``Scene.targets``) lies
  within ``radius`` (default the scene's ``target_radius``) of the episode's first
  ``desired_goal``; an episode whose goal is near no task's is left out, and one whose
  ``desired_goal`` moves is cut where it moves (the steps after chase another goal).

An episode longer than the horizon keeps its first ``horizon`` steps, as if truncated there.
Success is the ``success`` info where there is one (any step); without it (a DataCollector on
gymnasium-robotics' PointMaze records no infos) an episode counts as a success when it ended by
termination or by its goal moving, as goal tasks end when the goal is reached (an assumption that
holds for expert data of goal tasks, not for an environment that terminates on failure).
"""

from __future__ import annotations

import os
import re
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from mtirl.api import Suite, Trajectories
from mtirl.errors import MtirlError

PREFIX = "minari:"
_ID = re.compile(r"^(?:[A-Za-z0-9_.-]+/)*[A-Za-z0-9_.-]+-v\d+$")


def dataset_id(demo_file: str) -> str | None:
    """The Minari dataset id a ``run.demo_file`` names (``minari:<id>``), or None for a file."""
    return demo_file[len(PREFIX):] if demo_file.startswith(PREFIX) else None


def _minari() -> Any:
    try:
        import minari
    except ImportError:
        raise MtirlError("Minari datasets need the minari extra: pip install 'mtirl[minari]'") from None
    return minari


def check_dataset_id(name: str) -> str:
    if not _ID.match(name):
        raise MtirlError(f"{name!r} is not a Minari dataset id: it must look like "
                         "'namespace/name-v0' (letters, digits, '_', '-', '.', a version at the end)")
    return name


# -- export -------------------------------------------------------------------------------------

class _RandomPolicy:
    """Uniform random actions over the suite's action space (the ref_min_score baseline)."""

    def __init__(self, suite: Suite) -> None:
        self.space = suite.spec.action_space

    def act(self, obs: torch.Tensor, context: torch.Tensor, *, deterministic: bool,
            generator: torch.Generator | None = None) -> torch.Tensor:
        n = obs.shape[0]
        if isinstance(self.space, gym.spaces.Discrete):
            return torch.randint(int(self.space.n), (n,), generator=generator)
        low = torch.as_tensor(self.space.low, dtype=torch.float32)
        high = torch.as_tensor(self.space.high, dtype=torch.float32)
        return low + (high - low) * torch.rand(n, *low.shape, generator=generator)


def episode_arrays(demos: Trajectories, ends: dict[str, torch.Tensor], i: int) -> dict[str, Any]:
    """Episode `i` of `demos` as the environment stepped it: the arrays of one Minari episode
    (`ends` from :func:`mtirl.rollout.collect`: each episode's last state, and whether the
    environment terminated it)."""
    n_steps = int(demos.length[i])
    obs = torch.cat([demos.obs[:n_steps, i], ends["final_obs"][i:i + 1]]).numpy()
    terms = np.zeros(n_steps, dtype=bool)
    truncs = np.zeros(n_steps, dtype=bool)
    if n_steps:
        ended = bool(ends["terminated"][i])
        terms[-1], truncs[-1] = ended, not ended
    success = np.zeros(n_steps + 1, dtype=bool)
    success[-1] = bool(demos.success[i])  # the step it was first reached is not kept: the end
    return {"observations": obs, "actions": demos.actions[:n_steps, i].numpy(),
            "rewards": demos.reward[:n_steps, i].numpy().astype(np.float64),
            "terminations": terms, "truncations": truncs,
            "infos": {"task": np.full(n_steps + 1, int(demos.task[i]), dtype=np.int64),
                      "context": np.repeat(demos.context[i:i + 1].numpy(), n_steps + 1, 0),
                      "success": success}}


def export_demos(suite: Suite, name: str, per_task: int, seed: int, terminal: str,
                 cached: Trajectories | None = None) -> Any:
    """Write the suite's expert demonstrations (`per_task` per task, demonstration seed `seed`)
    as the local Minari dataset `name`; returns the dataset. They are generated again here, to
    keep each episode's last state (which the padded tensors replace by the absorbing state);
    `cached`, the copy a run would train on, must equal them."""
    from minari.data_collector import EpisodeBuffer

    from mtirl.demos import make_demos

    minari = _minari()
    check_dataset_id(name)
    if name in minari.list_local_datasets():
        raise MtirlError(f"a local Minari dataset {name!r} exists already ({datasets_path()}); "
                         f"delete it first (minari delete {name}) or choose another name")
    ends: dict[str, torch.Tensor] = {}
    demos = make_demos(suite, per_task, seed, terminal, ends=ends)  # type: ignore[arg-type]
    if cached is not None:
        fresh, old = demos.to_numpy(), cached.to_numpy()
        if any(not np.array_equal(fresh[k], old[k]) for k in fresh):
            raise MtirlError("the cached demonstrations differ from a fresh generation (made by "
                             "other library versions?); delete the cache file and export again")
    buffers = []
    for i in range(demos.n_episodes):
        arrays = episode_arrays(demos, ends, i)
        buffers.append(EpisodeBuffer(id=i, observations=arrays["observations"],
                                     actions=arrays["actions"], rewards=list(arrays["rewards"]),
                                     terminations=list(arrays["terminations"]),
                                     truncations=list(arrays["truncations"]),
                                     infos=arrays["infos"]))
    spec = suite.spec
    ids = gymnasium_ids(suite)
    tasks = "; ".join(f"{t.index} = {t.name}" + (f" ({ids[t.index]})" if ids else "")
                      for t in spec.tasks)
    description = (
        f"mtirl suite {spec.name!r}: {per_task} expert demonstrations per task (demonstration "
        f"seed {seed}, terminal mode {terminal!r}), one episode each. Tasks: {tasks}. Per step "
        "(L+1 rows, the reset's first), infos 'task' (the task's index), 'context' (the "
        "one-hot given to the expert) and 'success'. Observations are the suite's "
        f"{spec.obs_dim} numbers; the last one is the state the episode ended in. Train on it "
        f"with: mtirl run --suite {spec.name} --set run.demo_file=minari:{name}")
    with warnings.catch_warnings():  # "env_spec is None": a multitask suite has one id per task
        warnings.filterwarnings("ignore", message="env_spec is None")
        warnings.filterwarnings("ignore", message="`eval_env` is set to None")
        dataset = minari.create_dataset_from_buffers(
            dataset_id=name, buffer=buffers, env=None,
            algorithm_name=f"{spec.name} expert ({type(suite.expert()).__name__})",
            author="mtirl", action_space=spec.action_space,
            observation_space=spec.observation_space, description=description,
            requirements=["mtirl"])
    # Minari computes reference scores only from an environment spec of its own; these are the
    # demonstrations' mean return and a random policy's over the same starts (for
    # minari.get_normalized_score)
    dataset.storage.update_metadata({
        "ref_max_score": float(demos.reward.sum(0).mean()),
        "ref_min_score": float(_random_returns(suite, per_task, seed, terminal).mean()),
        "num_episodes_average_score": int(demos.n_episodes)})
    return dataset


def _random_returns(suite: Suite, per_task: int, seed: int, terminal: str) -> torch.Tensor:
    from mtirl.rollout import collect

    env = suite.make_env(per_task, seed)
    try:
        task = torch.as_tensor(np.asarray(env.task_ids), dtype=torch.int64)
        context = suite.spec.contexts(task)
        batch = collect(env, _RandomPolicy(suite), context, horizon=suite.spec.horizon,
                        terminal=terminal, deterministic=False,  # type: ignore[arg-type]
                        generator=torch.Generator().manual_seed(seed), seed=seed)
    finally:
        env.close()
    return batch.reward.sum(0)


def gymnasium_ids(suite: Suite) -> list[str]:
    """Each task's gymnasium id as :func:`mtirl.api.register_task_envs` names them
    (``mtirl/<Suite><Task>-v0``), or [] if the suite registered none."""
    import gymnasium as gym

    prefix = "".join(p.title() for p in suite.spec.name.split("-"))
    ids = [f"mtirl/{prefix}{''.join(p.title() for p in t.name.split('_'))}-v0"
           for t in suite.spec.tasks]
    return ids if all(i in gym.registry for i in ids) else []


# -- import -------------------------------------------------------------------------------------

def _task_rule(rule: str, suite: Suite) -> tuple[str, Any]:
    spec = suite.spec
    if rule == "":
        return "info", None
    if rule.startswith("task="):
        name = rule[5:]
        names = [t.name for t in spec.tasks]
        if name not in names:
            raise MtirlError(f"run.demo_tasks={rule!r}: suite {spec.name} has no task {name!r} "
                             f"(its tasks: {', '.join(names)})")
        return "task", spec.task(name).index
    if rule == "goal" or rule.startswith("goal:"):
        scene = suite.scene()
        if scene is None:
            raise MtirlError(f"run.demo_tasks={rule!r}: suite {spec.name} has no scene, so no "
                             "goal positions to map desired_goal to")
        radius = float(scene.target_radius)
        if rule.startswith("goal:"):
            try:
                radius = float(rule[5:])
            except ValueError:
                raise MtirlError(f"run.demo_tasks={rule!r}: the radius after 'goal:' must be a "
                                 "number") from None
            if not np.isfinite(radius) or radius <= 0:
                raise MtirlError(f"run.demo_tasks={rule!r}: the radius must be positive")
        return "goal", (np.asarray(scene.targets, dtype=np.float64), radius)
    raise MtirlError(f"run.demo_tasks={rule!r} is not one of '' (the 'task' info), "
                     "'task=<name>', 'goal' or 'goal:<radius>'")


def _steps(ep: Any) -> int:
    actions = ep.actions
    return len(next(iter(actions.values())) if isinstance(actions, dict) else actions)


def _episode_task(how: str, arg: Any, ep: Any, where: str, n_tasks: int) -> tuple[int | None, int | None]:
    """(the episode's task, or None to leave it out; where it is cut, or None to keep it whole)."""
    if how == "task":
        return arg, None
    infos = ep.infos or {}
    if how == "info":
        if "task" not in infos:
            raise MtirlError(f"{where} has no 'task' info; say which task its episodes show with "
                             "--set run.demo_tasks=task=<name>, or goal for goal-conditioned data")
        task = int(np.asarray(infos["task"]).reshape(-1)[0])
        if not 0 <= task < n_tasks:
            raise MtirlError(f"{where}: task {task} is outside 0..{n_tasks - 1}")
        return task, None
    targets, radius = arg
    obs = ep.observations
    if not isinstance(obs, dict) or "desired_goal" not in obs:
        raise MtirlError(f"{where}: run.demo_tasks=goal needs dict observations with "
                         "'desired_goal'")
    goals = np.asarray(obs["desired_goal"], dtype=np.float64)
    if goals.ndim != 2 or goals.shape[1] != targets.shape[1]:
        raise MtirlError(f"{where}: desired_goal has shape {goals.shape[1:]}, the suite's goals "
                         f"{targets.shape[1]} numbers")
    # a goal that moves (gymnasium-robotics' continuing tasks draw a new one when it is reached)
    # first shows in the observation after the step that reached the old one: cut there
    moved = np.nonzero(np.any(goals[1:] != goals[0], axis=1))[0]
    dist = np.linalg.norm(targets - goals[0], axis=1)
    best = int(dist.argmin())
    return (best if dist[best] <= radius else None), (int(moved[0]) + 1 if len(moved) else None)


def load_minari(name: str, suite: Suite, terminal: str, rule: str = "") -> Trajectories:
    """A local Minari dataset as padded :class:`Trajectories` for `suite` (see the module's
    docstring for the layout and `rule`)."""
    minari = _minari()
    check_dataset_id(name)
    where = f"Minari dataset {name!r}"
    if name not in minari.list_local_datasets():
        raise MtirlError(f"{where} is not among the local datasets ({datasets_path()}); "
                         "download or export it first")
    try:
        dataset = minari.load_dataset(name)
    except Exception as exc:
        raise MtirlError(f"{where} cannot be read ({type(exc).__name__}: {exc})") from None
    spec = suite.spec
    how, arg = _task_rule(rule, suite)
    cols: list[dict[str, Any]] = []
    left_out = 0
    for ep in dataset.iterate_episodes():
        task, cut = _episode_task(how, arg, ep, where, spec.n_tasks)
        if task is None:
            left_out += 1
        elif _steps(ep) > 0:
            cols.append(_column(ep, task, cut, spec, where))
    if not cols:
        raise MtirlError(f"{where}: no episode could be given a task of {spec.name}"
                         + (f" ({left_out} episodes' goals are near no task's)" if left_out else ""))
    return _stack(cols, spec, terminal)


def datasets_path() -> str:
    """Where Minari keeps local datasets."""
    return os.environ.get("MINARI_DATASETS_PATH") or str(Path.home() / ".minari" / "datasets")


def _column(ep: Any, task: int, cut: int | None, spec: Any, where: str) -> dict[str, Any]:
    """One episode's arrays, checked against the suite and cut to at most the horizon."""
    obs = ep.observations
    if isinstance(obs, dict):
        if "observation" not in obs:
            raise MtirlError(f"{where}: dict observations without an 'observation' entry "
                             f"(it has {', '.join(obs)})")
        obs = obs["observation"]
    obs = np.asarray(obs)
    if obs.ndim != 2 or obs.shape[1] != spec.obs_dim:
        raise MtirlError(f"{where}: observations have shape {obs.shape[1:]}, suite {spec.name} "
                         f"has {spec.obs_dim} numbers")
    if not np.isfinite(obs).all():
        raise MtirlError(f"{where}: observations hold NaN or infinity")
    actions = np.asarray(ep.actions)
    if spec.discrete:
        if actions.ndim != 1 or not np.issubdtype(actions.dtype, np.integer):
            raise MtirlError(f"{where}: actions are {actions.dtype} {actions.shape[1:]}; suite "
                             f"{spec.name} has discrete actions (integer indices)")
        if (actions < 0).any() or (actions >= spec.action_dim).any():
            raise MtirlError(f"{where}: actions outside 0..{spec.action_dim - 1}")
    elif actions.ndim != 2 or actions.shape[1] != spec.action_dim:
        raise MtirlError(f"{where}: actions have shape {actions.shape[1:]}, suite {spec.name} "
                         f"has {spec.action_dim} numbers")
    elif not np.isfinite(actions).all():
        raise MtirlError(f"{where}: actions hold NaN or infinity")
    n = len(actions)
    infos = ep.infos or {}
    reached = np.asarray(infos["success"], dtype=bool).reshape(-1) if "success" in infos else None
    steps = min(n, spec.horizon, cut if cut is not None else n)
    if cut is not None and steps == cut:  # cut where the goal moved, which it does when reached
        terminated = bool(reached[steps]) if reached is not None else True
    else:  # the environment's own end, or the horizon (then truncated)
        terminated = steps == n and bool(np.asarray(ep.terminations, dtype=bool)[n - 1])
    ctx = np.asarray(infos["context"], dtype=np.float32) if "context" in infos else None
    return {"obs": obs[:steps + 1].astype(np.float32), "actions": actions[:steps],
            "rewards": np.asarray(ep.rewards, dtype=np.float32)[:steps], "task": task,
            "terminated": terminated,
            "success": bool(reached[:steps + 1].any()) if reached is not None else terminated,
            "context": ctx[0] if ctx is not None and ctx.ndim == 2
            and ctx.shape[1] == spec.n_tasks else None}


def _stack(cols: list[dict[str, Any]], spec: Any, terminal: str) -> Trajectories:
    """Pad the episodes to the horizon as :func:`mtirl.rollout.collect` pads those it runs."""
    horizon, n = spec.horizon, len(cols)
    out = Trajectories.zeros(horizon, n, spec.obs_dim, None if spec.discrete else spec.action_dim,
                             spec.context_dim)
    obs, actions, valid, absorbing = out.obs, out.actions, out.valid, out.absorbing
    done, reward, success, length = out.done, out.reward, out.success, out.length
    task, context = out.task, out.context
    for i, c in enumerate(cols):
        steps = len(c["actions"])
        o = torch.as_tensor(c["obs"])
        obs[:steps, i] = o[:steps]
        actions[:steps, i] = torch.as_tensor(c["actions"]).to(actions.dtype)
        valid[:steps, i] = True
        reward[:steps, i] = torch.as_tensor(c["rewards"])
        length[i], task[i], success[i] = steps, c["task"], c["success"]
        context[i] = (torch.as_tensor(c["context"]) if c["context"] is not None
                      else spec.contexts(torch.tensor([c["task"]]))[0])
        if not c["terminated"]:
            obs[steps, i] = o[steps]  # truncated, or at the horizon: bootstrapped from here
        elif terminal == "absorbing":
            absorbing[steps:, i] = True
            valid[steps:, i] = True
        elif terminal == "none":
            done[steps - 1, i] = True
        elif steps < horizon:  # goal_row: one more (goal state, action 0) row
            obs[steps, i] = o[steps]
            valid[steps, i] = True
            done[steps, i] = True
        else:  # goal_row on the last step: no room for the row
            done[horizon - 1, i] = True
    return out
