"""Tiny CLI runs: plain progress lines in a log, the demonstrations line, matrix --iterations."""

import json
import re

from typer.testing import CliRunner

from mtirl.cli import app
from mtirl.record import read_metrics

runner = CliRunner()
TINY = ["--set", "run.envs_per_task=4", "--set", "run.eval_trials=4"]


def test_run_into_a_log_prints_a_plain_line_per_evaluation(tmp_path, monkeypatch):
    monkeypatch.setenv("MTIRL_CACHE", str(tmp_path / "cache"))
    # CliRunner's stdout is not a terminal, as with `mtirl run > log`
    result = runner.invoke(app, ["run", "--suite", "grid2", "--iterations", "2", *TINY,
                                 "--set", "run.eval_every=1", "--out", str(tmp_path / "runs")],
                           terminal_width=200)
    assert result.exit_code == 0, result.output
    lines = [ln for ln in result.output.splitlines() if ln.startswith("iteration ")]
    assert len(lines) == 2, result.output
    for it, line in enumerate(lines):
        assert re.fullmatch(rf"iteration {it}/2  env steps [\d,]+  bottom_left \d/4  top_right \d/4"
                            r"  \d+\.\d s", line), line
    # the lines come before the final table, not with it
    assert result.output.index(lines[-1]) < result.output.index("final evaluation")
    assert f"demonstrations: {tmp_path / 'cache'}" in result.output
    assert "$MTIRL_CACHE" in result.output


def test_matrix_iterations_option_wins_over_the_set_for_every_cell(tmp_path, monkeypatch):
    monkeypatch.setenv("MTIRL_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "mx"
    result = runner.invoke(app, ["matrix", "--algos", "bc", "--suites", "grid2", "--seeds", "0",
                                 "--iterations", "1", *TINY, "--set", "run.iterations=5",
                                 "--jobs", "1", "--out", str(out)])
    assert result.exit_code == 0, result.output
    cell = out / "grid2" / "bc" / "seed0"
    assert json.loads((cell / "config.json").read_text())["run"]["iterations"] == 1
    assert len(read_metrics(cell / "metrics.jsonl")) == 1
