import numpy as np
from rerun.chunk import RrdReader

from mtirl.record import read_metrics, read_scalars
from mtirl.runner import execute, resolve


def test_recording_holds_the_logged_values(tmp_path):
    spec = resolve("sgail", "grid2", 0, {"run.envs_per_task": "4", "run.eval_every": "2",
                                         "run.value_map_every": "2"}, iterations=4)
    summary = execute(spec, tmp_path)
    folder = tmp_path / "grid2" / "sgail" / "seed0"
    rows = read_metrics(folder / "metrics.jsonl")
    scalars = read_scalars(folder / "recording.rrd")
    assert [v for _, v in scalars["/train/disc/loss"]] == [r["disc/loss"] for r in rows]
    assert [t for t, _ in scalars["/train/disc/loss"]] == [0, 1, 2, 3]
    evals = scalars["/eval/bottom_left/success"]
    assert evals == [(r["iteration"], r["eval/bottom_left/success"])
                     for r in rows if "eval/bottom_left/success" in r]
    assert [t for t, _ in evals] == [0, 2, 3]
    entities = {}
    for chunk in RrdReader(str(folder / "recording.rrd")).stream():
        entities.setdefault(str(chunk.entity_path), []).append(chunk.to_record_batch())
    # rollouts as line strips over the scene, value maps as images
    assert "/rollouts/top_right/paths" in entities
    assert "/rollouts/top_right/scene/obstacles" in entities
    strips = entities["/rollouts/top_right/paths"][0]
    assert any("LineStrips2D" in name for name in strips.schema.names)
    assert "/value/bottom_left" in entities
    assert any("Image" in name for name in entities["/value/bottom_left"][0].schema.names)
    assert summary["recording"].endswith("recording.rrd")
    assert np.isfinite([r["disc/loss"] for r in rows]).all()


def test_compacting_a_recording_keeps_every_row_and_the_layout(tmp_path, monkeypatch):
    """A closed recording is rewritten with ``rerun rrd optimize`` (few large chunks instead of
    many small ones): every entity, every scalar at every iteration, every image and the
    blueprint come through unchanged."""
    import shutil

    from mtirl import record

    spec = resolve("sgail", "grid2", 0, {"run.envs_per_task": "4", "run.eval_every": "2",
                                         "run.value_map_every": "2"}, iterations=3)
    monkeypatch.setattr(record, "COMPACT_ABOVE", 10**9)  # the run leaves its file as written
    execute(spec, tmp_path)
    raw = tmp_path / "grid2" / "sgail" / "seed0" / "recording.rrd"
    copy = tmp_path / "compacted.rrd"
    shutil.copy(raw, copy)
    monkeypatch.setattr(record, "COMPACT_ABOVE", 0)
    assert record.compact_rrd(copy)
    assert record.has_end(copy)

    def rows(path):
        out = {}
        for chunk in RrdReader(str(path)).stream():
            batch = chunk.to_record_batch()
            keep = [n for n in batch.schema.names if ":" in n or n in ("iteration", "frame")]
            for row in batch.select(keep).to_pylist():
                out.setdefault(str(chunk.entity_path), []).append(repr(sorted(row.items())))
        return {k: sorted(v) for k, v in out.items()}

    before, after = rows(raw), rows(copy)
    assert before.keys() == after.keys() and "/value/top_right" in after
    assert before == after
    assert read_scalars(raw) == read_scalars(copy)
    assert record.read_tree(raw) == record.read_tree(copy)
    assert record._scan_rrd(copy.read_bytes()).messages < record._scan_rrd(raw.read_bytes()).messages
