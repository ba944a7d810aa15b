"""Conformance checks for plugin authors, usable from pytest or ``mtirl check NAME``.

    from mtirl.testing import check_algorithm, check_suite

    def test_my_suite():
        check_suite(MySuite)              # raises ConformanceError naming every failed check

    def test_my_algorithm():
        check_algorithm(MyAlgorithm)      # on grid2 by default; suite=MySuite to choose

    def test_my_sink():
        check_sink("my-sink")             # a registered sink name: it also runs in real runs

Each function returns the list of :class:`Check` results when every check passes.
"""

from __future__ import annotations

import dataclasses
import io
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from mtirl import registry
from mtirl.api import Algorithm, AlgorithmContext, Policy, Suite, SuiteSpec, Trajectories
from mtirl.errors import MtirlError
from mtirl.rollout import collect


class ConformanceError(MtirlError, AssertionError):
    """One or more conformance checks failed; the message lists each with its reason."""


@dataclass(frozen=True)
class Check:
    name: str
    ok: bool
    detail: str = ""


class _Checks:
    def __init__(self, what: str) -> None:
        self.what = what
        self.results: list[Check] = []

    def run(self, name: str, fn: Callable[[], str | None]) -> Any:
        try:
            detail = fn() or ""
            self.results.append(Check(name, True, detail))
        except Exception as exc:  # a check reports, it never crashes the checker
            self.results.append(Check(name, False, f"{type(exc).__name__}: {exc}"))

    def finish(self, raise_on_failure: bool) -> list[Check]:
        failed = [c for c in self.results if not c.ok]
        if failed and raise_on_failure:
            lines = "\n".join(f"  - {c.name}: {c.detail}" for c in failed)
            raise ConformanceError(f"{self.what} fails {len(failed)} of {len(self.results)} "
                                   f"conformance checks:\n{lines}")
        return self.results


def _require(cond: bool, message: str) -> None:
    if not cond:
        raise AssertionError(message)


def _non_finite(metrics: Any) -> str:
    """``"disc/loss=nan, gen/kl=inf"`` for the NaN or infinite numbers in `metrics`, else ``""``."""
    if not isinstance(metrics, dict):
        return ""
    return ", ".join(f"{k}={v}" for k, v in metrics.items()
                     if isinstance(v, int | float) and not isinstance(v, bool) and not math.isfinite(v))


def _same_metrics(a: Any, b: Any) -> bool:
    """Equality in which NaN equals NaN, so a NaN is never mistaken for non-determinism."""
    if not (isinstance(a, dict) and isinstance(b, dict)) or a.keys() != b.keys():
        return a == b
    for k, x in a.items():
        y = b[k]
        both_nan = (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y))
        if not both_nan and x != y:
            return False
    return True


def _compare_updates(a: Any, b: Any, differ: str) -> None:
    """Require two updates' metrics to agree; a non-finite metric is reported as the cause."""
    bad = _non_finite(a) or _non_finite(b)
    _require(not bad, f"update returned non-finite metrics: {bad}")
    _require(_same_metrics(a, b), differ)


def _require_float32(dtype: Any, what: str) -> None:
    _require(np.dtype(dtype) == np.float32,
             f"{what} {np.dtype(dtype)}, expected float32 (mtirl requires float32 observations)")


def _resolve(kind: str, obj: Any) -> Any:
    return registry.load(kind, obj) if isinstance(obj, str) else obj


def expert_rollouts(suite: Suite, envs_per_task: int, seed: int) -> Any:
    """:class:`mtirl.api.Trajectories` of the suite's expert, greedy, `envs_per_task` episodes
    per task from `make_env(envs_per_task, seed)` (absorbing terminal mode); the env is closed."""
    env = suite.make_env(envs_per_task, seed)
    try:
        task = torch.as_tensor(np.asarray(env.task_ids), dtype=torch.int64)
        ctx = suite.spec.contexts(task)
        return collect(env, suite.expert(), ctx, horizon=suite.spec.horizon, terminal="absorbing",
                       deterministic=True, generator=None, seed=seed)
    finally:
        env.close()


