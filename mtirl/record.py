"""The Rerun recording (with its blueprint), and readers of what a run wrote.

Rerun layout (timeline ``iteration``):
    train/<group>/<name>        scalars from the algorithm (losses, entropy, beta ...)
    eval/<task>/<name>          success and true return per task
    rollouts/<task>/...         evaluation paths as 2-D line strips over the suite's scene
    value/<task>                V(s, c) heatmaps, when the suite has a 2-D state lattice
"""

from __future__ import annotations

import json
import math
import uuid
from collections.abc import Mapping, Sequence
from datetime import timedelta
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from mtirl.api import Scene, SuiteSpec


def read_metrics(path: Path) -> list[dict[str, Any]]:
    with path.open(encoding="utf-8") as fh:
        return [json.loads(line) for line in fh if line.strip()]


def _screen(points: np.ndarray) -> np.ndarray:
    """Scene coordinates (y up) -> the 2-D view's (y down)."""
    out = np.array(points, dtype=np.float32, copy=True)
    out[..., 1] *= -1
    return out


def _rgba(color: Sequence[int], alpha: int = 255) -> tuple[int, int, int, int]:
    return (int(color[0]), int(color[1]), int(color[2]), alpha)


def blueprint(spec: SuiteSpec, *, has_scene: bool, has_values: bool,
              has_frames: bool = False) -> rrb.Blueprint:
    """Curves on top (discriminator, generator, evaluation); rollouts and value maps below."""
    curves = rrb.Horizontal(
        rrb.TimeSeriesView(origin="/eval", name="evaluation"),
        rrb.TimeSeriesView(origin="/train/disc", name="discriminator"),
        rrb.TimeSeriesView(origin="/train/gen", name="generator"),
    )
    rows: list[Any] = [curves]
    if has_scene:
        rows.append(rrb.Horizontal(*[
            rrb.Spatial2DView(origin=f"/rollouts/{t.name}", name=f"rollouts: {t.name}")
            for t in spec.tasks]))
    if has_values:
        rows.append(rrb.Horizontal(*[
            rrb.Spatial2DView(origin=f"/value/{t.name}", name=f"V(s, c={t.name})")
            for t in spec.tasks]))
    if has_frames:
        rows.append(rrb.Horizontal(*[
            rrb.Spatial2DView(origin=f"/render/{t.name}", name=f"episode: {t.name}")
            for t in spec.tasks]))
    return rrb.Blueprint(rrb.Vertical(*rows), collapse_panels=True)


