"""The conformance checks over every registered plugin, and a broken plugin that must fail them."""

import dataclasses
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pytest
import torch
from mtirl_plugins.sgail import SGAIL
from mtirl_tasks.grid2 import Grid2, GridVectorEnv

from mtirl import registry
from mtirl.testing import ConformanceError, check_algorithm, check_suite


@pytest.mark.parametrize("name", sorted(registry.entries("suite")))
def test_every_registered_suite_conforms(name):
    results = check_suite(name)
    assert all(c.ok for c in results) and len(results) >= 5


@pytest.mark.parametrize("name", sorted(registry.entries("algorithm")))
def test_every_registered_algorithm_conforms(name):
    results = check_algorithm(name)
    assert all(c.ok for c in results) and len(results) >= 5


class LeakyEnv(GridVectorEnv):
    """Broken on purpose: float64 observations, and episodes never truncate at the horizon."""

    def reset(self, **kw):
        obs, info = super().reset(**kw)
        return obs.astype(np.float64), info

    def step(self, actions):
        self.t[:] = 0  # the clock never advances
        obs, r, term, trunc, info = super().step(actions)
        return obs.astype(np.float64), r, term, trunc, info


class LostGrid(Grid2):
    """Broken on purpose: an expert that always moves +x."""

    def expert(self):
        class Lost:
            def act(self, obs, context, *, deterministic, generator=None):
                return torch.zeros(obs.shape[0], dtype=torch.int64)
        return Lost()


class BrokenGrid(LostGrid):
    def make_env(self, envs_per_task, seed):
        return LeakyEnv(np.repeat(np.arange(2), envs_per_task), self.config.horizon, seed,
                        self.config.encoding)


def test_broken_suite_fails_with_messages_that_name_the_fault():
    with pytest.raises(ConformanceError) as info:
        check_suite(BrokenGrid)
    msg = str(info.value)
    assert "obs dtype float64, expected float32" in msg
    assert "episodes were still running after the horizon" in msg
    # the rollout collector (what `mtirl run` uses too) refuses float64 observations
    assert "returned float64 observations from reset(); mtirl needs float32" in msg
    with pytest.raises(ConformanceError) as info:
        check_suite(LostGrid)
    assert "expert success per task" in str(info.value) and "is below 90%" in str(info.value)


@dataclass
class LooseConfig:  # not frozen
    pass


class BrokenAlgorithm(SGAIL):
    """Broken on purpose: reports a metric without a group."""

    Config = dataclasses.make_dataclass("BrokenConfig", [], bases=(SGAIL.Config,), frozen=True)

    def update(self, expert, generated):
        metrics = super().update(expert, generated)
        metrics["entropy"] = 1.0
        return metrics


def test_broken_algorithm_fails_with_messages_that_name_the_fault():
    with pytest.raises(ConformanceError) as info:
        check_algorithm(BrokenAlgorithm)
    msg = str(info.value)
    assert "metric 'entropy' is not named group/name" in msg
    assert "algorithm BrokenAlgorithm fails 1 of 5" in msg


class NotFrozen(SGAIL):
    Config = LooseConfig


def test_unfrozen_config_is_reported():
    results = check_algorithm(NotFrozen, raise_on_failure=False)
    assert not results[0].ok and "Config must be frozen" in results[0].detail
    assert gym.spaces.Discrete(4).contains(0)


class MirroredTable(Grid2):
    """Broken on purpose: its table swaps the effects of actions 0 and 1 (the env does not)."""

    def tabular(self):
        table = super().tabular()
        nxt = table.next_state.copy()
        nxt[:, :, [0, 1]] = nxt[:, :, [1, 0]]
        return dataclasses.replace(table, next_state=nxt)


def test_a_table_that_disagrees_with_the_environment_fails():
    results = {c.name: c for c in check_suite(MirroredTable, raise_on_failure=False)}
    check = results["tabular() agrees with the environment on sampled transitions"]
    assert not check.ok and "in the environment and to" in check.detail, check.detail
    assert results["builds from its default Config and has a SuiteSpec"].ok
