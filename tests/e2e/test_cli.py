import json

import pytest
from typer.testing import CliRunner

from mtirl.cli import app
from mtirl.record import read_metrics

runner = CliRunner()


def test_list_shows_builtins():
    result = runner.invoke(app, ["list"], terminal_width=200)
    assert result.exit_code == 0, result.output
    assert "sgail" in result.output and "grid2" in result.output
    # descriptions come from the class docstrings, read without importing
    assert "two-goal" in result.output
    assert "--check" in result.output
    result = runner.invoke(app, ["list", "--check"], terminal_width=200)
    assert result.exit_code == 0, result.output
    assert "ok" in result.output and "broken" not in result.output


def test_list_without_check_imports_neither_torch_nor_any_plugin():
    import subprocess
    import sys

    code = ("import sys\nfrom typer.testing import CliRunner\nfrom mtirl.cli import app\n"
            "r = CliRunner().invoke(app, ['list'])\nassert r.exit_code == 0, r.output\n"
            "heavy = [m for m in ('torch', 'gymnasium', 'mujoco', 'rerun', 'mtirl.api', "
            "'mtirl_plugins.sgail', 'mtirl_tasks.grid2') if m in sys.modules]\n"
            "print('HEAVY', heavy)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "HEAVY []" in out.stdout, out.stdout + out.stderr


def test_check_runs_a_suites_checks_and_says_how_many_passed():
    result = runner.invoke(app, ["check", "grid2"], terminal_width=200)
    assert result.exit_code == 0, result.output
    assert "the expert achieves every task" in result.output and " 0 failed" in result.output


def test_describe_prints_fields_with_defaults_and_docs():
    result = runner.invoke(app, ["describe", "sgail"], terminal_width=200)
    assert result.exit_code == 0, result.output
    assert "beta" in result.output and "0.9" in result.output and "generator.max_kl" in result.output
    result = runner.invoke(app, ["describe", "run"], terminal_width=200)
    assert result.exit_code == 0 and "envs_per_task" in result.output


def test_unknown_algorithm_is_a_one_line_error_with_suggestions(tmp_path):
    result = runner.invoke(app, ["run", "--algo", "sgal", "--out", str(tmp_path)])
    assert result.exit_code == 2
    assert "unknown algorithm 'sgal'" in result.output and "Did you mean sgail" in result.output
    assert "Traceback" not in result.output
    assert not any(tmp_path.iterdir()), "nothing is written for bad input"


def test_bad_set_value_is_refused(tmp_path):
    result = runner.invoke(app, ["run", "--set", "beta=2", "--out", str(tmp_path)])
    assert result.exit_code == 2 and "out of range" in result.output
    result = runner.invoke(app, ["run", "--set", "run.iteratons=3", "--out", str(tmp_path)])
    assert result.exit_code == 2 and "did you mean run.iterations" in result.output


def test_demos_command_caches_expert_demonstrations():
    result = runner.invoke(app, ["demos", "--suite", "grid2", "--set", "run.demos=4"],
                           terminal_width=200)
    assert result.exit_code == 0, result.output
    assert "bottom_left" in result.output and ".npz" in result.output


def test_run_writes_the_run_folder_and_refuses_to_overwrite(tmp_path):
    args = ["run", "--algo", "sgail", "--suite", "grid2", "--seed", "3", "--iterations", "3",
            "--set", "run.envs_per_task=4", "--set", "run.eval_every=2", "--out", str(tmp_path)]
    result = runner.invoke(app, args, terminal_width=200)
    assert result.exit_code == 0, result.output
    folder = tmp_path / "grid2" / "sgail" / "seed3"
    assert "final evaluation" in result.output
    assert f"mtirl view {folder}" in result.output.replace("\n", "")  # how to open the recording
    assert (folder / "recording.rrd").is_file()
    config = json.loads((folder / "config.json").read_text())
    assert config["run"]["iterations"] == 3 and config["run"]["envs_per_task"] == 4
    rows = read_metrics(folder / "metrics.jsonl")
    assert [r["iteration"] for r in rows] == [0, 1, 2]
    assert "eval/top_right/success" in rows[0] and "eval/top_right/success" not in rows[1]
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["status"] == "complete" and summary["iterations"] == 3
    before = (folder / "metrics.jsonl").read_bytes()
    again = runner.invoke(app, args)
    assert again.exit_code == 2 and "already holds" in again.output
    assert (folder / "metrics.jsonl").read_bytes() == before


def _register_grid2_variant(monkeypatch, tmp_path, name: str, module: str, cls: str,
                            body: str) -> None:
    """Register suite `name`: a Grid2 subclass `cls` with class body `body`, in a module written
    to `tmp_path` and found through the mtirl.suites entry points."""
    import importlib.metadata as md

    from mtirl import registry

    (tmp_path / f"{module}.py").write_text(
        f"from mtirl_tasks.grid2 import Grid2\n\n\nclass {cls}(Grid2):\n    {body}\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    real = registry._entry_points
    extra = [md.EntryPoint(name, f"{module}:{cls}", "mtirl.suites")]
    monkeypatch.setattr(registry, "_entry_points",
                        lambda group: real(group) + (extra if group == "mtirl.suites" else []))


def test_demos_resolves_like_run_with_the_suites_run_defaults(monkeypatch, tmp_path):
    import sys

    _register_grid2_variant(monkeypatch, tmp_path, "grid2-few", "fewdemos_mod", "FewDemos",
                            "run_defaults = {'demos': 3}")
    try:
        result = runner.invoke(app, ["demos", "--suite", "grid2-few"], terminal_width=300)
        assert result.exit_code == 0, result.output
        # 3 episodes per task: the suite's run default, as `mtirl run` would use
        assert "3per-task" in result.output.splitlines()[-1]
        result = runner.invoke(app, ["demos", "--suite", "grid2-few", "--set", "run.demos=2"],
                               terminal_width=300)
        assert "2per-task" in result.output.splitlines()[-1]
    finally:
        sys.modules.pop("fewdemos_mod", None)


def test_a_suites_algorithm_defaults_apply_where_the_key_exists(monkeypatch, tmp_path):
    import sys

    from mtirl.errors import ConfigError
    from mtirl.runner import resolve

    _register_grid2_variant(monkeypatch, tmp_path, "grid2-slow", "slowdisc_mod", "SlowDisc",
                            "algo_defaults = {'disc_lr': '1e-4', 'beta': '0.5'}")
    try:
        sgail = resolve("sgail", "grid2-slow", 0, {})
        assert sgail.algo_config.disc_lr == 1e-4 and sgail.algo_config.beta == 0.5
        assert sgail.resolved()["algorithm"]["disc_lr"] == 1e-4  # recorded in config.json
        gail = resolve("gail", "grid2-slow", 0, {})  # GAIL has disc_lr but no beta
        assert gail.algo_config.disc_lr == 1e-4 and not hasattr(gail.algo_config, "beta")
        bc = resolve("bc", "grid2-slow", 0, {})  # neither key: BC's own config
        assert bc.algo_config == resolve("bc", "grid2", 0, {}).algo_config
        assert resolve("sgail", "grid2-slow", 0, {"disc_lr": "3e-4"}).algo_config.disc_lr == 3e-4
        assert resolve("sgail", "grid2", 0, {}).algo_config.disc_lr == 1e-3  # others untouched
        with pytest.raises(ConfigError):
            resolve("sgail", "grid2-slow", 0, {"disc_lr": "-1"})
    finally:
        sys.modules.pop("slowdisc_mod", None)
