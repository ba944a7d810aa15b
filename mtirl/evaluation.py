"""Evaluation: greedy and sampled rollouts per task, and the evaluators the loop runs after each
update (Stable-Baselines3's callbacks, in one small interface).

An :class:`Evaluator` has one method, ``on_iteration(state, algo, sink) -> metrics``: it reads
the :class:`~mtirl.state.LoopState` (``state.iteration`` is the iteration just updated), may
update it, may send media to the sink, and returns metrics for the iteration's row. The loop
calls every evaluator of :func:`evaluators` in order; a suite or an algorithm adds its own with
its ``evaluators(setup)`` method. The built-ins, in order:

- :class:`RolloutEvaluation`: every ``eval_every`` iterations and at the end, ``eval_trials``
  greedy and sampled episodes per task (success, true return, the suite's episode metrics), one
  greedy episode from every start where the suite lists them, the rollout paths for the scene;
- :class:`SuccessBar`: the first evaluation with every task at ``success_bar``, and the first
  streak of ``bar_hold`` such evaluations in a row;
- :class:`ValueMaps`: V(s, c) per task over the suite's lattice (algorithms with ``has_value``);
- :class:`RenderedEpisodes`: a rendered greedy episode per task (suites with ``can_render``);
- :class:`mtirl.reward_metrics.RewardRecovery`: at every evaluation, how well the learned reward
  matches the true one and whether it solves the task, also on changed dynamics (algorithms
  with ``learns_reward``, suites with a :meth:`~mtirl.api.Suite.tabular` MDP).

Latent-code methods are evaluated with every code on every task; each task is reported under
the code of the best one-to-one code-to-task assignment (Hungarian algorithm,
``scipy.optimize.linear_sum_assignment``, maximising the summed success).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from mtirl.api import Algorithm, Policy, Suite, TaskSpec
from mtirl.eval_setup import EvalSetup, Evaluator, due, task_context
from mtirl.rollout import collect
from mtirl.sinks import Sink
from mtirl.state import LoopState

__all__ = ["EvalSetup", "Evaluator", "due", "task_context"]  # defined in mtirl.eval_setup


@dataclass
class Evaluation:
    metrics: dict[str, float]
    task: np.ndarray
    """int [N] task of each greedy evaluation episode (for drawing)."""
    positions: np.ndarray | None
    """float [T+1, N, 2 or 3] positions along each greedy episode (None without info["position"])."""
    length: np.ndarray
    success: np.ndarray
    assignment: list[int] | None = None
    """For latent-code methods: the code assigned to each task."""


def _evaluate_contexts(suite: Suite, policy: Policy, context_fn, env, all_env, all_options,
                       terminal: str, generator: torch.Generator, seed: int,
                       tasks: tuple[TaskSpec, ...] | None = None):
    """Greedy and sampled episodes under the contexts context_fn(task) gives, reported for
    `tasks` (default: the suite's training tasks)."""
    spec = suite.spec
    tasks = spec.tasks if tasks is None else tasks
    task = torch.as_tensor(np.asarray(env.task_ids), dtype=torch.int64)
    metrics: dict[str, float] = {}
    steps: list[np.ndarray] = []
    for deterministic, suffix in ((True, ""), (False, "_sampled")):
        batch = collect(env, policy, context_fn(task), horizon=spec.horizon, terminal=terminal,
                        deterministic=deterministic, generator=generator, seed=seed,
                        positions=steps if deterministic else None)
        for t in tasks:
            mask = batch.task == t.index
            metrics[f"eval/{t.name}/success{suffix}"] = batch.success[mask].float().mean().item()
            metrics[f"eval/{t.name}/return{suffix}"] = batch.reward[:, mask].sum(0).mean().item()
        if deterministic:
            greedy, positions = batch, (np.stack(steps) if steps else None)
            extra = suite.episode_metrics(positions, batch.length.numpy(), batch.task.numpy())
            for name, values in extra.items():
                for t in tasks:
                    mask = batch.task.numpy() == t.index
                    metrics[f"eval/{t.name}/{name}"] = float(np.mean(values[mask]))
    if all_env is not None:
        task_all = torch.as_tensor(np.asarray(all_env.task_ids), dtype=torch.int64)
        batch = collect(all_env, policy, context_fn(task_all), horizon=spec.horizon,
                        terminal=terminal, deterministic=True, generator=generator,
                        options=all_options)
        for t in tasks:
            mask = batch.task == t.index
            metrics[f"eval/{t.name}/success_all_starts"] = batch.success[mask].float().mean().item()
    return metrics, greedy, positions


def _optimum(score: np.ndarray) -> float:
    if score.shape[1] == 0:
        return 0.0
    from scipy.optimize import linear_sum_assignment  # (0.5-1 s to import: only when codes are matched)

    rows, cols = linear_sum_assignment(score, maximize=True)
    return float(score[rows, cols].sum())


def best_assignment(score: np.ndarray, tol: float = 1e-9) -> list[int]:
    """The one-to-one assignment of codes to tasks maximising the summed score.

    `score` is [K codes, n tasks] with K >= n; returns the code of each task. The optimum comes
    from the Hungarian algorithm (O(K^3)) instead of the K!/(K-n)! orderings of an exhaustive
    search. Among optimal assignments the lexicographically first is returned (task 0 gets the
    lowest code it can have, then task 1, ...), the one an exhaustive search in
    ``itertools.permutations`` order finds, so that ties resolve the same way every time.
    """
    score = np.asarray(score, dtype=np.float64)
    if score.ndim != 2 or score.shape[0] < score.shape[1]:
        raise ValueError(f"need a [codes, tasks] score with codes >= tasks, got {score.shape}")
    n_codes, n_tasks = score.shape
    best = _optimum(score)
    chosen: list[int] = []
    fixed = 0.0
    for t in range(n_tasks):
        for k in range(n_codes):
            if k in chosen:
                continue
            rest = [c for c in range(n_codes) if c not in chosen and c != k]
            total = fixed + score[k, t] + _optimum(score[np.ix_(rest, range(t + 1, n_tasks))])
            if total >= best - tol:
                chosen.append(k)
                fixed += score[k, t]
                break
    return chosen


def evaluate(suite: Suite, algo: Algorithm, env, all_env, all_options, terminal: str,
             generator: torch.Generator, seed: int) -> Evaluation:
    """Evaluate from random starts (and every start, when finite), greedy and sampled.

    For latent-code methods every code runs on every task, from the same starts, and each task
    is reported under the code of the best one-to-one assignment (by success from every start
    when available, else from the random starts).
    """
    names = [t.name for t in suite.spec.tasks]
    if algo.n_codes is None:
        m, greedy, pos = _evaluate_contexts(suite, algo.policy(), algo.context, env, all_env,
                                            all_options, terminal, generator, seed)
        return Evaluation(m, greedy.task.numpy(), pos, greedy.length.numpy(), greedy.success.numpy())
    per_code = [
        _evaluate_contexts(suite, algo.policy(),
                           lambda task, k=k: algo.code_context(torch.full_like(task, k)),
                           env, all_env, all_options, terminal, generator, seed)
        for k in range(algo.n_codes)]
    key = "success_all_starts" if all_env is not None else "success"
    score = np.array([[per_code[k][0][f"eval/{n}/{key}"] for n in names]
                      for k in range(algo.n_codes)])
    best = best_assignment(score)
    metrics: dict[str, float] = {}
    task = per_code[0][1].task.numpy()
    positions = per_code[0][2].copy() if per_code[0][2] is not None else None
    length = per_code[0][1].length.numpy().copy()
    success = per_code[0][1].success.numpy().copy()
    for t, n, k in zip(suite.spec.tasks, names, best):
        m, greedy, pos = per_code[k]
        metrics |= {key_: v for key_, v in m.items() if key_.startswith(f"eval/{n}/")}
        metrics[f"eval/{n}/code"] = float(k)
        slots = task == t.index
        if positions is not None:
            positions[:, slots] = pos[:, slots]
        length[slots] = greedy.length.numpy()[slots]
        success[slots] = greedy.success.numpy()[slots]
    return Evaluation(metrics, task, positions, length, success, best)


class RolloutEvaluation:
    """Greedy and sampled evaluation episodes per task, every ``eval_every`` iterations.

    Owns its evaluation environments: ``eval_trials`` random starts per task and, where the suite
    lists them, one episode from every start state (``eval/<task>/success_all_starts``).
    """

    def __init__(self, setup: EvalSetup) -> None:
        self.setup = setup
        suite, run = setup.suite, setup.run
        self.env = suite.make_env(run.eval_trials, setup.seed + 1_000_003)
        starts = suite.reset_options_all_starts() if run.eval_all_starts else None
        self.all_env = suite.make_env(starts[0], 0) if starts else None
        self.all_options = starts[1] if starts else None

    def on_iteration(self, state: LoopState, algo: Algorithm, sink: Sink) -> dict[str, float]:
        setup, it = self.setup, state.iteration
        if not setup.due(setup.run.eval_every, it):
            return {}
        ev = evaluate(setup.suite, algo, self.env, self.all_env, self.all_options,
                      setup.run.terminal, setup.generator, seed=setup.eval_seed + it)
        state.final_eval = ev.metrics
        state.last_eval_iteration = it
        state.assignment = ev.assignment
        if ev.positions is not None:
            sink.rollouts(it, ev.task, ev.positions, ev.length, ev.success)
        return ev.metrics

    def close(self) -> None:
        for env in (self.env, self.all_env):
            if env is not None:
                env.close()


class HeldOutEvaluation:
    """The held-out tasks of a descriptor suite (:attr:`~mtirl.api.SuiteSpec.held_out`), evaluated
    as the training tasks are, at the same iterations: ``eval_trials`` greedy and sampled
    episodes each, under each task's own descriptor as c, reported as ``eval/<task>/...``. They
    are not part of the success bar. Its sampled actions come from a generator of its own,
    seeded per iteration, so that the training tasks' evaluation draws the same whether or not a
    suite has held-out tasks (and a resumed run draws the same)."""

    def __init__(self, setup: EvalSetup) -> None:
        self.setup = setup
        self.env = setup.suite.make_held_out_env(setup.run.eval_trials, setup.seed + 2_000_003)
        if self.env is None:
            raise ValueError(f"suite {setup.suite.spec.name} names held-out tasks but its "
                             "make_held_out_env gives no environment")

    def on_iteration(self, state: LoopState, algo: Algorithm, sink: Sink) -> dict[str, float]:
        setup, it = self.setup, state.iteration
        if not setup.due(setup.run.eval_every, it):
            return {}
        seed = setup.eval_seed + it
        metrics, _, _ = _evaluate_contexts(
            setup.suite, algo.policy(), algo.context, self.env, None, None, setup.run.terminal,
            torch.Generator().manual_seed(seed + 7_919), seed, tasks=setup.suite.spec.held_out)
        state.final_eval = {**(state.final_eval or {}), **metrics}
        return metrics

    def close(self) -> None:
        self.env.close()


class SuccessBar:
    """Tracks when every task first reaches ``success_bar`` and first holds it ``bar_hold``
    evaluations in a row (``state.first_bar``, ``state.bar_held``); adds no metrics."""

    def __init__(self, setup: EvalSetup) -> None:
        self.setup = setup

    def on_iteration(self, state: LoopState, algo: Algorithm, sink: Sink) -> dict[str, float]:
        if state.last_eval_iteration != state.iteration:
            return {}
        run = self.setup.run
        point = {"iteration": state.iteration, "env_steps": state.env_steps,
                 "wall_time": self.setup.clock()}
        if at_bar(state.final_eval, [t.name for t in self.setup.suite.spec.tasks], run.success_bar):
            state.first_bar = state.first_bar or point
            state.streak = state.streak + [point]
            if state.bar_held is None and len(state.streak) >= run.bar_hold:
                state.bar_held = state.streak[0]
        else:
            state.streak = []
        return {}


BAR_TOLERANCE = 1e-6
"""Successes are fractions computed in float32 (38/40 is 0.94999999), so a bar is reached within
this much of it: 38/40 reaches a bar of 0.95."""


def reaches(success: float, bar: float) -> bool:
    """Whether a success fraction is at the bar (up to float32 rounding)."""
    return success >= bar - BAR_TOLERANCE


def at_bar(metrics: dict[str, float], names: list[str], bar: float) -> bool:
    """Every task's greedy success is at least `bar`."""
    return all(reaches(metrics.get(f"eval/{n}/success", -1.0), bar) for n in names)


class ValueMaps:
    """V(s, c) per task over the suite's 2-D lattice, every ``value_map_every`` iterations."""

    def __init__(self, setup: EvalSetup) -> None:
        self.setup = setup
        self.lattice = setup.suite.value_map()

    def on_iteration(self, state: LoopState, algo: Algorithm, sink: Sink) -> dict[str, float]:
        setup = self.setup
        if self.lattice is None or not setup.due(setup.run.value_map_every, state.iteration):
            return {}
        obs = torch.as_tensor(self.lattice.obs)
        maps = {t.name: algo.value(obs, task_context(algo, t.index, len(obs),
                                                     state.assignment)).numpy()
                for t in setup.suite.spec.tasks}
        sink.value_maps(state.iteration, maps, self.lattice.mask)
        return {}


class RenderedEpisodes:
    """A rendered greedy episode per task, every ``render_every`` iterations."""

    def __init__(self, setup: EvalSetup) -> None:
        self.setup = setup

    def on_iteration(self, state: LoopState, algo: Algorithm, sink: Sink) -> dict[str, float]:
        setup, it = self.setup, state.iteration
        if not setup.due(setup.run.render_every, it):
            return {}
        for t in setup.suite.spec.tasks:
            frames = setup.suite.render(algo.policy(), task_context(algo, t.index, 1, state.assignment),
                                        t.index, seed=setup.eval_seed + it)
            if frames is not None:
                sink.frames(it, t.name, frames)
        return {}


def evaluators(setup: EvalSetup, algo: Algorithm) -> list[Evaluator]:
    """The run's evaluators in the order they run: the built-ins that apply (by the declared
    capabilities), then the suite's own, then the algorithm's own."""
    out: list[Evaluator] = [RolloutEvaluation(setup)]
    if setup.suite.spec.held_out:
        out.append(HeldOutEvaluation(setup))
    out.append(SuccessBar(setup))
    if algo.has_value and setup.suite.value_map() is not None:
        out.append(ValueMaps(setup))
    if setup.suite.can_render:
        out.append(RenderedEpisodes(setup))
    table = setup.suite.tabular() if algo.learns_reward and setup.suite.spec.discrete else None
    if table is not None:
        from mtirl.reward_metrics import RewardRecovery

        out.append(RewardRecovery(setup, table))
    return out + list(setup.suite.evaluators(setup)) + list(algo.evaluators(setup))


def close_all(items: list[Evaluator]) -> None:
    """Close every evaluator that holds resources (a ``close`` method)."""
    for ev in items:
        close = getattr(ev, "close", None)
        if close is not None:
            close()