def check_suite(suite: type[Suite] | str, *, envs_per_task: int = 3, seed: int = 0,
                min_expert_success: float = 0.9, raise_on_failure: bool = True) -> list[Check]:
    """Spec, spaces, shapes and dtypes, seeding, vector-env behaviour and expert success."""
    cls = _resolve("suite", suite)
    checks = _Checks(f"suite {getattr(cls, '__name__', cls)}")
    state: dict[str, Any] = {}

    def build() -> str:
        _require(hasattr(cls, "Config") and dataclasses.is_dataclass(cls.Config),
                 "Suite.Config must be a dataclass")
        s = cls(cls.Config())
        _require(isinstance(s.spec, SuiteSpec), f"spec is {type(s.spec).__name__}, not SuiteSpec")
        state["suite"] = s
        return f"{s.spec.n_tasks} tasks, horizon {s.spec.horizon}"

    checks.run("builds from its default Config and has a SuiteSpec", build)
    if "suite" not in state:
        return checks.finish(raise_on_failure)
    s: Suite = state["suite"]
    spec = s.spec
    try:  # the runner draws rollouts from info["position"], so only a suite with a scene needs it
        needs_position = s.scene() is not None
    except Exception:  # reported by the scene check below
        needs_position = False

    def obs_space() -> str:
        _require(isinstance(spec.observation_space, gym.spaces.Box),
                 f"spec.observation_space is {type(spec.observation_space).__name__}, not a Box")
        _require_float32(spec.observation_space.dtype, "spec.observation_space.dtype is")
        return f"Box{spec.observation_space.shape}"

    checks.run("spec.observation_space is a float32 Box", obs_space)

    def env_api() -> str:
        env = s.make_env(envs_per_task, seed)
        n = spec.n_tasks * envs_per_task
        _require(isinstance(env, gym.vector.VectorEnv), "make_env must return a gymnasium VectorEnv")
        _require(env.num_envs == n, f"num_envs is {env.num_envs}, expected {n}")
        _require(env.metadata.get("autoreset_mode") == gym.vector.AutoresetMode.DISABLED,
                 "metadata['autoreset_mode'] must be AutoresetMode.DISABLED")
        ids = np.asarray(env.task_ids)
        _require(ids.shape == (n,) and set(ids.tolist()) == set(range(spec.n_tasks)),
                 f"task_ids must hold every task index, got {sorted(set(ids.tolist()))}")
        _require(env.single_observation_space == spec.observation_space,
                 "the env's single_observation_space differs from spec.observation_space")
        _require(env.single_action_space == spec.action_space,
                 "the env's single_action_space differs from spec.action_space")
        obs, info = env.reset(seed=seed)
        _require(np.shape(obs) == (n, spec.obs_dim), f"reset obs shape {np.shape(obs)}, "
                 f"expected {(n, spec.obs_dim)}")
        _require_float32(np.asarray(obs).dtype, "reset obs dtype")
        _info_keys(info, n, needs_position)
        actions = np.stack([env.single_action_space.sample() for _ in range(n)])
        obs2, r, term, trunc, info2 = env.step(actions)
        _require(np.shape(obs2) == (n, spec.obs_dim), f"step obs shape {np.shape(obs2)}")
        _require_float32(np.asarray(obs2).dtype, "step obs dtype")
        _info_keys(info2, n, needs_position)
        for label, arr in (("reward", r), ("terminated", term), ("truncated", trunc)):
            _require(np.shape(arr) == (n,), f"{label} shape {np.shape(arr)}, expected ({n},)")
        _require(np.asarray(term).dtype == bool and np.asarray(trunc).dtype == bool,
                 "terminated and truncated must be bool arrays")
        env.close()
        return f"{n} envs"

    checks.run("vector env follows the gymnasium API (spaces, shapes, dtypes, info keys)", env_api)

    def seeding() -> str:
        a, b = s.make_env(envs_per_task, seed), s.make_env(envs_per_task, seed)
        oa, _ = a.reset(seed=seed + 1)
        ob, _ = b.reset(seed=seed + 1)
        _require(np.array_equal(oa, ob), "the same reset seed gave different observations")
        return ""

    checks.run("reset(seed) is deterministic", seeding)

    def episodes_end() -> str:
        env = s.make_env(envs_per_task, seed)
        env.reset(seed=seed)
        n = env.num_envs
        done = np.zeros(n, dtype=bool)
        for _ in range(spec.horizon):
            _, _, term, trunc, _ = env.step(np.stack([env.single_action_space.sample() for _ in range(n)]))
            _require(not (np.asarray(term) & done).any() and not (np.asarray(trunc) & done).any(),
                     "a finished slot reported terminated/truncated again (autoreset must be off)")
            done |= np.asarray(term) | np.asarray(trunc)
        _require(done.all(), f"{int((~done).sum())} episodes were still running after the horizon")
        return ""

    checks.run("every episode ends within the horizon, once", episodes_end)

    def all_starts() -> str:
        pinned = s.reset_options_all_starts()
        if pinned is None:
            return "not provided"
        _require(isinstance(pinned, tuple) and len(pinned) == 2, "reset_options_all_starts must "
                 f"return (envs_per_task, options) or None, got {type(pinned).__name__}")
        k, options = pinned
        _require(isinstance(k, int) and not isinstance(k, bool) and k >= 1,
                 f"envs_per_task must be an int >= 1, got {k!r}")
        _require(isinstance(options, dict), f"options must be a dict, got {type(options).__name__}")
        env = s.make_env(k, 0)
        n = k * spec.n_tasks
        _require(env.num_envs == n, f"make_env({k}, 0) has num_envs {env.num_envs}, expected "
                 f"{k} x {spec.n_tasks} tasks = {n}")
        # the runner resets with its own seed; pinned starts must not depend on it
        first, _ = env.reset(seed=seed, options=options)
        second, _ = env.reset(seed=seed + 1, options=options)
        env.close()
        _require(np.shape(first) == (n, spec.obs_dim),
                 f"reset(options=...) obs shape {np.shape(first)}, expected {(n, spec.obs_dim)}")
        _require(np.array_equal(first, second),
                 "two resets with the all-starts options gave different observations")
        return f"{k} starts per task"

    checks.run("reset_options_all_starts pins every start, the same each reset", all_starts)

    def expert() -> str:
        env = s.make_env(max(envs_per_task, 10), seed)
        task = torch.as_tensor(np.asarray(env.task_ids), dtype=torch.int64)
        ctx = spec.contexts(task)
        batch = collect(env, s.expert(), ctx, horizon=spec.horizon, terminal="absorbing",
                        deterministic=False, generator=torch.Generator().manual_seed(seed), seed=seed)
        rates = [batch.success[batch.task == t.index].float().mean().item() for t in spec.tasks]
        worst = min(rates)
        _require(worst >= min_expert_success, "expert success per task "
                 + ", ".join(f"{t.name} {r:.0%}" for t, r in zip(spec.tasks, rates))
                 + f" is below {min_expert_success:.0%}")
        return ", ".join(f"{t.name} {r:.0%}" for t, r in zip(spec.tasks, rates))

    checks.run("the expert achieves every task", expert)

    def descriptors() -> str:
        if not spec.has_descriptors:
            _require(not spec.held_out, "held-out tasks need descriptors")
            return "one-hot tasks"
        every = spec.tasks + spec.held_out
        ctx = spec.contexts(torch.arange(len(every)))
        _require(ctx.dtype == torch.float32 and ctx.shape == (len(every), spec.context_dim),
                 f"contexts of all {len(every)} tasks: {tuple(ctx.shape)} {ctx.dtype}, expected "
                 f"({len(every)}, {spec.context_dim}) float32")
        _require(bool(torch.isfinite(ctx).all()), "a descriptor holds NaN or infinity")
        _require(len({tuple(r) for r in ctx.tolist()}) == len(every),
                 "two tasks share one descriptor: c could not tell them apart")
        if not spec.held_out:
            return f"{len(every)} tasks, descriptors of {spec.context_dim}; no held-out tasks"
        k = max(envs_per_task, 10)
        env = s.make_held_out_env(k, seed)
        _require(isinstance(env, gym.vector.VectorEnv),
                 "make_held_out_env must return a gymnasium VectorEnv for the held-out tasks")
        ids = np.asarray(getattr(env, "task_ids", []))
        held = {t.index for t in spec.held_out}
        _require(ids.shape == (k * len(held),) and set(ids.tolist()) == held,
                 f"held-out env task_ids {sorted(set(ids.tolist()))}, expected {sorted(held)} "
                 f"x {k}")
        task = torch.as_tensor(ids, dtype=torch.int64)
        batch = collect(env, s.expert(), spec.contexts(task), horizon=spec.horizon,
                        terminal="absorbing", deterministic=False,
                        generator=torch.Generator().manual_seed(seed), seed=seed)
        env.close()
        _require(tuple(batch.obs.shape[-1:]) == (spec.obs_dim,) and batch.obs.dtype == torch.float32,
                 f"held-out observations {tuple(batch.obs.shape)} {batch.obs.dtype}")
        rates = {t.name: batch.success[batch.task == t.index].float().mean().item()
                 for t in spec.held_out}
        worst = min(rates, key=rates.get)
        _require(rates[worst] >= min_expert_success,
                 f"the expert on held-out task {worst}: {rates[worst]:.0%}, below "
                 f"{min_expert_success:.0%}")
        return (f"{len(spec.held_out)} held-out tasks reset and step; the expert given their "
                f"descriptors: worst {worst} {rates[worst]:.0%}")

    checks.run("descriptors name every task; held-out tasks reset, step and are reachable",
               descriptors)

    def extras() -> str:
        vm = s.value_map()
        if vm is not None:
            _require(vm.obs.shape == (vm.mask.size, spec.obs_dim),
                     f"value_map obs shape {vm.obs.shape}, expected ({vm.mask.size}, {spec.obs_dim})")
        scene = s.scene()
        if scene is not None:
            _require(np.shape(scene.targets) == (spec.n_tasks, 2),
                     f"scene.targets shape {np.shape(scene.targets)}, expected ({spec.n_tasks}, 2)")
        return ""

    checks.run("scene and value map agree with the spec", extras)

    def true_rewards() -> str:
        table = s.tabular()
        if table is None:
            return "no tabular MDP"
        return check_true_rewards(s, table)

    checks.run("the tabular true rewards name their tasks (reward measures and controls)",
               true_rewards)

    def table_is_the_env() -> str:
        table = s.tabular()
        if table is None:
            return "no tabular MDP"
        return check_tabular_dynamics(s, table, envs_per_task=max(envs_per_task, 16), seed=seed)

    checks.run("tabular() agrees with the environment on sampled transitions", table_is_the_env)
    return checks.finish(raise_on_failure)


