"""The evaluators, each on its own, the code-to-task assignment, and the declared capabilities."""

import itertools

import numpy as np
import pytest
import torch
from mtirl_plugins.airl import AIRL
from mtirl_plugins.bc import BC
from mtirl_plugins.gail import GAIL
from mtirl_plugins.sgail import SGAIL
from mtirl_tasks.grid2 import Grid2

from mtirl.api import AlgorithmContext
from mtirl.evaluation import (
    EvalSetup,
    RenderedEpisodes,
    RolloutEvaluation,
    SuccessBar,
    ValueMaps,
    best_assignment,
    evaluators,
)
from mtirl.runner import RunConfig
from mtirl.sinks import Sink
from mtirl.state import LoopState


class Capture(Sink):
    """Keeps every media call."""

    def __init__(self):
        self.calls = []

    def rollouts(self, step, task, positions, lengths, success):
        self.calls.append(("rollouts", step, positions.shape))

    def value_maps(self, step, values, mask):
        self.calls.append(("value_maps", step, {k: v.shape for k, v in values.items()}))

    def frames(self, step, task, frames):
        self.calls.append(("frames", step, task, frames.shape))


def setup_for(suite, **run):
    cfg = RunConfig(**{"iterations": 6, "eval_trials": 4, "eval_every": 3, **run})
    return EvalSetup(suite, cfg, 0, torch.Generator().manual_seed(1), clock=lambda: 1.5)


def build(cls, suite, seed=0):
    return cls(AlgorithmContext(suite.spec, seed, 6), cls.Config())


@pytest.mark.parametrize("n_tasks", [2, 5, 8])
def test_assignment_matches_an_exhaustive_search_with_8_codes(n_tasks):
    rng = np.random.default_rng(n_tasks)
    for _ in range(20):
        # few distinct values, so that ties between assignments are common
        score = rng.integers(0, 3, (8, n_tasks)) / 4
        exhaustive = max(itertools.permutations(range(8), n_tasks),
                         key=lambda p: sum(score[k, t] for t, k in enumerate(p)))
        assert best_assignment(score) == list(exhaustive)


def test_assignment_finds_the_permuted_diagonal():
    perm = [3, 7, 0, 5, 1, 6, 2, 4]
    score = np.full((8, 8), 0.1)
    for task, code in enumerate(perm):
        score[code, task] = 1.0
    assert best_assignment(score) == perm
    with pytest.raises(ValueError, match="codes >= tasks"):
        best_assignment(np.zeros((2, 3)))


def test_rollout_evaluation_runs_when_due_and_draws_paths():
    suite = Grid2()
    setup = setup_for(suite)
    ev, sink, algo = RolloutEvaluation(setup), Capture(), build(SGAIL, suite)
    state = LoopState(iteration=1)
    assert ev.on_iteration(state, algo, sink) == {} and sink.calls == []
    for it in (3, 5):  # every 3rd, and the last (5 of 0..5)
        state.iteration = it
        metrics = ev.on_iteration(state, algo, sink)
        assert {"eval/bottom_left/success", "eval/top_right/return_sampled",
                "eval/top_right/success_all_starts"} <= set(metrics)
        assert state.final_eval == metrics and state.last_eval_iteration == it
    assert [c[:2] for c in sink.calls] == [("rollouts", 3), ("rollouts", 5)]
    assert sink.calls[0][2] == (suite.spec.horizon + 1, 8, 2)
    ev.close()


def test_success_bar_first_reached_and_held():
    suite = Grid2()
    bar = SuccessBar(setup_for(suite, success_bar=0.9, bar_hold=2))
    state, algo = LoopState(), build(BC, suite)
    history = [(0, 0.5), (3, 0.95), (6, 0.5), (9, 0.95), (12, 1.0), (15, 1.0)]
    for it, success in history:
        state.iteration, state.last_eval_iteration = it, it
        state.final_eval = {"eval/bottom_left/success": success, "eval/top_right/success": 1.0}
        assert bar.on_iteration(state, algo, Capture()) == {}
    assert state.first_bar["iteration"] == 3
    assert state.bar_held["iteration"] == 9  # 3 was followed by a dip; 9 and 12 held it
    assert [p["iteration"] for p in state.streak] == [9, 12, 15]
    state.iteration = 16  # no evaluation this iteration: nothing changes
    bar.on_iteration(state, algo, Capture())
    assert len(state.streak) == 3


