"""The Rerun recording (with its blueprint), and readers of what a run wrote.

Rerun layout (timeline ``iteration``; application id ``mtirl-<suite>``, so that recordings of
different suites opened together each keep their own layout):
    run                         the run's name (also the recording's name in the viewer)
    train/<group>/<name>        scalars from the algorithm (disc/loss, gen/kl, beta ...); the
                                metric ``train/<task>/success`` is ``train/<task>/success``
    eval/<task>/<name>          success, true return and the suite's metrics per task, each
                                series drawn in the task's colour and named after the task
    rollouts/<task>/...         evaluation paths as 2-D line strips over the suite's scene
    value/<task>                V(s, c) images with their colour scale drawn in
    render/<task>/iteration_<k> the rendered greedy episode of iteration k, one image per step
                                on the ``frame`` timeline (each evaluated episode its own entity)

The blueprint groups views by quantity, not by prefix: on the ``overview`` tab the greedy
success of every task on a fixed 0-1 axis (the paper's figure), the returns, one view per suite
metric, the rollouts and the latest rendered episodes; on ``training`` one view per algorithm
quantity (each on its own scale); ``V(s, c)`` and ``episodes`` (every rendered episode, to play
on the ``frame`` timeline). It is written once, at the head of the file, after the first
iteration (see :class:`Recorder`).
"""

from __future__ import annotations

import errno
import json
import math
import os
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from mtirl.api import Scene, SuiteSpec
from mtirl.review import UNIT_RANGE, _rerun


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


SUCCESS_KEYS = ("success", "success_sampled", "success_all_starts")
"""Evaluation quantities in [0, 1], drawn on a fixed 0-1 axis."""
RETURN_KEYS = ("return", "return_sampled")
_TRAIN_PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40),
                  (148, 103, 189), (140, 86, 75), (227, 119, 194), (127, 127, 127))


def application_id(spec: SuiteSpec) -> str:
    """``mtirl-<suite>``: the viewer keeps one default layout per application id."""
    return f"mtirl-{spec.name}"


def metric_entity(key: str) -> str:
    """Where a metric key is logged: ``eval/...`` and ``train/...`` as they are, every other
    key under ``train/`` (``disc/loss`` -> ``train/disc/loss``)."""
    return key if key.startswith(("eval/", "train/")) else f"train/{key}"


def task_order(spec: SuiteSpec) -> list[str]:
    """The order tasks are shown in everywhere in a recording: by name. The viewer lists a
    plot's series in the order of their entity paths (``eval/<task>/...``), whatever order they
    were logged in, so the per-task views (rollouts, episodes, value maps) follow it too."""
    return sorted(t.name for t in spec.tasks)


def series_width(spec: SuiteSpec, task: str) -> float:
    """Line width of a task's series: from 3.5 for the first task in :func:`task_order` down to
    1.5 for the last, which the viewer draws on top; where the tasks' curves coincide (all at 0,
    all at 1) every task's colour still shows, as nested lines."""
    order = task_order(spec)
    if task not in order:  # a held-out task: drawn apart, on its own tab
        return 1.5
    return 3.5 - 2.0 * order.index(task) / max(len(order) - 1, 1)