def check_tabular_dynamics(suite: Suite, table: Any = None, *, envs_per_task: int = 16,
                           seed: int = 0) -> str:
    """Step the suite's vector environment with uniformly random actions from its random
    starts for a whole horizon and compare every step with the table: its start state is one
    the task can start in, the successor is ``next_state`` (the absorbing state when the step
    terminates the episode), the reward ``reward`` and ``info["success"]`` ``success``. Raises
    ``AssertionError`` at the first disagreement; returns what was compared."""
    table = suite.tabular() if table is None else table
    spec = suite.spec
    _require(spec.discrete, "a tabular suite needs discrete actions")
    env = suite.make_env(envs_per_task, seed)
    rng = np.random.default_rng(seed)
    absorbing = table.n_states - 1
    compared = 0
    try:
        task = np.asarray(env.task_ids)
        obs, _ = env.reset(seed=seed)
        state = table.index(np.asarray(obs).reshape(len(task), -1))
        _require(bool((table.start[task, state] > 0).all()),
                 "an environment start is a state the table gives no start probability")
        running = np.ones(len(task), dtype=bool)
        for _ in range(spec.horizon):
            actions = rng.integers(spec.action_dim, size=len(task))
            nxt, reward, term, trunc, info = env.step(actions)
            live = np.flatnonzero(running)
            term, trunc = np.asarray(term, dtype=bool), np.asarray(trunc, dtype=bool)
            succ = np.asarray(info["success"], dtype=bool)
            to = np.full(len(task), absorbing)
            keep = live[~term[live]]
            to[keep] = table.index(np.asarray(nxt).reshape(len(task), -1)[keep])
            k, st, a = task[live], state[live], actions[live]
            bad = np.flatnonzero(table.next_state[k, st, a] != to[live])
            if len(bad):
                i = bad[0]
                raise AssertionError(f"task {k[i]}: state {st[i]}, action {a[i]} leads to state "
                                     f"{to[live][i]} in the environment and to "
                                     f"{table.next_state[k[i], st[i], a[i]]} in the table")
            _require(np.allclose(table.reward[k, st, a], np.asarray(reward)[live]),
                     "a step's reward differs between the table and the environment")
            _require(bool((table.success[k, st, a] == succ[live]).all()),
                     "a step's success differs between the table and the environment")
            compared += len(live)
            state = to
            running &= ~(term | trunc)
            if not running.any():
                break
    finally:
        env.close()
    return f"{compared} transitions of {spec.n_tasks * envs_per_task} random episodes"


