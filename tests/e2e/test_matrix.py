import json

import numpy as np
import pytest
from typer.testing import CliRunner

from mtirl.cli import app
from mtirl.errors import ConfigError
from mtirl.matrix import Cell, Variant, config_differences, parse_seeds, run_matrix, write_index

runner = CliRunner()
SHORT = {"run.iterations": "2", "run.envs_per_task": "4", "run.eval_every": "1",
         "run.eval_all_starts": "false"}


def test_seed_ranges():
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4] and parse_seeds("3") == [3]
    assert parse_seeds("1,5-6") == [1, 5, 6]
    for bad in ("3-1", "x", "-2", "1,1"):
        with pytest.raises(ConfigError):
            parse_seeds(bad)


def test_config_differences_name_each_dotted_key_and_an_absent_one():
    stored = {"run": {"iterations": 3, "seed": 0}, "generator": {"hidden": [64, 64]}}
    resolved = {"run": {"iterations": 2, "seed": 0},
                "generator": {"hidden": [64, 64], "fvp": "auto"}}
    assert config_differences(stored, resolved) == [
        'generator.fvp: (absent) -> "auto"', "run.iterations: 3 -> 2"]
    assert config_differences(stored, stored) == []
    # a section that is a value on one side and a table on the other is one difference
    assert config_differences({"a": 1}, {"a": {"b": 1}}) == ['a: 1 -> {"b": 1}']


def test_failing_cell_is_recorded_and_the_rest_complete_then_rerun_skips(tmp_path):
    good = Variant("sgail", "sgail")
    # a learning rate this large overflows the optimiser: the run raises at its first update
    bad = Variant("sgail-diverges", "sgail", {"disc_lr": "1e38", "generator.value_lr": "1e38"})
    cells = [Cell(v, "grid2", s, {**SHORT, **v.overrides}) for v in (good, bad) for s in (0, 1)]
    results = run_matrix(cells, tmp_path, jobs=2)
    status = {r["cell"]: r["status"] for r in results}
    assert status == {"grid2/sgail/seed0": "complete", "grid2/sgail/seed1": "complete",
                      "grid2/sgail-diverges/seed0": "failed", "grid2/sgail-diverges/seed1": "failed"}
    err = (tmp_path / "grid2" / "sgail-diverges" / "seed0" / "error.txt").read_text()
    # torch's overflow, reported as the numerical fault it is (with the traceback kept here)
    assert err.startswith("FloatingPointError: value cannot be converted") and "Traceback" in err
    write_index(tmp_path, cells, results)
    index = json.loads((tmp_path / "matrix.json").read_text())
    assert sorted(e["status"] for e in index) == ["complete", "complete", "failed", "failed"]

    before = (tmp_path / "grid2" / "sgail" / "seed0" / "metrics.jsonl").stat().st_mtime_ns
    again = run_matrix(cells, tmp_path, jobs=1)
    status = {r["cell"]: r["status"] for r in again}
    assert status["grid2/sgail/seed0"] == "skipped" and status["grid2/sgail/seed1"] == "skipped"
    assert status["grid2/sgail-diverges/seed0"] == "failed"
    assert (tmp_path / "grid2" / "sgail" / "seed0" / "metrics.jsonl").stat().st_mtime_ns == before


def test_matrix_file_variants_and_report(tmp_path):
    spec = tmp_path / "m.toml"
    spec.write_text("""
[matrix]
suites = ["grid2"]
seeds = "0-2"
set = { "run.iterations" = 3, "run.envs_per_task" = 4, "run.eval_every" = 1, "run.eval_trials" = 8, \
"run.eval_all_starts" = false, "run.sinks" = "" }

[variants.sgail]
algo = "sgail"
set = { beta = 0.0 }

[variants.sgail-erc]
algo = "sgail"
set = { beta = 0.9, beta_end = 0.6 }

[variants.bc]
algo = "bc"
""")
    out = tmp_path / "mx"
    result = runner.invoke(app, ["matrix", "--file", str(spec), "--jobs", "1", "--out", str(out)])
    assert result.exit_code == 0, result.output
    cfg = json.loads((out / "grid2" / "sgail-erc" / "seed1" / "config.json").read_text())
    assert cfg["algorithm"]["beta"] == 0.9 and cfg["algorithm"]["beta_end"] == 0.6
    assert cfg["run"]["iterations"] == 3 and cfg["label"] == "sgail-erc"
    result = runner.invoke(app, ["report", str(out)], terminal_width=250)
    assert result.exit_code == 0, result.output
    assert (out / "curves.png").stat().st_size > 10_000
    import csv

    rows = list(csv.DictReader((out / "table.csv").open()))
    row = next(r for r in rows if r["variant"] == "bc" and r["task"] == "top_right"
               and "random" in r["measure"])
    finals = [json.loads((out / "grid2" / "bc" / f"seed{k}" / "summary.json").read_text())
              ["final"]["top_right"]["success"] for k in range(3)]
    assert float(row["mean"]) == pytest.approx(np.mean(finals))
    assert float(row["ci_low"]) <= float(row["mean"]) <= float(row["ci_high"])
    assert int(row["seeds"]) == 3


