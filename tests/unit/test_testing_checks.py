"""The conformance checks name the real fault: non-finite metrics, float64 observations, pinned
starts that are not pinned, and info["position"] only where a scene needs it."""

import itertools
from typing import Any

import gymnasium as gym
import numpy as np
from mtirl_plugins.bc import BC
from mtirl_tasks.grid2 import Grid2, GridVectorEnv

from mtirl.testing import check_algorithm, check_suite


def _by_name(results) -> dict[str, Any]:
    return {c.name: c for c in results}


def _check(results, prefix: str):
    (match,) = [c for c in results if c.name.startswith(prefix)]
    return match


# -- A1: NaN is reported as NaN, not as non-determinism ---------------------------------------

class NaNBC(BC):
    """Deterministic, but its loss is NaN."""

    def update(self, expert, generated):
        super().update(expert, generated)
        return {"bc/loss": float("nan"), "gen/entropy": 1.0}


def test_nan_metrics_are_named_as_the_cause_not_as_non_determinism():
    results = check_algorithm(NaNBC, iterations=2, raise_on_failure=False)
    assert _check(results, "update returns").detail == (
        "AssertionError: update 1 of 2 returned non-finite metrics: bc/loss=nan")
    for prefix in ("construction with the same seed", "state_dict survives"):
        check = _check(results, prefix)
        assert not check.ok
        assert check.detail == "AssertionError: update returned non-finite metrics: bc/loss=nan"
    assert not any("differ" in c.detail for c in results)


class CountingBC(BC):
    """Finite but non-deterministic: every update reports a new number."""

    counter = itertools.count()

    def update(self, expert, generated):
        super().update(expert, generated)
        return {"bc/loss": float(next(self.counter)), "gen/entropy": 1.0}


def test_finite_metrics_that_differ_still_fail_as_non_determinism():
    results = check_algorithm(CountingBC, iterations=1, raise_on_failure=False)
    assert _check(results, "update returns").ok
    assert _check(results, "construction with the same seed").detail == (
        "AssertionError: two instances built with the same seed gave different metrics")
    assert _check(results, "state_dict survives").detail == (
        "AssertionError: after load_state_dict the copy's next update differs from the original's")


# -- A2: float64 observations ----------------------------------------------------------------

class Float64Env(GridVectorEnv):
    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.single_observation_space = gym.spaces.Box(0.0, 1.0, (121,), np.float64)

    def reset(self, **kw):
        obs, info = super().reset(**kw)
        return obs.astype(np.float64), info

    def step(self, actions):
        obs, r, term, trunc, info = super().step(actions)
        return obs.astype(np.float64), r, term, trunc, info


class Float64Grid(Grid2):
    def __init__(self, config=None) -> None:
        super().__init__(config)
        self.spec = type(self.spec)(self.spec.name, self.spec.tasks,
                                    gym.spaces.Box(0.0, 1.0, (121,), np.float64),
                                    self.spec.action_space, self.spec.horizon)

    def make_env(self, envs_per_task, seed):
        return Float64Env(np.repeat(np.arange(2), envs_per_task), self.config.horizon, seed,
                          self.config.encoding)


def test_float64_suite_fails_naming_the_dtype_and_the_float32_requirement():
    results = check_suite(Float64Grid, raise_on_failure=False)
    assert _check(results, "spec.observation_space").detail == (
        "AssertionError: spec.observation_space.dtype is float64, expected float32 "
        "(mtirl requires float32 observations)")
    assert _check(results, "vector env follows").detail == (
        "AssertionError: reset obs dtype float64, expected float32 "
        "(mtirl requires float32 observations)")


# -- A3: reset_options_all_starts ------------------------------------------------------------

class Unpinned(Grid2):
    """Claims all starts but gives options the env ignores: starts stay random."""

    def reset_options_all_starts(self):
        return 108, {}


class Missized(Grid2):
    """Gives every start but says there are fewer per task than there are."""

    def reset_options_all_starts(self):
        k, options = super().reset_options_all_starts()
        return k - 1, options


class NoAllStarts(Grid2):
    def reset_options_all_starts(self):
        return None


ALL_STARTS = "reset_options_all_starts pins every start, the same each reset"


def test_all_starts_check_passes_for_grid2_and_when_not_provided():
    ok = _by_name(check_suite(Grid2))[ALL_STARTS]
    assert ok.ok and ok.detail == "108 starts per task"
    none = _by_name(check_suite(NoAllStarts))[ALL_STARTS]
    assert none.ok and none.detail == "not provided"


def test_all_starts_check_catches_unpinned_and_missized_options():
    unpinned = _by_name(check_suite(Unpinned, raise_on_failure=False))[ALL_STARTS]
    assert unpinned.detail == (
        "AssertionError: two resets with the all-starts options gave different observations")
    missized = _by_name(check_suite(Missized, raise_on_failure=False))[ALL_STARTS]
    assert missized.detail == "ValueError: start_cells has shape (216, 2), expected (214, 2)"


# -- A4: info["position"] is required only with a scene --------------------------------------

class NoPositionEnv(GridVectorEnv):
    def _info(self):
        return {"success": self.reached.copy()}


class FlatPositionEnv(GridVectorEnv):
    def _info(self):
        return {"success": self.reached.copy(), "position": self.pos[:, 0].astype(np.float32)}


def _grid(env_cls, with_scene: bool):
    class G(Grid2):
        def make_env(self, envs_per_task, seed):
            return env_cls(np.repeat(np.arange(2), envs_per_task), self.config.horizon, seed,
                           self.config.encoding)

        def scene(self):
            return super().scene() if with_scene else None

    return G


ENV_API = "vector env follows the gymnasium API (spaces, shapes, dtypes, info keys)"


def test_position_is_optional_without_a_scene():
    results = check_suite(_grid(NoPositionEnv, with_scene=False))  # raises if any check fails
    assert _by_name(results)[ENV_API].detail == "6 envs"


def test_position_is_required_with_a_scene():
    check = _by_name(check_suite(_grid(NoPositionEnv, with_scene=True), raise_on_failure=False))[ENV_API]
    assert check.detail == "AssertionError: info['position'] is required when scene() is not None"


def test_position_given_without_a_scene_must_still_be_n_by_2_or_3():
    check = _by_name(check_suite(_grid(FlatPositionEnv, with_scene=False),
                                 raise_on_failure=False))[ENV_API]
    assert check.detail == ("AssertionError: info['position'] has shape (6,), expected (6, 2) "
                            "or (6, 3)")
