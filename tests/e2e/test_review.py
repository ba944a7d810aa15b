"""The recording as a reviewer opens it, read back from the file: an application id per suite,
the run's name, views by quantity (success per task on a 0-1 axis in the task colours), every
rendered episode its own entity on the frame timeline, value maps with their scale drawn in;
then ``mtirl compare`` over a small matrix and ``mtirl view`` (its command, its refusal without
a display, and the web viewer it serves)."""

import os
import socket
import subprocess
import sys
import time
import urllib.request

import numpy as np
import pytest
from rerun.chunk import RrdReader

from mtirl.record import read_layout, read_tree
from mtirl.runner import execute, resolve

SMALL = {"run.envs_per_task": "4", "run.eval_every": "2", "run.eval_trials": "4",
         "run.value_map_every": "3", "run.sinks": "rerun"}


def chunks(path):
    out = {}
    for chunk in RrdReader(str(path)).stream():
        out.setdefault(str(chunk.entity_path), []).append(chunk.to_record_batch())
    return out


def column(batches, name):
    return [v for b in batches if name in b.schema.names for v in b.column(name).to_pylist()]


def unpack(rgba):
    return tuple((rgba >> s) & 255 for s in (24, 16, 8, 0))


@pytest.fixture(scope="module")
def grid_and_reacher(tmp_path_factory):
    out = tmp_path_factory.mktemp("review")
    execute(resolve("sgail", "grid2", 0, SMALL, iterations=4), out)
    execute(resolve("sgail", "reacher2", 0, SMALL | {
        "run.render_every": "3", "suite.render_size": "32", "suite.horizon": "10"},
        iterations=4), out)
    return out


def test_each_suite_has_its_application_id_and_the_run_its_name(grid_and_reacher):
    for suite in ("grid2", "reacher2"):
        path = grid_and_reacher / suite / "sgail" / "seed0" / "recording.rrd"
        reader = RrdReader(str(path))
        assert [s.application_id for s in reader.recordings()] == [f"mtirl-{suite}"]
        assert {s.application_id for s in reader.blueprints()} == {f"mtirl-{suite}"}
        names = column(chunks(path)["/__properties"], "RecordingInfo:name")
        assert names == [[f"sgail on {suite}, seed 0"]]


def test_views_by_quantity_with_success_on_a_unit_axis_in_task_colours(grid_and_reacher):
    from mtirl_tasks.grid2 import TASKS

    path = grid_and_reacher / "grid2" / "sgail" / "seed0" / "recording.rrd"
    views = {v["name"]: v for v in read_layout(path)}
    success = views["greedy success"]
    assert success["kind"] == "TimeSeries"
    assert sorted(success["contents"]) == ["+ /eval/bottom_left/success", "+ /eval/top_right/success"]
    # returns, the generator's value loss and its KL each have their own view (own y range)
    assert views["return"]["contents"] == ["+ /eval/bottom_left/return", "+ /eval/top_right/return"]
    assert views["gen/value_loss"]["contents"] == ["+ /train/gen/value_loss"]
    assert views["gen/kl"]["contents"] == ["+ /train/gen/kl"]
    assert views["beta"]["contents"] == ["+ /train/beta"]  # recorded and shown
    assert "reward epic" in views and "V(s, c=top_right)" in views
    found = chunks(path)
    for task in TASKS:
        series = found[f"/eval/{task.name}/success"]
        assert [unpack(c[0]) for c in column(series, "SeriesLines:colors")] == [(*task.color, 255)]
        assert column(series, "SeriesLines:names") == [[task.name]]
    # the training success of each task is /train/<task>/success, not /train/train/...
    assert "/train/top_right/success" in found
    assert not any(e.startswith("/train/train/") for e in found)
    # the 0-1 axis is stored with the success view
    reader = RrdReader(str(path))
    ranges = [v for s in reader.blueprints() for c in reader.stream(store=s)
              if str(c.entity_path).endswith("/ScalarAxis")
              for v in c.to_record_batch().column("ScalarAxis:range").to_pylist()]
    assert any(np.allclose(np.ravel(r), [-0.05, 1.05]) for r in ranges)
    # success and the discriminator's accuracy on that axis (the viewer's own range left a small
    # accuracy plot without a y label); a loss keeps the viewer's range
    for name in ("greedy success", "success sampled", "disc/accuracy"):
        assert views[name]["y_range"] == pytest.approx((-0.05, 1.05)), name
    assert "y_range" not in views["disc/loss"] and "y_range" not in views["return"]