def test_matrix_refuses_bad_input_before_running(tmp_path):
    result = runner.invoke(app, ["matrix", "--algos", "sgail,nope", "--out", str(tmp_path / "m")])
    assert result.exit_code == 2 and "unknown algorithm 'nope'" in result.output
    result = runner.invoke(app, ["matrix", "--algos", "sgail", "--seeds", "3-1",
                                 "--out", str(tmp_path / "m")])
    assert result.exit_code == 2 and "empty" in result.output
    assert not (tmp_path / "m").exists()


def test_dotted_variant_name_gets_a_quoting_hint(tmp_path):
    from mtirl.matrix import load_matrix_file

    path = tmp_path / "m.toml"
    path.write_text('[variants.sgail-b0.9]\nalgo = "sgail"\n')
    with pytest.raises(ConfigError, match=r'quote the name, \[variants."sgail-b0.9"\]'):
        load_matrix_file(path)
    path.write_text('[variants."sgail-b0.9"]\nalgo = "sgail"\nset = { beta = 0.9 }\n')
    variants, *_ = load_matrix_file(path)
    assert variants[0].name == "sgail-b0.9" and variants[0].overrides == {"beta": "0.9"}


def test_demo_counts_parse_and_name_their_variants():
    from mtirl.matrix import demo_variants, parse_demo_counts

    assert parse_demo_counts("1, 4,30") == [1, 4, 30]
    for bad in ("0", "x", "1,1", "-3", "2.5", ""):
        with pytest.raises(ConfigError, match="--demos"):
            parse_demo_counts(bad)
    out = demo_variants([Variant("sgail-warm", "sgail", {"generator.init": "bc", "run.demos": "9"})],
                        [1, 30])
    assert [(v.name, v.algo, dict(v.overrides)) for v in out] == [
        ("sgail-warm-demos1", "sgail", {"generator.init": "bc", "run.demos": "1"}),
        ("sgail-warm-demos30", "sgail", {"generator.init": "bc", "run.demos": "30"})]


def test_matrix_demos_axis_folders_and_report(tmp_path):
    out = tmp_path / "mx"
    args = ["matrix", "--algos", "bc", "--demos", "1,5", "--seeds", "0-1", "--iterations", "2",
            "--set", "run.eval_all_starts=false", "--jobs", "1", "--out", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    for n in (1, 5):
        cfg = json.loads((out / "grid2" / f"bc-demos{n}" / "seed1" / "config.json").read_text())
        assert cfg["run"]["demos"] == n and cfg["label"] == f"bc-demos{n}"
    result = runner.invoke(app, ["report", str(out)], terminal_width=250)
    assert result.exit_code == 0, result.output
    import csv

    rows = list(csv.DictReader((out / "table.csv").open()))
    assert {(r["variant"], r["demos"]) for r in rows} == {("bc-demos1", "1"), ("bc-demos5", "5")}
    md = (out / "table.md").read_text()
    assert "| variant | suite | demos | task |" in md and "| bc-demos5 | grid2 | 5 | top_right |" in md
    bad = runner.invoke(app, ["matrix", "--algos", "bc", "--demos", "0,5", "--out", str(tmp_path / "b")])
    assert bad.exit_code == 2 and "--demos" in bad.output and not (tmp_path / "b").exists()