def tiles(views: Sequence[Any], columns: int = 3, name: str | None = None) -> Any:
    """`views` in rows of at most `columns`, the rows as even as possible and each filling the
    width: no empty cells (a grid of 5 in 3 columns leaves one)."""
    views = list(views)
    if len(views) <= columns:
        return rrb.Horizontal(*views, name=name)
    rows = math.ceil(len(views) / columns)
    sizes = [len(views) // rows + (r < len(views) % rows) for r in range(rows)]
    starts = np.cumsum([0, *sizes])
    return rrb.Vertical(*[rrb.Horizontal(*views[a:b]) for a, b in zip(starts[:-1], starts[1:])],
                        name=name)


def _title(quantity: str, units: Mapping[str, str], *, spaced: bool = True) -> str:
    """A metric's plot title: its name (underscores as spaces unless not `spaced`), with its
    unit when it has one (``final distance (m)``)."""
    unit = units.get(quantity)
    return (quantity.replace("_", " ") if spaced else quantity) + (f" ({unit})" if unit else "")


def _series(paths: list[str], name: str, *, unit_range: bool = False,
            legend: bool = True) -> rrb.TimeSeriesView:
    """A plot of `paths` (in entity-path order, the order the viewer lists them); `legend` False
    for the small views, whose lines are the task colours the large success view's legend
    names (or one line, named by the view's title): a legend covered the start of every curve
    there."""
    axis = rrb.ScalarAxis(range=UNIT_RANGE, zoom_lock=False) if unit_range else None
    paths = sorted(paths)
    shown = None  # the viewer's default (an empty PlotLegend() would log a chunk without data)
    if not legend:
        shown = rrb.PlotLegend(visible=False)
    elif unit_range:  # a 0-1 curve starts at the bottom left and rises: the legend goes bottom right
        shown = rrb.PlotLegend(rrb.Corner2D.RightBottom)
    return rrb.TimeSeriesView(origin="/", contents=[f"+ /{p}" for p in paths], name=name,
                              axis_y=axis, plot_legend=shown)


def _is_reward_measure(quantity: str) -> bool:
    return quantity.startswith(("reward_", "policy_success_"))


_CONTROL_SUFFIXES = ("wrong_context", "task_blind")


def _control_of(quantity: str) -> str | None:
    """The control a reward-measure quantity belongs to (``wrong_context``, ``task_blind``,
    ``ctl_<name>``: :mod:`mtirl.reward_metrics`), or None for the method's own measure."""
    last = quantity.rsplit("__", 1)[-1] if "__" in quantity else ""
    return last if last in _CONTROL_SUFFIXES or last.startswith("ctl_") else None


def _measure_view(quantity: str) -> str:
    """The view a reward-measure quantity is drawn in: the measure and convention, with its
    controls beside the method's own line."""
    control = _control_of(quantity)
    return quantity[: -len(control) - 2] if control else quantity


def blueprint(spec: SuiteSpec, *, has_scene: bool, has_values: bool,
              metric_keys: Sequence[str] = (),
              episodes: Sequence[tuple[str, int]] = (),
              scene_bounds: tuple[float, float, float, float] | None = None,
              units: Mapping[str, str] | None = None) -> rrb.Blueprint:
    """The run's layout (see the module docstring).

    `metric_keys` are metric keys (``eval/red/success``, ``disc/loss``); `episodes` the
    (task, iteration) of each rendered episode; `scene_bounds` the scene's (x_min, y_min, x_max,
    y_max), which the rollout views are zoomed to (a small margin around it); `units` the unit
    of each evaluation quantity that has one (``{"final_distance": "m"}``). Tasks appear in
    :func:`task_order` in every view.
    """
    units = {"time/wall": "s", **(units or {})}
    names = task_order(spec)
    held = {t.name for t in spec.held_out}
    evals: dict[str, list[str]] = {}  # quantity -> its per-task entities
    held_evals: dict[str, list[str]] = {}  # the same for the held-out tasks
    train_success: list[str] = []
    training: list[str] = []
    for key in metric_keys:
        parts = key.split("/")
        if len(parts) == 3 and parts[0] == "eval" and parts[1] in names:
            evals.setdefault(parts[2], []).append(key)
        elif len(parts) == 3 and parts[0] == "eval" and parts[1] in held:
            held_evals.setdefault(parts[2], []).append(key)
        elif len(parts) == 3 and parts[0] == "train" and parts[1] in names and parts[2] == "success":
            train_success.append(key)
        else:
            training.append(metric_entity(key))
    success = _series(evals.get("success", [f"eval/{n}/success" for n in names]),
                      "greedy success", unit_range=True)
    others: list[Any] = [_series(evals[q], _title(q, units), unit_range=True, legend=False)
                         for q in SUCCESS_KEYS[1:] if q in evals]
    others += [_series(evals[q], _title(q, units), legend=False) for q in RETURN_KEYS
               if q in evals]
    others += [_series(paths, _title(q, units), legend=False) for q, paths in evals.items()
               if q not in SUCCESS_KEYS + RETURN_KEYS and not _is_reward_measure(q)]
    top: Any = (rrb.Horizontal(success, tiles(others), column_shares=[2.0, min(len(others), 3)])
                if others else success)
    overview: list[Any] = [top]
    shares = [3.0 if len(others) > 3 else 2.0]  # two rows of small plots: room for their ticks
    if has_scene:
        bounds = None
        if scene_bounds is not None:
            x0, y0, x1, y1 = scene_bounds
            m = 0.03 * max(x1 - x0, y1 - y0)
            bounds = rrb.VisualBounds2D(x_range=(x0 - m, x1 + m), y_range=(-y1 - m, -y0 + m))
        overview.append(rrb.Horizontal(*[
            rrb.Spatial2DView(origin=f"/rollouts/{n}", name=f"rollouts: {n}", visual_bounds=bounds)
            for n in names]))
        shares.append(3.0)
    shown = []  # the first and the latest rendered episode of each task
    for n in names:
        its = sorted(it for task, it in episodes if task == n)
        shown += [(n, it) for it in dict.fromkeys(its[:1] + its[-1:])]
    if shown:
        overview.append(rrb.Horizontal(*[
            rrb.Spatial2DView(origin=f"/render/{n}/iteration_{it}", name=f"episode: {n}, iteration {it}")
            for n, it in shown]))
        shares.append(2.0)
    tabs: list[Any] = [rrb.Vertical(*overview, row_shares=shares, name="overview")]
    if held_evals:  # tasks never trained on, drawn apart from the training ones
        first = _series(held_evals.get("success", []), "held-out tasks: greedy success",
                        unit_range=True)
        rest = [_series(paths, "held-out: " + _title(q, units), unit_range=q in SUCCESS_KEYS,
                        legend=False)
                for q, paths in held_evals.items() if q != "success"]
        tabs.append(rrb.Horizontal(first, tiles(rest, columns=2), column_shares=[3.0, 2.0],
                                   name="held-out tasks") if rest else
                    rrb.Horizontal(first, name="held-out tasks"))
    if training or train_success:
        views = ([_series(train_success, "training success", unit_range=True)]
                 if train_success else [])
        # an accuracy is a share: on the 0-1 axis it gets the 0 and 1 labels, where the viewer's
        # own range drew none in a small plot
        views += [_series([p], _title(p.removeprefix("train/"), units, spaced=False),
                          unit_range=p.endswith("accuracy"), legend=False)
                  for p in sorted(training)]
        tabs.append(tiles(views, columns=4, name="training"))
    measures: dict[str, list[str]] = {}
    for q, paths in evals.items():
        if _is_reward_measure(q):
            measures.setdefault(_measure_view(q), []).extend(paths)
    if measures:
        tabs.append(tiles([_series(paths, q.replace("__", ", ").replace("_", " "),
                                   unit_range="success" in q)
                           for q, paths in measures.items()], name="reward recovery"))
    if has_values:
        values = rrb.Horizontal(*[
            rrb.Spatial2DView(origin=f"/value/{n}", name=f"V(s, c={n})") for n in names])
        if len(names) > 1:
            differences = rrb.Horizontal(*[
                rrb.Spatial2DView(origin=f"/value_difference/{n}", name=f"V(s, c={n}) - mean")
                for n in names])
            tabs.append(rrb.Vertical(values, differences, rrb.TextDocumentView(
                origin="/value_note", name="about these maps"), row_shares=[3.0, 3.0, 1.0],
                name="V(s, c)"))
        else:
            tabs.append(rrb.Vertical(values, name="V(s, c)"))
    if episodes:
        tabs.append(rrb.Grid(*[
            rrb.Spatial2DView(origin=f"/render/{task}/iteration_{it}", name=f"{task}, iteration {it}")
            for task, it in sorted((e for e in episodes if e[0] in names),
                                   key=lambda e: (names.index(e[0]), e[1]))],
            grid_columns=len({it for _, it in episodes}), name="episodes (frame timeline)"))
    # The left panel lists the open recordings by run name; the time panel stays (collapsed to
    # its scrubber) for playing episodes on the frame timeline.
    return rrb.Blueprint(rrb.Tabs(*tabs, active_tab=0), rrb.BlueprintPanel(state="expanded"),
                         rrb.SelectionPanel(state="collapsed"), rrb.TimePanel(state="collapsed"))


def _newest_blueprint(path: Path) -> list[tuple[str, Any]]:
    """(entity path, record batch) of every chunk of the newest blueprint in a recording file
    (the viewer applies the newest default blueprint)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    newest: list[tuple[str, Any]] = []
    stamp = None
    for store in reader.blueprints():
        chunks = [(str(c.entity_path), c.to_record_batch()) for c in reader.stream(store=store)]
        t = max(max(b.column("log_time").to_pylist()) for _, b in chunks)
        if stamp is None or t > stamp:
            newest, stamp = chunks, t
    return newest


def _last(batch: Any, column: str) -> Any:
    value = batch.column(column).to_pylist()[-1]
    return value[0] if isinstance(value, list) and len(value) == 1 else value


CONTAINER_KINDS = {1: "Tabs", 2: "Horizontal", 3: "Vertical", 4: "Grid"}


def read_tree(path: Path) -> dict[str, Any]:
    """The newest blueprint's layout as a tree: containers are dicts with ``kind``
    (:data:`CONTAINER_KINDS`), ``name``, ``grid_columns`` and ``children`` in their order on
    screen; views are the dicts of :func:`read_layout`. For tests and tools."""
    chunks = _newest_blueprint(path)
    views = {"/" + k.lstrip("/"): v for k, v in _views(chunks).items()}
    containers: dict[str, dict[str, Any]] = {}
    for entity, batch in chunks:
        if "ContainerBlueprint:container_kind" in batch.schema.names:
            cols = batch.schema.names
            containers[entity] = {
                "kind": CONTAINER_KINDS.get(_last(batch, "ContainerBlueprint:container_kind")),
                "name": (_last(batch, "ContainerBlueprint:display_name")
                         if "ContainerBlueprint:display_name" in cols else None),
                "grid_columns": (_last(batch, "ContainerBlueprint:grid_columns")
                                 if "ContainerBlueprint:grid_columns" in cols else None),
                "contents": ["/" + c for c in _last(batch, "ContainerBlueprint:contents") or []]}
    inner = {c for node in containers.values() for c in node["contents"]}

    def build(entity: str) -> dict[str, Any]:
        if entity in views:
            return views[entity]
        node = containers[entity]
        return {**{k: v for k, v in node.items() if k != "contents"},
                "children": [build(c) for c in node["contents"] if c in views or c in containers]}

    (root,) = [e for e in containers if e not in inner]
    return build(root)


def read_layout(path: Path) -> list[dict[str, Any]]:
    """The views of the newest blueprint in a recording file, as dicts with ``name``,
    ``origin``, ``kind`` (``TimeSeries``, ``2D``), ``contents`` (query lines) and, for a plot
    with a fixed y axis, ``y_range``; for tests and tools (the viewer applies the newest default
    blueprint)."""
    return list(_views(_newest_blueprint(path)).values())


def _views(newest: list[tuple[str, Any]]) -> dict[str, dict[str, Any]]:
    """View entity path -> its dict (see :func:`read_layout`)."""
    last = _last
    views: dict[str, dict[str, Any]] = {}
    for entity, batch in newest:
        cols = batch.schema.names
        if "ViewBlueprint:class_identifier" in cols:
            view = views.setdefault(entity, {"contents": []})
            view.update(name=last(batch, "ViewBlueprint:display_name"),
                        origin=last(batch, "ViewBlueprint:space_origin"),
                        kind=last(batch, "ViewBlueprint:class_identifier"))
        elif "ViewContents:query" in cols:
            views.setdefault(entity.rsplit("/", 1)[0], {})["contents"] = list(
                batch.column("ViewContents:query").to_pylist()[-1])
        elif "ScalarAxis:range" in cols:
            views.setdefault(entity.rsplit("/", 1)[0], {})["y_range"] = tuple(
                float(v) for v in np.ravel(batch.column("ScalarAxis:range").to_pylist()[-1]))
    return views


class Recorder:
    """One RecordingStream per run, saved to ``recording.rrd`` (never the global recording).

    The viewer applies the first default blueprint it reads, so the layout must be whole when
    the file starts: everything logged before :meth:`start` is buffered in memory, and
    :meth:`start` (called once the first iteration is recorded, when every metric key is known;
    at the latest by :meth:`close`) writes the blueprint, then the buffer, then streams the rest.
    Rendered episodes get their views from `rendered_iterations`, the iterations the run will
    render.
    """

    def __init__(self, path: Path, spec: SuiteSpec, scene: Scene | None, has_values: bool,
                 *, run_name: str, recording_id: str | None = None, has_frames: bool = False,
                 rendered_iterations: Sequence[int] = (),
                 units: Mapping[str, str] | None = None) -> None:
        self.path = path
        self.units = dict(units or {})
        self.spec = spec
        self.scene = scene
        self.has_values = has_values
        # Rows are batched into chunks for up to 2 s: each chunk carries about a kilobyte of
        # schema, so per-row chunks would make a 150-iteration recording several MB.
        batcher = rr.ChunkBatcherConfig(flush_tick=timedelta(seconds=2),
                                        flush_num_bytes=8 * 1024 * 1024, flush_num_rows=1_000_000)
        self.rec = rr.RecordingStream(application_id(spec),
                                      recording_id=recording_id or str(uuid.uuid4()),
                                      batcher_config=batcher)
        self._keys: list[str] = []
        self._episodes = [(t.name, int(it)) for t in spec.tasks for it in rendered_iterations] \
            if has_frames else []
        self._iteration = 0
        self._started = False
        self._value_note = False
        self._painters: dict[tuple[int, ...], ValuePainter] = {}
        self.rec.send_recording_name(run_name)
        self.rec.log("run", rr.TextDocument(run_name), static=True)
        if has_values:
            _plotting()  # matplotlib's import (about 0.5 s) is set-up, not the first evaluation
        if scene is not None:
            self._log_scene(scene)

    def start(self) -> None:
        """Write the blueprint and everything logged so far to the file; stream from now on."""
        if not self._started:
            self._started = True
            self.rec.save(str(self.path), default_blueprint=blueprint(
                self.spec, has_scene=self.scene is not None, has_values=self.has_values,
                metric_keys=self._keys, episodes=self._episodes,
                scene_bounds=self.scene.bounds if self.scene is not None else None,
                units=self.units))

    def _log_scene(self, scene: Scene) -> None:
        x0, y0, x1, y1 = scene.bounds
        for task in self.spec.tasks:
            base = f"rollouts/{task.name}/scene"
            self.rec.log(f"{base}/arena", rr.Boxes2D(mins=[(x0, -y1)], sizes=[(x1 - x0, y1 - y0)],
                                                     colors=[(120, 120, 120, 255)]), static=True)
            if len(scene.obstacles):
                self.rec.log(f"{base}/obstacles", filled_boxes(scene.obstacles, WALL), static=True)
            # this view's own goal in its colour; the other tasks' goals grey (no labels: the
            # view's name says the task, and labels would cover the paths)
            self.rec.log(f"{base}/targets", rr.Points2D(
                _screen(scene.targets), radii=scene.target_radius,
                colors=[_rgba(t.color) if t.index == task.index else (150, 150, 150, 255)
                        for t in self.spec.tasks]), static=True)

    def config(self, config: Mapping[str, Any]) -> None:
        """The resolved configuration, once, as a static JSON text document."""
        self.rec.log("config", rr.TextDocument(json.dumps(dict(config), indent=2)), static=True)

    def set_iteration(self, iteration: int) -> None:
        self._iteration = int(iteration)
        self.rec.set_time("iteration", sequence=iteration)

    def _style(self, key: str) -> None:
        """Static series styling of a new metric: the task's colour and name for per-task
        quantities, a palette colour for the others."""
        parts = key.split("/")
        tasks = {t.name: t for t in self.spec.tasks + self.spec.held_out}
        control = _control_of(parts[2]) if len(parts) == 3 else None
        if len(parts) == 3 and parts[0] == "eval" and parts[1] in tasks and control:
            # a control beside the method's line: the task's colour faded for the method's own
            # controls, greys for the fixed ones, named by what it is
            task = tasks[parts[1]]
            if control.startswith("ctl_"):
                grey = 90 + 25 * (sum(map(ord, control)) % 6)
                rgba = (grey, grey, grey, 255)
            else:
                rgba = tuple(int(0.45 * c + 0.55 * 255) for c in task.color) + (255,)
            style = rr.SeriesLines(colors=[rgba], names=[f"{task.name}: {control.replace('_', ' ')}"],
                                   widths=[series_width(self.spec, task.name)])
        elif len(parts) == 3 and parts[0] in ("eval", "train") and parts[1] in tasks:
            task = tasks[parts[1]]
            style = rr.SeriesLines(colors=[_rgba(task.color)], names=[task.name],
                                   widths=[series_width(self.spec, task.name)])
        else:
            colour = _TRAIN_PALETTE[len([k for k in self._keys if not k.startswith("eval/")])
                                    % len(_TRAIN_PALETTE)]
            style = rr.SeriesLines(colors=[_rgba(colour)], names=[parts[-1]])
        self.rec.log(metric_entity(key), style, static=True)

    def scalars(self, metrics: Mapping[str, float]) -> None:
        for key, value in metrics.items():
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                continue
            if key not in self._keys:
                self._style(key)
                self._keys.append(key)
            self.rec.log(metric_entity(key), rr.Scalars(float(value)))

    def rollouts(self, task_ids: np.ndarray, positions: np.ndarray, lengths: np.ndarray,
                 success: np.ndarray) -> None:
        """positions [T+1, N, 2 or 3] (x and y are drawn); episode i drawn up to its length;
        failures pale and thinner (a pale tint rather than transparency, which the viewer's
        lines do not blend on its light theme)."""
        width = self.scene.line_radius if self.scene is not None else 0.06
        positions = _screen(positions[..., :2])
        for task in self.spec.tasks:
            idx = np.flatnonzero(task_ids == task.index)
            strips = [positions[: lengths[i] + 1, i] for i in idx]
            pale = _rgba(_pale(task.color))
            colors = [_rgba(task.color) if success[i] else pale for i in idx]
            radii = [width if success[i] else 0.6 * width for i in idx]
            self.rec.log(f"rollouts/{task.name}/paths",
                         rr.LineStrips2D(strips, colors=colors, radii=radii))
            self.rec.log(f"rollouts/{task.name}/starts",
                         rr.Points2D([positions[0, i] for i in idx], colors=colors, radii=2 * width))
            # where each failed episode ended: a dark ring in the task's colour, so a failure
            # that never left the start cluster still shows
            failed = [i for i in idx if not success[i]]
            self.rec.log(f"rollouts/{task.name}/failed_ends", rr.Points2D(
                [positions[lengths[i], i] for i in failed], radii=3 * width,
                colors=[_rgba(tuple(int(0.55 * c) for c in task.color))] * len(failed)))

    def frames(self, name: str, frames: np.ndarray, *, jpeg_quality: int = 85) -> None:
        """An episode (uint8 [F, H, W, 3]) under ``render/<name>/iteration_<k>``, frame i at
        step i of the ``frame`` timeline (and at the current iteration: on the iteration
        timeline the entity shows the episode's last frame); JPEG-compressed to stay small."""
        entity = f"render/{name}/iteration_{self._iteration}"
        for i, frame in enumerate(frames):
            self.rec.set_time("frame", sequence=i)
            self.rec.log(entity, rr.Image(frame).compress(jpeg_quality=jpeg_quality))
        self.rec.disable_timeline("frame")
        if not self._started and (name, self._iteration) not in self._episodes:
            self._episodes.append((name, self._iteration))

    def value_maps(self, values: Mapping[str, np.ndarray], mask: np.ndarray) -> None:
        """One image per task: V(s, c) on one colour scale shared by the tasks at this
        iteration, drawn with its colour bar and range (obstacles grey)."""
        grids = {name: v.reshape(mask.shape) for name, v in values.items()}
        lo = min(float(g[mask].min()) for g in grids.values())
        hi = max(float(g[mask].max()) for g in grids.values())
        paint = self._painters.get(mask.shape)
        if paint is None:
            paint = self._painters[mask.shape] = ValuePainter(mask.shape)
        for name, grid in grids.items():
            self.rec.log(f"value/{name}", rr.Image(paint(
                grid, mask, lo, hi, f"V(s, c={name}), iteration {self._iteration}")))
        if not self._value_note:
            self._value_note = True
            self.rec.log("value_note", rr.TextDocument(VALUE_NOTE), static=True)
        if len(grids) > 1:  # where the tasks' maps differ: each minus the tasks' mean
            mean = np.mean(list(grids.values()), axis=0)
            spread = max(float(np.abs(g - mean)[mask].max()) for g in grids.values()) or 1.0
            for name, grid in grids.items():
                self.rec.log(f"value_difference/{name}", rr.Image(paint(
                    grid - mean, mask, -spread, spread,
                    f"V(s, c={name}) - mean over tasks, iteration {self._iteration}",
                    cmap="RdBu_r")))

    def text(self, message: str) -> None:
        self.rec.log("log", rr.TextLog(message))

    def close(self) -> None:
        """Write what is left and end the file; ``OSError`` (EIO) if the SDK's writer does not
        finish within :data:`FLUSH_TIMEOUT` seconds, which is what it does when its file cannot
        be written (a file-size limit, a quota: it reports no error, it waits for ever)."""
        self.start()
        self._painters.clear()  # their figures are not drawn on again
        try:
            self.rec.flush(timeout_sec=FLUSH_TIMEOUT)
        except Exception as exc:
            if isinstance(exc, KeyboardInterrupt):
                raise
            rr.unregister_shutdown()  # its shutdown at exit would wait for the same writer
            raise OSError(errno.EIO, f"the recording's writer did not finish within "
                          f"{FLUSH_TIMEOUT:.0f} s (its file could not be written: a full disk, a "
                          "quota or a file-size limit?)", str(self.path)) from None
        self.rec.disconnect()
        if self.path.exists():
            compact_rrd(self.path)  # (an OSError if its writer could not end it)


FLUSH_TIMEOUT = 30.0
"""Seconds the recording's last flush may take before the writer is taken to have failed."""

VALUE_NOTE = (
    "V(s, c) is regressed on the discounted returns of the states that the generator's episodes "
    "of task c visited (with generator.init=bc, in its first update also the demonstrations' "
    "states); everywhere "
    "else on the map, cells no episode of that task reached, the value is the network's "
    "extrapolation. Top row: each task's map on one scale shared by the tasks. Bottom row: each "
    "task's map minus the mean over the tasks, on one symmetric scale (red above the mean, blue "
    "below): where the task variable changes the value.")
"""The V(s, c) tab's note: which states the value network has seen."""

WALL = (70, 70, 90, 255)
"""Colour of a scene's obstacles (walls, puddles), drawn filled."""


def filled_boxes(obstacles: np.ndarray, color: Sequence[int]) -> rr.Boxes2D:
    """Obstacle boxes (x_min, y_min, width, height) [M, 4] drawn filled: the viewer draws a 2-D
    box as its outline, so each is drawn inset by a quarter of its shorter side with an outline
    half that side wide, which covers the box exactly."""
    obstacles = np.asarray(obstacles, dtype=np.float64)
    r = np.minimum(obstacles[:, 2], obstacles[:, 3]) / 4
    mins = np.stack([obstacles[:, 0] + r, -(obstacles[:, 1] + obstacles[:, 3]) + r], -1)
    sizes = obstacles[:, 2:] - 2 * r[:, None]
    return rr.Boxes2D(mins=mins, sizes=sizes, radii=r, colors=[tuple(color)] * len(obstacles))


def _pale(color: Sequence[int], amount: float = 0.65) -> tuple[int, int, int]:
    """`color` mixed with light grey: readable as 'failed' on the dark and the light theme."""
    grey = np.array((205, 205, 205))
    return tuple(int(v) for v in (1 - amount) * np.asarray(color) + amount * grey)


def _plotting() -> tuple[Any, Any, Any]:
    """(matplotlib, FigureCanvasAgg, Figure), imported on first use."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    return matplotlib, FigureCanvasAgg, Figure


class ValuePainter:
    """Draws value maps of one lattice shape (see :func:`value_image`) on one matplotlib figure
    built once: each image only sets the figure's data, colours, range and title and draws it,
    the same pixels a fresh figure gives (tests/unit/test_value_images.py) in 52-61% of
    its time (building the axes and the colour bar is the rest)."""

    def __init__(self, shape: tuple[int, int]) -> None:
        matplotlib, FigureCanvasAgg, Figure = _plotting()
        self._colormaps = matplotlib.colormaps
        self._cmaps: dict[str, Any] = {}  # name -> the map with grey for masked cells
        h, w = shape
        self.shape = (h, w)
        fig = Figure(figsize=(3.6 * max(w / h, 0.6) + 0.9, 3.6), dpi=100)
        FigureCanvasAgg(fig)
        ax = fig.add_axes((0.04, 0.04, 0.72, 0.84))
        self._image = ax.imshow(np.ma.masked_all((h, w)), cmap=self._colours("viridis"),
                                vmin=0.0, vmax=1.0, interpolation="nearest")
        ax.set_xticks([])
        ax.set_yticks([])
        self._title = ax.set_title("", fontsize=9)
        fig.colorbar(self._image, cax=fig.add_axes((0.8, 0.08, 0.04, 0.76)))
        self._fig = fig

    def _colours(self, cmap: str) -> Any:
        colours = self._cmaps.get(cmap)
        if colours is None:
            colours = self._cmaps[cmap] = self._colormaps[cmap].with_extremes(
                bad=(0.55, 0.55, 0.58))
        return colours

    def __call__(self, grid: np.ndarray, mask: np.ndarray, lo: float, hi: float, title: str,
                 cmap: str = "viridis") -> np.ndarray:
        if mask.shape != self.shape:
            raise ValueError(f"a painter for {self.shape} maps was given a {mask.shape} one")
        self._image.set_cmap(self._colours(cmap))
        self._image.set_data(np.ma.masked_where(~mask, grid))
        self._image.set_clim(lo, hi if hi > lo else lo + 1e-6)
        self._title.set_text(title)
        self._fig.canvas.draw()
        return np.asarray(self._fig.canvas.buffer_rgba())[..., :3].copy()


def value_image(grid: np.ndarray, mask: np.ndarray, lo: float, hi: float, title: str,
                cmap: str = "viridis") -> np.ndarray:
    """uint8 RGB [H, W, 3]: `grid` [h, w] in `cmap` on [lo, hi], masked cells grey, with a
    labelled colour bar and `title` (drawn by matplotlib, off screen), on a figure of its own
    (a recording keeps one :class:`ValuePainter` per shape instead)."""
    return ValuePainter(mask.shape)(grid, mask, lo, hi, title, cmap)


@dataclass(frozen=True)
class _Scan:
    """What :func:`_scan_rrd` found in an ``.rrd`` file."""

    end: int
    """The offset where its whole messages end."""
    ended: bool
    """Whether the end-of-stream message (with its whole footer) was reached."""
    messages: int
    """Whole messages before the end (or the tear)."""


def _scan_rrd(data: bytes) -> _Scan:
    """Walk an ``.rrd`` file's messages.

    The file is a 12-byte header, then messages ``[kind u64, length u64, payload]``; kind 0 ends
    the stream, its payload the footer (the file's manifest). A message running past the end of
    the file is torn; so is an end whose footer is cut short (the stream is then not ended)."""
    import struct

    off, n = 12, 0
    while off + 16 <= len(data):
        kind, length = struct.unpack_from("<QQ", data, off)
        if kind == 0:
            return _Scan(off, off + 16 + length <= len(data), n)
        if off + 16 + length > len(data):
            break
        off += 16 + length
        n += 1
    return _Scan(off, False, n)


def repair_rrd(path: Path) -> bool:
    """Cut a torn last message off an ``.rrd`` file (a run killed while writing); True if cut."""
    data = path.read_bytes()
    scan = _scan_rrd(data)
    if scan.ended or scan.end == len(data):
        return False
    with path.open("r+b") as fh:
        fh.truncate(scan.end)
    return True


def has_end(path: Path) -> bool:
    """Whether an ``.rrd`` file ends its stream (the end-of-stream message, which the SDK writes
    with the footer when it closes the file; a killed run's last segment lacks it)."""
    return _scan_rrd(path.read_bytes()).ended


def finish_rrd(path: Path, timeout: float = 120.0) -> bool:
    """Give a killed run's segment its end and footer, as a closed file has them: rewritten by
    ``rerun rrd optimize`` (same data, chunks compacted) into a temporary file that then
    replaces it. True if rewritten; False (the file left as it was, which the viewer still
    reads) when it needed nothing or the rewrite failed."""
    if has_end(path):
        return False
    return _optimize(path, timeout)


COMPACT_ABOVE = 256
"""A closed recording of more messages than this is compacted (:func:`compact_rrd`)."""


def compact_rrd(path: Path, timeout: float = 120.0) -> bool:
    """Merge a closed recording's many small chunks (the writer sends one every 2 s, per entity)
    into few large ones with ``rerun rrd optimize``: the same data, a third of the size, and it
    loads in the web viewer under software rendering in about a third of the time (39 s instead
    of 102 s for a 21-iteration maze2 recording; results/example-recording). Files of at most
    :data:`COMPACT_ABOVE` messages are left as they are. True if rewritten; False (the file
    as it was) when it was small or the rewrite failed. An OSError when the file does not end
    its stream (its writer could not finish it)."""
    scan = _scan_rrd(path.read_bytes())
    if not scan.ended:
        raise OSError(errno.EIO, "the recording was cut short: its writer could not end the "
                      "file (a full disk, a quota or a file-size limit?)", str(path))
    if scan.messages <= COMPACT_ABOVE:
        return False
    return _optimize(path, timeout)


def _optimize(path: Path, timeout: float) -> bool:
    """Rewrite `path` with ``rerun rrd optimize`` through a temporary file that replaces it only
    when the rewrite ended its stream; True if replaced."""
    import subprocess

    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        done = subprocess.run([*_rerun(), "rrd", "optimize", "--continue-on-error", str(path),
                               "-o", str(tmp)], capture_output=True, timeout=timeout)
        if done.returncode != 0 or not tmp.exists() or not has_end(tmp):
            return False
        os.replace(tmp, path)
        return True
    except (OSError, subprocess.SubprocessError):
        return False
    finally:  # (also when interrupted: the original stays, the half-written copy goes)
        tmp.unlink(missing_ok=True)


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
