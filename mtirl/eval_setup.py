"""What an evaluator is and is built from (:class:`Evaluator`, :class:`EvalSetup`), the schedule
rule (:func:`due`) and the context standing for a task (:func:`task_context`).

A module of its own so that the evaluators (:mod:`mtirl.evaluation`,
:mod:`mtirl.reward_metrics`) and the sinks can all import it without importing each other.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import torch

if TYPE_CHECKING:
    from mtirl.api import Algorithm, Suite
    from mtirl.sinks import Sink
    from mtirl.state import LoopState


@runtime_checkable
class Evaluator(Protocol):
    """Runs after each iteration's update; returns metrics for the row (often none)."""

    def on_iteration(self, state: LoopState, algo: Algorithm, sink: Sink) -> dict[str, float]: ...


@dataclass
class EvalSetup:
    """What the evaluators of one run are built from."""

    suite: Suite
    run: Any
    """The run's :class:`mtirl.runner.RunConfig`."""
    seed: int
    """The run seed."""
    generator: torch.Generator
    """Drives sampled evaluation actions (checkpointed with the loop)."""
    clock: Callable[[], float]
    """Training seconds so far."""

    @property
    def eval_seed(self) -> int:
        """Base of the per-iteration evaluation start seeds (``eval_seed + iteration``)."""
        return (self.seed + 1) * 1_000_003

    def due(self, every: int, iteration: int) -> bool:
        """Whether a `every`-iterations schedule fires now (it always fires at the last one)."""
        return due(every, iteration, self.run.iterations)


def due(every: int, iteration: int, iterations: int) -> bool:
    """Whether an `every`-iterations schedule of a run of `iterations` fires at `iteration`: at
    every multiple of `every`, and always at the last iteration."""
    return iteration % every == 0 or iteration == iterations - 1


def task_context(algo: Algorithm, task: int, n: int, assignment: list[int] | None) -> torch.Tensor:
    """The context standing for `task`: its one-hot, or for latent codes its assigned code."""
    if algo.n_codes is None:
        return algo.context(torch.full((n,), task))
    code = assignment[task] if assignment is not None else task % algo.n_codes
    return algo.code_context(torch.full((n,), code))