def test_38_of_40_reaches_a_bar_of_095_despite_float32():
    import torch

    from mtirl.evaluation import at_bar, reaches

    success = torch.tensor([True] * 38 + [False] * 2).float().mean().item()
    assert success < 0.95  # float32 rounding: 0.9499999881
    assert reaches(success, 0.95) and at_bar({"eval/a/success": success}, ["a"], 0.95)
    below = torch.tensor([True] * 37 + [False] * 3).float().mean().item()
    assert not reaches(below, 0.95) and not at_bar({"eval/a/success": below}, ["a"], 0.95)


def test_value_maps_per_task_over_the_lattice():
    suite = Grid2()
    vm, sink = ValueMaps(setup_for(suite, value_map_every=4)), Capture()
    state = LoopState(iteration=4)
    vm.on_iteration(state, build(SGAIL, suite), sink)
    assert sink.calls == [("value_maps", 4, {"bottom_left": (121,), "top_right": (121,)})]
    state.iteration = 2
    vm.on_iteration(state, build(SGAIL, suite), sink)
    assert len(sink.calls) == 1


class RenderingGrid(Grid2):
    can_render = True

    def render(self, policy, context, task, seed):
        return np.zeros((3, 4, 4, 3), dtype=np.uint8) + task


class UndeclaredRenderGrid(Grid2):
    """Overrides render but does not declare can_render: it is not rendered (no probing)."""

    def render(self, policy, context, task, seed):
        raise AssertionError("render must not be called")


def test_rendered_episodes_go_to_the_sink():
    suite = RenderingGrid()
    sink = Capture()
    RenderedEpisodes(setup_for(suite, render_every=2)).on_iteration(
        LoopState(iteration=2), build(SGAIL, suite), sink)
    assert sink.calls == [("frames", 2, "bottom_left", (3, 4, 4, 3)),
                          ("frames", 2, "top_right", (3, 4, 4, 3))]


def test_evaluators_follow_the_declared_capabilities():
    def kinds(suite, cls):
        return [type(e).__name__ for e in evaluators(setup_for(suite), build(cls, suite))]

    assert kinds(Grid2(), SGAIL) == ["RolloutEvaluation", "SuccessBar", "ValueMaps",
                                     "RewardRecovery"]
    # BC: has_value = False and learns_reward = False
    assert kinds(Grid2(), BC) == ["RolloutEvaluation", "SuccessBar"]
    assert "RenderedEpisodes" in kinds(RenderingGrid(), SGAIL)
    assert "RenderedEpisodes" not in kinds(UndeclaredRenderGrid(), SGAIL)


def test_suites_and_algorithms_extend_the_list():
    class Extra:
        def on_iteration(self, state, algo, sink):
            return {"extra/it": float(state.iteration)}

    class MyGrid(Grid2):
        def evaluators(self, setup):
            return [Extra()]

    class MyBC(BC):
        def evaluators(self, setup):
            return [Extra(), Extra()]

    found = evaluators(setup_for(MyGrid()), build(MyBC, MyGrid()))
    assert [type(e).__name__ for e in found] == ["RolloutEvaluation", "SuccessBar", "Extra",
                                                 "Extra", "Extra"]


def test_capabilities_are_declared_on_the_classes():
    assert (SGAIL.has_value, SGAIL.learns_reward, SGAIL.uses_rollouts) == (True, True, True)
    assert (BC.has_value, BC.learns_reward, BC.uses_rollouts) == (False, False, False)
    # the per-task compositions take their model's
    assert AIRL.has_value and GAIL.has_value and AIRL.learns_reward
    assert Grid2.can_render is False
    from mtirl_tasks.reacher2 import Reacher2
    assert Reacher2.can_render is True
    with pytest.raises(NotImplementedError, match="no value function"):
        build(BC, Grid2()).value(torch.zeros(1, 121), torch.eye(2)[:1])