class Recorder:
    """One RecordingStream per run, saved to ``recording.rrd`` (never the global recording)."""

    def __init__(self, path: Path, spec: SuiteSpec, scene: Scene | None, has_values: bool,
                 *, run_name: str, recording_id: str | None = None, has_frames: bool = False) -> None:
        self.path = path
        self.spec = spec
        self.scene = scene
        # Rows are batched into chunks for up to 2 s: each chunk carries about a kilobyte of
        # schema, so per-row chunks would make a 150-iteration recording several MB.
        batcher = rr.ChunkBatcherConfig(flush_tick=timedelta(seconds=2),
                                        flush_num_bytes=8 * 1024 * 1024, flush_num_rows=1_000_000)
        self.rec = rr.RecordingStream("mtirl", recording_id=recording_id or str(uuid.uuid4()),
                                      batcher_config=batcher)
        self.rec.save(str(path), default_blueprint=blueprint(
            spec, has_scene=scene is not None, has_values=has_values, has_frames=has_frames))
        self.rec.log("run", rr.TextDocument(run_name), static=True)
        for task in spec.tasks:
            self.rec.log(f"eval/{task.name}", rr.SeriesLines(colors=[_rgba(task.color)]), static=True)
        if scene is not None:
            self._log_scene(scene)

    def _log_scene(self, scene: Scene) -> None:
        x0, y0, x1, y1 = scene.bounds
        for task in self.spec.tasks:
            base = f"rollouts/{task.name}/scene"
            self.rec.log(f"{base}/arena", rr.Boxes2D(mins=[(x0, -y1)], sizes=[(x1 - x0, y1 - y0)],
                                                     colors=[(120, 120, 120, 255)]), static=True)
            if len(scene.obstacles):
                mins = np.stack([scene.obstacles[:, 0],
                                 -(scene.obstacles[:, 1] + scene.obstacles[:, 3])], -1)
                self.rec.log(f"{base}/obstacles", rr.Boxes2D(
                    mins=mins, sizes=scene.obstacles[:, 2:],
                    colors=[(70, 70, 90, 255)]), static=True)
            self.rec.log(f"{base}/targets", rr.Points2D(
                _screen(scene.targets), radii=scene.target_radius,
                colors=[_rgba(t.color) for t in self.spec.tasks],
                labels=[t.name for t in self.spec.tasks]), static=True)

    def config(self, config: Mapping[str, Any]) -> None:
        """The resolved configuration, once, as a static JSON text document."""
        self.rec.log("config", rr.TextDocument(json.dumps(dict(config), indent=2)), static=True)

    def set_iteration(self, iteration: int) -> None:
        self.rec.set_time("iteration", sequence=iteration)

    def scalars(self, metrics: Mapping[str, float]) -> None:
        for key, value in metrics.items():
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                continue
            entity = key if key.startswith("eval/") else f"train/{key}"
            self.rec.log(entity, rr.Scalars(float(value)))

    def rollouts(self, task_ids: np.ndarray, positions: np.ndarray, lengths: np.ndarray,
                 success: np.ndarray) -> None:
        """positions [T+1, N, 2 or 3] (x and y are drawn); episode i drawn up to its length;
        failures drawn faded."""
        width = self.scene.line_radius if self.scene is not None else 0.06
        positions = _screen(positions[..., :2])
        for task in self.spec.tasks:
            idx = np.flatnonzero(task_ids == task.index)
            strips = [positions[: lengths[i] + 1, i] for i in idx]
            colors = [_rgba(task.color, 230 if success[i] else 70) for i in idx]
            self.rec.log(f"rollouts/{task.name}/paths",
                         rr.LineStrips2D(strips, colors=colors, radii=width))
            self.rec.log(f"rollouts/{task.name}/starts",
                         rr.Points2D([positions[0, i] for i in idx], colors=colors, radii=2 * width))

    def frames(self, name: str, frames: np.ndarray, *, jpeg_quality: int = 85) -> None:
        """An image sequence (uint8 [F, H, W, 3]) under ``render/<name>``, one frame per step of
        the ``frame`` timeline at the current iteration; JPEG-compressed to stay small."""
        for i, frame in enumerate(frames):
            self.rec.set_time("frame", sequence=i)
            self.rec.log(f"render/{name}", rr.Image(frame).compress(jpeg_quality=jpeg_quality))
        self.rec.disable_timeline("frame")

    def value_maps(self, values: Mapping[str, np.ndarray], mask: np.ndarray, scale: int = 1) -> None:
        """One RGB image per task; obstacles are black. Colour range per map (viridis)."""
        import matplotlib

        cmap = matplotlib.colormaps["viridis"]
        for name, v in values.items():
            grid = v.reshape(mask.shape)
            lo, hi = float(grid[mask].min()), float(grid[mask].max())
            norm = (grid - lo) / (hi - lo if hi > lo else 1.0)
            rgb = (cmap(norm)[..., :3] * 255).astype(np.uint8)
            rgb[~mask] = 0
            img = np.repeat(np.repeat(rgb, scale, 0), scale, 1)
            self.rec.log(f"value/{name}", rr.Image(img))
            self.rec.log(f"value/{name}/range", rr.TextDocument(f"V from {lo:.3f} to {hi:.3f}"))

    def text(self, message: str) -> None:
        self.rec.log("log", rr.TextLog(message))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()


def repair_rrd(path: Path) -> bool:
    """Cut a torn last message off an ``.rrd`` file (a run killed while writing); True if cut.

    The file is a 12-byte header, then messages ``[kind u64, length u64, payload]``; kind 0 ends
    the stream (a footer may follow). A message running past the end of the file is torn.
    """
    import struct

    data = path.read_bytes()
    off = 12
    while off + 16 <= len(data):
        kind, length = struct.unpack_from("<QQ", data, off)
        if kind == 0:
            return False
        if off + 16 + length > len(data):
            break
        off += 16 + length
    if off == len(data):
        return False
    with path.open("r+b") as fh:
        fh.truncate(off)
    return True


def segments(run_dir: Path) -> list[Path]:
    """A run's recording files in order: ``recording.rrd``, then ``recording.2.rrd``... (one more
    per resume; they share one recording id, so the viewer shows them as one recording)."""
    def number(p: Path) -> int:
        parts = p.name.split(".")
        return int(parts[1]) if len(parts) == 3 and parts[1].isdigit() else 1
    return sorted(run_dir.glob("recording*.rrd"), key=number)


def read_scalars(path: Path, timeline: str = "iteration") -> dict[str, list[tuple[int, float]]]:
    """Every scalar series in a recording file, or in all of a run folder's segments:
    entity path -> [(time, value)], sorted by time."""
    from rerun.chunk import RrdReader

    out: dict[str, list[tuple[int, float]]] = {}
    paths = segments(path) if path.is_dir() else [path]
    for chunk in (c for p in paths for c in RrdReader(str(p)).stream()):
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if "Scalars:scalars" not in names or timeline not in names:
            continue
        times = batch.column(timeline).to_pylist()
        values = batch.column("Scalars:scalars").to_pylist()
        series = out.setdefault(str(chunk.entity_path), [])
        series += [(t, v[0]) for t, v in zip(times, values) if v]
    for series in out.values():
        series.sort()
    return out
