"""The training loop's state between iterations: what a checkpoint stores besides the networks."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any


@dataclass
class LoopState:
    """Counters and results the loop and its evaluators carry from one iteration to the next.

    Everything here is plain data (numbers, strings, lists, dicts), so that a checkpoint read with
    ``torch.load(weights_only=True)`` restores it exactly.
    """

    iteration: int = 0
    """The iteration being run; between iterations (and in a checkpoint), the next one to run."""
    env_steps: int = 0
    """Environment transitions collected so far (absorbing padding excluded)."""
    wall_offset: float = 0.0
    """Training seconds spent before this process took over (a resumed run)."""
    phase_seconds: dict[str, float] = field(default_factory=dict)
    """Seconds spent per phase so far: collect, update, evaluate_and_record."""
    final_eval: dict[str, float] = field(default_factory=dict)
    """The latest evaluation's metrics (``eval/<task>/...``)."""
    last_eval_iteration: int | None = None
    """The iteration of the latest evaluation."""
    assignment: list[int] | None = None
    """Latent-code methods: the code assigned to each task by the latest evaluation."""
    first_bar: dict[str, Any] | None = None
    """{iteration, env_steps, wall_time} of the first evaluation with every task at the bar."""
    streak: list[dict[str, Any]] = field(default_factory=list)
    """The current run of consecutive evaluations at the bar."""
    bar_held: dict[str, Any] | None = None
    """The first evaluation of the first streak of ``bar_hold`` evaluations at the bar."""
    segments: int = 1
    """Recording files written so far (one more per resume)."""
    recording_id: str = ""
    """The Rerun recording id shared by every segment of this run."""

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LoopState:
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})
