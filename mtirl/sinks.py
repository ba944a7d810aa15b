"""Where a run's output goes: one :class:`Sink` interface; the loop never writes a file itself.

Built-in sinks: :class:`JsonLinesSink` (``metrics.jsonl`` and ``timing.jsonl``; always on, the
summary, resume and the reports read it) and :class:`RerunSink` (``recording.rrd``). Further
sinks are named by ``run.sinks`` (default ``rerun``) and found in the entry-point group
``mtirl.sinks``, where the built-ins register too; a third-party package registers its own::

    [project.entry-points."mtirl.sinks"]
    wandb = "my_package.sinks:WandbSink"

A sink class is built as ``Sink(setup: SinkSetup)`` and receives, in this order per iteration:
the media calls of the evaluators (:meth:`Sink.rollouts`, :meth:`Sink.value_maps`,
:meth:`Sink.frames`), then :meth:`Sink.metrics` with the iteration's row and :meth:`Sink.timing`
with its wall-clock times; :meth:`Sink.close` once at the end (also after a failure). Every
method has a do-nothing default, so a sink overrides only what it stores. ``jsonl`` is always
on; naming it in ``run.sinks`` changes nothing.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from mtirl.api import Scene, SuiteSpec


@dataclass(frozen=True)
class SinkSetup:
    """What a sink is told when the run starts."""

    run_dir: Path
    """The run's folder; a sink writes its files here (or nowhere)."""
    spec: SuiteSpec
    scene: Scene | None
    """The suite's 2-D arena, or None (then no rollouts are logged)."""
    has_values: bool
    """Value maps will be logged (the algorithm has V(s, c) and the suite a lattice)."""
    has_frames: bool
    """Rendered episodes may be logged (the suite can render)."""
    run_name: str
    """A human-readable name: ``sgail on grid2, seed 0``."""
    config: Mapping[str, Any]
    """The fully resolved configuration (the hyper-parameters, recorded once)."""
    resumed: bool
    """The run continues from a checkpoint: append, do not start over."""
    segment: int
    """1 for a fresh run, one more per resume."""
    recording_id: str
    """An id shared by every segment of the run."""
    units: Mapping[str, str] = field(default_factory=dict)
    """Units of the suite's evaluation metrics (:attr:`mtirl.api.Suite.metric_units`)."""


class Sink:
    """Receives a run's metrics and media. Subclasses override what they store."""

    def __init__(self, setup: SinkSetup) -> None:
        self.setup = setup

    def metrics(self, step: int, row: Mapping[str, Any]) -> None:
        """The iteration's metrics row: ``iteration``, ``env_steps`` and ``group/name`` numbers."""

    def timing(self, step: int, row: Mapping[str, float]) -> None:
        """Wall-clock seconds: ``wall_time`` since the start and per phase (``collect_s`` ...)."""

    def rollouts(self, step: int, task: np.ndarray, positions: np.ndarray, lengths: np.ndarray,
                 success: np.ndarray) -> None:
        """Greedy evaluation episodes: task [N], positions [T+1, N, 2], lengths [N], success [N]."""

    def value_maps(self, step: int, values: Mapping[str, np.ndarray], mask: np.ndarray) -> None:
        """V(s, c) per task name over the suite's lattice ([H * W] each) and its mask [H, W]."""

    def frames(self, step: int, task: str, frames: np.ndarray) -> None:
        """A rendered greedy episode of `task`: uint8 [F, H, W, 3]."""

    def close(self) -> None:
        """Flush and release; called once, also when the run fails."""


class FanOut(Sink):
    """Several sinks behind one: each call goes to every sink, in order."""

    def __init__(self, sinks: Sequence[Sink]) -> None:
        self.sinks = list(sinks)

    def metrics(self, step, row):
        for s in self.sinks:
            s.metrics(step, row)

    def timing(self, step, row):
        for s in self.sinks:
            s.timing(step, row)

    def rollouts(self, step, task, positions, lengths, success):
        for s in self.sinks:
            s.rollouts(step, task, positions, lengths, success)

    def value_maps(self, step, values, mask):
        for s in self.sinks:
            s.value_maps(step, values, mask)

    def frames(self, step, task, frames):
        for s in self.sinks:
            s.frames(step, task, frames)

    def close(self) -> None:
        errors = []
        for s in self.sinks:
            try:
                s.close()
            except Exception as exc:  # close the others before reporting
                errors.append(exc)
        if errors:
            raise errors[0]