def test_every_rendered_episode_is_its_own_entity_on_the_frame_timeline(grid_and_reacher):
    path = grid_and_reacher / "reacher2" / "sgail" / "seed0" / "recording.rrd"
    found = chunks(path)
    for task in ("red", "blue"):
        for it in (0, 3):  # render_every 3 over 4 iterations: iterations 0 and 3 (the last)
            batches = found[f"/render/{task}/iteration_{it}"]
            frames = column(batches, "frame")
            assert sorted(frames) == list(range(11)), frames  # the start and 10 steps
            assert set(column(batches, "iteration")) == {it}
    views = {v["name"]: v for v in read_layout(path)}
    for name in ("episode: red, iteration 0", "episode: red, iteration 3", "red, iteration 0",
                 "blue, iteration 3"):
        assert name in views, sorted(views)
    assert views["episode: blue, iteration 0"]["origin"] == "/render/blue/iteration_0"
    assert views["final distance (m)"]["contents"] == ["+ /eval/blue/final_distance",
                                                        "+ /eval/red/final_distance"]


def test_value_maps_carry_their_colour_scale(grid_and_reacher):
    path = grid_and_reacher / "grid2" / "sgail" / "seed0" / "recording.rrd"
    found = chunks(path)
    formats = column(found["/value/top_right"], "Image:format")
    assert formats, "no value image"
    width, height = formats[0][0]["width"], formats[0][0]["height"]
    assert width > 200 and height > 200  # drawn with its colour bar, not the bare 11 x 11 lattice
    assert not any(e.startswith("/value/top_right/range") for e in found)


def test_walls_are_filled_and_failures_marked_where_they_ended(grid_and_reacher):
    """The viewer draws a 2-D box as its outline: each obstacle is drawn inset by a quarter of its
    shorter side with an outline half that side wide, which covers it exactly."""
    from mtirl_tasks.grid2 import Grid2

    scene = Grid2().scene()
    path = grid_and_reacher / "grid2" / "sgail" / "seed0" / "recording.rrd"
    found = chunks(path)
    batches = found["/rollouts/top_right/scene/obstacles"]
    half = np.array(column(batches, "Boxes2D:half_sizes")[0])  # the one static row
    centres = np.array(column(batches, "Boxes2D:centers")[0])
    radii = np.array(column(batches, "Boxes2D:radii")[0])
    assert len(radii) == len(scene.obstacles) > 0
    outer = np.concatenate([centres - half - radii[:, None], centres + half + radii[:, None]], 1)
    want = np.stack([scene.obstacles[:, 0], -(scene.obstacles[:, 1] + scene.obstacles[:, 3]),
                     scene.obstacles[:, 0] + scene.obstacles[:, 2], -scene.obstacles[:, 1]], 1)
    np.testing.assert_allclose(outer, want, atol=1e-6)  # the outline covers the whole box
    np.testing.assert_allclose(half.min(1), radii, atol=1e-6)  # and leaves no hole inside
    # every failed greedy episode gets a marker at its last position (4 iterations: some fail)
    ends = [e for e in found if e.endswith("/failed_ends")]
    assert sorted(ends) == ["/rollouts/bottom_left/failed_ends", "/rollouts/top_right/failed_ends"]


def test_value_maps_show_where_the_tasks_differ_and_what_v_has_seen(grid_and_reacher):
    path = grid_and_reacher / "grid2" / "sgail" / "seed0" / "recording.rrd"
    found = chunks(path)
    for task in ("bottom_left", "top_right"):
        assert column(found[f"/value_difference/{task}"], "Image:format")
    note = column(found["/value_note"], "TextDocument:text")
    assert note and "visited" in note[0][0] and "extrapolation" in note[0][0]
    views = {v["name"]: v for v in read_layout(path)}
    assert views["V(s, c=top_right) - mean"]["origin"] == "/value_difference/top_right"
    assert views["about these maps"]["origin"] == "/value_note"


def test_no_view_of_a_blueprint_is_empty(grid_and_reacher):
    """Every view of the layout shows something the recording holds: its origin, or each of
    its contents, is an entity (or the parent of one) that was logged."""
    for suite in ("grid2", "reacher2"):
        path = grid_and_reacher / suite / "sgail" / "seed0" / "recording.rrd"
        logged = set(chunks(path))
        for view in read_layout(path):
            wanted = [c.removeprefix("+ ") for c in view["contents"] if c.startswith("+ ")] \
                if view["kind"] == "TimeSeries" else [view["origin"]]
            for w in wanted:
                w = w.removesuffix("/**")
                assert any(e == w or e.startswith(w + "/") for e in logged), (suite, view["name"], w)


def walk(node):
    """Every view of a layout tree in its order on screen, and every container."""
    if "children" not in node:
        return [node], []
    views, containers = [], [node]
    for child in node["children"]:
        v, c = walk(child)
        views += v
        containers += c
    return views, containers


def test_one_task_order_in_every_view(grid_and_reacher):
    """reacher2's tasks are red (index 0) and blue: the viewer lists a plot's series by entity
    path (blue first), so the rollouts, the episodes and every plot's contents list blue first
    too; each task's line is wider than the next one's, so coinciding curves all show."""
    path = grid_and_reacher / "reacher2" / "sgail" / "seed0" / "recording.rrd"
    views, _ = walk(read_tree(path))
    order = {"blue": 0, "red": 1}
    for prefix in ("rollouts: ", "episode: ", ""):
        named = [v["name"].removeprefix(prefix).split(",")[0] for v in views
                 if v["kind"] == "2D" and v["name"].startswith(prefix)
                 and v["name"].removeprefix(prefix).split(",")[0] in order]
        assert named and named == sorted(named, key=order.get), (prefix, named)
    plots = [v for v in views if v["kind"] == "TimeSeries" and len(v["contents"]) > 1]
    assert plots
    for v in plots:
        assert v["contents"] == sorted(v["contents"]), v
    found = chunks(path)
    widths = {t: column(found[f"/eval/{t}/success"], "SeriesLines:widths") for t in order}
    assert widths["blue"][0][0] > widths["red"][0][0] > 0