TRUE_REWARD_MARGIN = 0.3
"""How much worse than a task's own true reward every control must score on each primary
measure (EPIC and DARD distances, shared-dynamics value-iteration success)."""


def check_true_rewards(suite: Suite, table: Any = None, *, gamma: float = 0.95) -> str:
    """A suite's tabular true rewards name their tasks: on every task the task's own true reward
    scores EPIC 0, DARD 0 and value-iteration success 1 on the shared dynamics (each task's own
    where the tasks' dynamics differ beyond where episodes end), and every fixed
    control (a constant, a random reward, another task's true reward) at least
    ``TRUE_REWARD_MARGIN`` worse on each. Raises ``AssertionError`` naming the first miss."""
    from mtirl.reward_metrics import CONTROLS, PRIMARY, reference

    table = suite.tabular() if table is None else table
    ref = reference(suite, None, table, gamma)
    for name in ref.task_names:
        got = {m: ref.controls[f"eval/{name}/{m}__ctl_true"] for m in PRIMARY}
        _require(got["reward_epic"] < 1e-6 and got["reward_dard"] < 1e-6
                 and got["reward_vi_success"] == 1.0,
                 f"task {name}: its own true reward scores {got} (EPIC 0, DARD 0, VI 1 expected)")
        for control in CONTROLS:
            if control == "true" or (control == "other_task" and table.n_tasks < 2):
                continue
            for m in PRIMARY:
                v = ref.controls[f"eval/{name}/{m}__ctl_{control}"]
                worse = (1.0 - v if m == "reward_vi_success" else v) >= TRUE_REWARD_MARGIN
                _require(worse, f"task {name}: the {control} control scores {m} {v:.3f}, not "
                         f"{TRUE_REWARD_MARGIN} worse than the true reward (do the tasks' true "
                         "rewards differ where they matter?)")
    return f"{len(ref.task_names)} tasks against {len(CONTROLS) - 1} controls"