class JsonLinesWriter:
    """One JSON object per line, written through as it comes (unbuffered), so a killed run keeps
    every finished row; a row that cannot be written whole (a full disk) is taken back, so the
    file never ends in half a row it wrote."""

    def __init__(self, path: Path, *, append: bool = False) -> None:
        self.path = path
        self._fh: IO[bytes] = path.open("ab" if append else "wb", buffering=0)

    def write(self, row: Mapping[str, Any]) -> None:
        data = memoryview((json.dumps(dict(row), allow_nan=True) + "\n").encode("utf-8"))
        start = self._fh.tell()
        try:
            while data:
                data = data[self._fh.write(data):]  # a full disk may take part of it first
        except BaseException:
            with contextlib.suppress(OSError):
                self._fh.truncate(start)
            raise

    def close(self) -> None:
        self._fh.close()


class JsonLinesSink(Sink):
    """``metrics.jsonl`` (one row per iteration, no clock times: the same command twice gives
    the same file) and ``timing.jsonl`` (the clock times)."""

    def __init__(self, setup: SinkSetup) -> None:
        super().__init__(setup)
        self._metrics = JsonLinesWriter(setup.run_dir / "metrics.jsonl", append=setup.resumed)
        self._timing = JsonLinesWriter(setup.run_dir / "timing.jsonl", append=setup.resumed)

    def metrics(self, step, row):
        self._metrics.write(row)

    def timing(self, step, row):
        self._timing.write({"iteration": step} | dict(row))

    def close(self) -> None:
        self._metrics.close()
        self._timing.close()


class RerunSink(Sink):
    """The Rerun recording: ``recording.rrd`` (``recording.<k>.rrd`` for the k-th segment)."""

    def __init__(self, setup: SinkSetup) -> None:
        from mtirl.record import Recorder

        super().__init__(setup)
        name = "recording.rrd" if setup.segment == 1 else f"recording.{setup.segment}.rrd"
        from mtirl.eval_setup import due

        run = setup.config.get("run", {}) if isinstance(setup.config, Mapping) else {}
        every, total = int(run.get("render_every", 0) or 0), int(run.get("iterations", 0) or 0)
        rendered = [it for it in range(total) if due(every, it, total)] if every else []
        self.recorder = Recorder(setup.run_dir / name, setup.spec, setup.scene, setup.has_values,
                                 run_name=setup.run_name, recording_id=setup.recording_id,
                                 has_frames=setup.has_frames, rendered_iterations=rendered,
                                 units=setup.units)
        if setup.segment == 1:
            self.recorder.config(setup.config)

    def metrics(self, step, row):
        from mtirl.fileio import check_free_space

        check_free_space(self.recorder.path.parent)  # before the SDK's writer can block
        self.recorder.set_iteration(step)
        self.recorder.scalars({k: v for k, v in row.items() if k != "iteration"})

    def timing(self, step, row):
        wall = row.get("wall_time")
        if isinstance(wall, float) and math.isfinite(wall):
            self.recorder.set_iteration(step)
            self.recorder.scalars({"time/wall": wall})
        self.recorder.start()  # the first iteration is recorded: every key is known

    def rollouts(self, step, task, positions, lengths, success):
        self.recorder.set_iteration(step)
        self.recorder.rollouts(task, positions, lengths, success)

    def value_maps(self, step, values, mask):
        self.recorder.set_iteration(step)
        self.recorder.value_maps(values, mask)

    def frames(self, step, task, frames):
        self.recorder.set_iteration(step)
        self.recorder.frames(task, frames)

    def close(self) -> None:
        from mtirl.fileio import check_free_space

        try:
            check_free_space(self.recorder.path.parent)
        except OSError:
            # Flushing now would block for ever, and so would the SDK's own flush at the
            # interpreter's exit (its atexit shutdown waits for a writer that cannot write): the
            # recording ends at its last flush, and the process exits without that shutdown.
            import rerun as rr

            rr.unregister_shutdown()
            return
        self.recorder.close()