def test_no_grid_leaves_an_empty_cell(grid_and_reacher):
    """Small plots are laid out in rows that each fill the width; the only grid (the episodes
    tab) is full: tasks x rendered iterations."""
    for suite in ("grid2", "reacher2"):
        path = grid_and_reacher / suite / "sgail" / "seed0" / "recording.rrd"
        _, containers = walk(read_tree(path))
        for c in containers:
            if c["kind"] == "Grid":
                assert c["grid_columns"] and len(c["children"]) % c["grid_columns"] == 0, c["name"]
            assert c["children"], c["name"]  # and no container without views


@pytest.fixture(scope="module")
def small_matrix(tmp_path_factory):
    out = tmp_path_factory.mktemp("matrix")
    tiny = {"run.envs_per_task": "4", "run.eval_every": "1", "run.eval_trials": "4",
            "run.eval_all_starts": "false", "run.sinks": ""}
    for algo in ("sgail", "airl"):
        for seed in (0, 1, 2):
            execute(resolve(algo, "grid2", seed, tiny, iterations=3), out)
    return out


def test_compare_writes_one_recording_of_the_matrix(small_matrix):
    from mtirl.record import read_metrics

    done = subprocess.run([sys.executable, "-m", "mtirl.cli", "compare", str(small_matrix)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "sgail (3 seeds)" in done.stdout and "airl (3 seeds)" in done.stdout
    path = small_matrix / "compare.rrd"
    found = chunks(path)
    # the mean over seeds and the band from the worst to the best seed, per algorithm and task
    rows = {seed: read_metrics(small_matrix / "grid2" / "sgail" / f"seed{seed}" / "metrics.jsonl")
            for seed in (0, 1, 2)}
    want = [np.mean([rows[s][i]["eval/top_right/success"] for s in rows]) for i in range(3)]
    got = column(found["/success/grid2/top_right/sgail/mean"], "Scalars:scalars")
    np.testing.assert_allclose([v[0] for v in got if v], want)
    worst = column(found["/success/grid2/top_right/sgail/worst"], "Scalars:scalars")
    np.testing.assert_allclose([v[0] for v in worst if v],
                               [min(rows[s][i]["eval/top_right/success"] for s in rows)
                                for i in range(3)])
    colours = {algo: column(found[f"/success/grid2/top_right/{algo}/mean"], "SeriesLines:colors")
               for algo in ("sgail", "airl")}
    assert colours["sgail"] != colours["airl"]  # coloured by algorithm
    for seed in (0, 1, 2):
        assert f"/seeds/grid2/bottom_left/airl/seed{seed}" in found
    views = {v["name"]: v for v in read_layout(path)}
    assert views["grid2 top_right: success"]["origin"] == "/success/grid2/top_right"
    assert RrdReader(str(path)).recordings()[0].application_id == "mtirl-compare"


def test_compare_refuses_a_folder_without_runs(tmp_path):
    done = subprocess.run([sys.executable, "-m", "mtirl.cli", "compare", str(tmp_path)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "no evaluated runs" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert not any(tmp_path.iterdir())


def test_view_opens_every_recording_and_needs_a_display_or_web(grid_and_reacher):
    dry = subprocess.run([sys.executable, "-m", "mtirl.cli", "view", str(grid_and_reacher),
                          "--dry-run"], capture_output=True, text=True, timeout=60)
    assert dry.returncode == 0, dry.stderr
    assert "grid2/sgail/seed0/recording.rrd" in dry.stdout
    assert "reacher2/sgail/seed0/recording.rrd" in dry.stdout
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    if sys.platform == "linux":
        native = subprocess.run([sys.executable, "-m", "mtirl.cli", "view", str(grid_and_reacher)],
                                capture_output=True, text=True, timeout=60, env=env)
        assert native.returncode == 2
        assert "--web" in native.stderr and len(native.stderr.strip().splitlines()) == 1


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_view_web_serves_the_viewer(grid_and_reacher):
    port, web_port = free_port(), free_port()
    proc = subprocess.Popen([sys.executable, "-m", "mtirl.cli", "view", str(grid_and_reacher),
                             "--web", "--port", str(port), "--web-port", str(web_port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        page = None
        for _ in range(100):
            try:
                page = urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=2).read()
                break
            except OSError:
                time.sleep(0.3)
        assert page is not None and b"<html" in page.lower()
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=20)
    assert f"127.0.0.1:{web_port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{port}%2Fproxy" in out