def _info_keys(info: Any, n: int, needs_position: bool) -> None:
    _require(isinstance(info, dict), f"info must be a dict, got {type(info).__name__}")
    _require("success" in info and np.shape(info["success"]) == (n,),
             f"info['success'] must have shape ({n},)")
    if needs_position:
        _require("position" in info, "info['position'] is required when scene() is not None")
    if "position" in info:
        _require(np.shape(info["position"]) in ((n, 2), (n, 3)),
                 f"info['position'] has shape {np.shape(info['position'])}, expected ({n}, 2) "
                 f"or ({n}, 3)")


def check_algorithm(algorithm: type[Algorithm] | str, *, suite: type[Suite] | str = "grid2",
                    iterations: int = 3, seed: int = 0, raise_on_failure: bool = True) -> list[Check]:
    """Construction, finite group/name metrics, valid actions, seeding and a state_dict round trip."""
    from mtirl.demos import make_demos

    cls = _resolve("algorithm", algorithm)
    suite_obj = _resolve("suite", suite)
    suite_obj = suite_obj(suite_obj.Config())
    spec = suite_obj.spec
    checks = _Checks(f"algorithm {getattr(cls, '__name__', cls)}")
    demos = make_demos(suite_obj, 3, seed=seed, terminal="absorbing")
    table = suite_obj.tabular()

    def build(s: int) -> Algorithm:
        _require(hasattr(cls, "Config") and dataclasses.is_dataclass(cls.Config),
                 "Algorithm.Config must be a dataclass")
        _require(cls.Config.__dataclass_params__.frozen, "Config must be frozen")
        return cls(AlgorithmContext(spec, s, iterations + 2, tabular=table), cls.Config())

    def rollouts(algo: Algorithm, s: int) -> Trajectories | None:
        if not algo.uses_rollouts:
            return None
        env = suite_obj.make_env(2, s)
        task = torch.as_tensor(np.asarray(env.task_ids), dtype=torch.int64)
        return collect(env, algo.policy(), algo.context(task), horizon=spec.horizon,
                       terminal="absorbing", deterministic=False,
                       generator=torch.Generator().manual_seed(s), seed=s)

    state: dict[str, Any] = {}

    def construct() -> str:
        state["algo"] = build(seed)
        return ""

    checks.run("builds from its default frozen Config", construct)
    if "algo" not in state:
        return checks.finish(raise_on_failure)
    algo: Algorithm = state["algo"]

    def updates() -> str:
        for i in range(iterations):
            m = algo.update(demos, rollouts(algo, seed))
            _require(isinstance(m, dict) and m, "update must return a non-empty dict")
            for k, v in m.items():
                _require(isinstance(k, str) and ("/" in k or k == "beta"),
                         f"metric {k!r} is not named group/name")
                _require(isinstance(v, int | float) and not isinstance(v, bool),
                         f"metric {k} = {v!r} is not a number")
            bad = _non_finite(m)
            _require(not bad, f"update {i + 1} of {iterations} returned non-finite metrics: {bad}")
        _require(any(k.endswith("loss") for k in m), "no metric named .../loss is reported")
        return f"{len(m)} metrics"

    checks.run("update returns finite group/name metrics, a loss among them", updates)

    def acting() -> str:
        env = suite_obj.make_env(2, seed)
        obs = torch.as_tensor(np.asarray(env.reset(seed=seed)[0]))
        task = torch.as_tensor(np.asarray(env.task_ids), dtype=torch.int64)
        ctx = algo.context(task) if algo.n_codes is None else algo.code_context(task % algo.n_codes)
        pol = algo.policy()
        _require(isinstance(pol, Policy), "policy() must have act(obs, context, deterministic=...)")
        for det in (True, False):
            a = pol.act(obs, ctx, deterministic=det, generator=torch.Generator().manual_seed(0))
            _require(all(env.single_action_space.contains(x) for x in
                         (a.numpy().astype(env.single_action_space.dtype))),
                     f"actions {a.tolist()[:4]}... are outside the action space")
        next_obs, _, term, trunc, _ = env.step(a.numpy().astype(env.single_action_space.dtype))
        env.close()
        next_obs = torch.as_tensor(np.asarray(next_obs))
        done = torch.as_tensor(np.asarray(term) | np.asarray(trunc))
        if algo.learns_reward:
            r = algo.reward(obs, a, next_obs, done, ctx)
            _require(r.shape == (len(obs),) and torch.isfinite(r).all(),
                     f"reward must be finite with shape ({len(obs)},), got {tuple(r.shape)}")
        if algo.has_value:
            v = algo.value(obs, ctx)
            _require(v.shape == (len(obs),) and torch.isfinite(v).all(),
                     f"value must be finite with shape ({len(obs)},), got {tuple(v.shape)}")
        return ""

    checks.run("policy acts inside the action space; reward and value are finite", acting)

    def seeding() -> str:
        a, b = build(seed + 3), build(seed + 3)
        batch = rollouts(a, seed + 4)
        _compare_updates(a.update(demos, batch), b.update(demos, batch),
                         "two instances built with the same seed gave different metrics")
        return ""

    checks.run("construction with the same seed is deterministic", seeding)

    def round_trip() -> str:
        batch = rollouts(algo, seed + 1)
        buf = io.BytesIO()
        torch.save(algo.state_dict(), buf)
        buf.seek(0)
        other = build(seed + 11)
        other.load_state_dict(torch.load(buf, weights_only=True))
        _compare_updates(algo.update(demos, batch), other.update(demos, batch),
                         "after load_state_dict the copy's next update differs from the original's")
        return ""

    checks.run("state_dict survives torch.save/torch.load(weights_only=True) and continues "
               "identically", round_trip)
    return checks.finish(raise_on_failure)


def check_sink(sink: Any, *, suite: str = "grid2", raise_on_failure: bool = True) -> list[Check]:
    """A sink takes every call a run makes (each media kind, metrics, timing, close) and, when it
    is a registered name, rides a real run that is stopped and resumed (built again with
    ``resumed=True``) without changing the run: its ``metrics.jsonl`` equals, byte for byte,
    that of the same run left alone without the sink."""
    import tempfile
    from pathlib import Path

    from mtirl.runner import Interrupted, execute, resolve, run_dir
    from mtirl.sinks import Sink, SinkSetup

    cls = _resolve("sink", sink)
    checks = _Checks(f"sink {sink if isinstance(sink, str) else getattr(cls, '__name__', cls)}")
    suite_obj = _resolve("suite", suite)
    suite_obj = suite_obj(suite_obj.Config())
    spec, scene = suite_obj.spec, suite_obj.scene()

    def every_call() -> str:
        _require(isinstance(cls, type) and issubclass(cls, Sink), "not a subclass of mtirl.plugin.Sink")
        with tempfile.TemporaryDirectory() as tmp:
            for resumed in (False, True):
                setup = SinkSetup(run_dir=Path(tmp), spec=spec, scene=scene, has_values=True,
                                  has_frames=True, run_name=f"check on {spec.name}", config={},
                                  resumed=resumed, segment=1 + resumed, recording_id="check")
                s = cls(setup)
                n, t = 2 * spec.n_tasks, spec.horizon
                for it in range(2):
                    s.rollouts(it, np.repeat(np.arange(spec.n_tasks), 2), np.zeros((t + 1, n, 2)),
                               np.full(n, t), np.zeros(n, dtype=bool))
                    s.value_maps(it, {task.name: np.zeros(16) for task in spec.tasks},
                                 np.ones((4, 4), dtype=bool))
                    s.frames(it, spec.tasks[0].name, np.zeros((2, 8, 8, 3), dtype=np.uint8))
                    s.metrics(it, {"iteration": it, "env_steps": 10 * it, "disc/loss": 0.5})
                    s.timing(it, {"wall_time": 0.1 * it, "collect_s": 0.05})
                s.close()
        return "rollouts, value maps, frames, metrics, timing and close, fresh and resumed"

    checks.run("takes every call a run makes", every_call)

    def in_a_run() -> str:
        if not isinstance(sink, str):
            return "skipped: give the registered name to run it in a real run"
        sets = {"run.envs_per_task": "4", "run.eval_trials": "4", "run.eval_all_starts": "false",
                "run.eval_every": "1", "run.checkpoint_every": "1"}
        with tempfile.TemporaryDirectory() as tmp:
            alone = resolve("sgail", suite, 0, sets | {"run.sinks": ""}, iterations=3)
            with_sink = resolve("sgail", suite, 0, sets | {"run.sinks": sink}, iterations=3)
            execute(alone, Path(tmp) / "alone")

            def stop_at_1(it: int, row: Any) -> None:
                if it == 1:
                    raise KeyboardInterrupt  # as Ctrl-C: after the checkpoint of iteration 1

            try:
                execute(with_sink, Path(tmp) / "sink", progress=stop_at_1)
                raise AssertionError("the run was not stopped")
            except Interrupted:
                pass
            execute(with_sink, Path(tmp) / "sink", resume=True)
            a = (run_dir(Path(tmp) / "alone", alone) / "metrics.jsonl").read_bytes()
            b = (run_dir(Path(tmp) / "sink", with_sink) / "metrics.jsonl").read_bytes()
            _require(a == b, "metrics.jsonl of the run with the sink, stopped and resumed, "
                     "differs from the run without it")
        return f"sgail on {suite}: 3 iterations, stopped after 1 and resumed; metrics unchanged"

    checks.run("rides a real run through a stop and a resume without changing it", in_a_run)
    return checks.finish(raise_on_failure)


def check_beats_controls(report: dict[str, float], tasks: list[str], margin: float = 0.1) -> None:
    """A learned reward's primary measures (a :func:`mtirl.reward_metrics.measure` report) are
    each at least `margin` better than every fixed control's on every task in `tasks`. Raises
    ``AssertionError`` naming the first miss."""
    from mtirl.reward_metrics import CONTROLS, PRIMARY

    for name in tasks:
        for m in PRIMARY:
            got = report[f"eval/{name}/{m}"]
            for control in CONTROLS:
                if control == "true":
                    continue
                ctl = report[f"eval/{name}/{m}__ctl_{control}"]
                better = got - ctl if m == "reward_vi_success" else ctl - got
                _require(better >= margin, f"{name} {m}: {got:.3f} against the {control} "
                         f"control's {ctl:.3f}")

