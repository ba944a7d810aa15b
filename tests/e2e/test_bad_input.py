"""One line and exit code 2 for bad input the earlier rounds missed: the command line's own
errors, huge seed ranges, unknown matrix-file keys, non-finite settings and demonstrations,
unreadable metrics in a report, and compare aimed at a folder."""

import json

import numpy as np
import pytest
import torch
from helpers import assert_one_line, cli
from typer.testing import CliRunner

from mtirl.api import Trajectories
from mtirl.cli import app
from mtirl.demos import load_demos, validate_demos
from mtirl.errors import ConfigError, MtirlError
from mtirl.matrix import load_matrix_file

runner = CliRunner()
FAST = ["--set", "run.envs_per_task=4", "--set", "run.eval_trials=4",
        "--set", "run.eval_all_starts=false", "--set", "run.sinks="]


def test_command_line_errors_are_one_line():
    assert_one_line(cli("run", "--iterations", "abc"), 2, "--iterations", "abc", "--help")
    assert_one_line(cli("no-such-command"), 2, "no-such-command")
    assert_one_line(cli("matrix", "--algos", "sgail", "--seeds", "0-99999999999"), 2,
                    "at most 10,000 seeds")
    # a command's own exit code still comes through
    assert cli("--help").returncode == 0


@pytest.mark.parametrize("text, words", [
    ('[matrix]\nseed = "0-1"\n[variants.a]\nalgo = "sgail"\n', ("'seed'", "'seeds'")),
    ('[matrix]\nsett = {beta = 0.6}\n[variants.a]\nalgo = "sgail"\n', ("'sett'", "'set'")),
    ('[variants.a]\nalgo = "sgail"\nsets = {beta = 0.6}\n', ("'sets'", "'set'")),
    ('variants = 3\n', ("'variants' must be tables",)),
    ('[matrix]\nsuites = 3\n[variants.a]\nalgo = "sgail"\n', ("suites must be a list",)),
])
def test_matrix_file_keys_are_checked(tmp_path, text, words):
    path = tmp_path / "m.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_matrix_file(path)
    for w in words:
        assert w in str(err.value)


def test_a_matrix_file_may_name_its_suites_as_a_string(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text('[matrix]\nsuites = "grid2"\n[variants.a]\nalgo = "sgail"\n')
    _, suites, _, _ = load_matrix_file(path)
    assert suites == ["grid2"]


@pytest.mark.parametrize("setting", ["generator.max_kl=inf", "disc_lr=inf", "beta=nan"])
def test_non_finite_settings_are_refused(tmp_path, setting):
    result = runner.invoke(app, ["run", "--algo", "sgail", "--suite", "grid2", "--iterations",
                                 "1", "--out", str(tmp_path), "--set", setting])
    assert result.exit_code == 2 and "not a finite number" in result.output, result.output
    assert not list(tmp_path.rglob("*.jsonl"))


def test_a_finite_setting_that_overflows_float32_is_one_line(tmp_path):
    """disc_lr=1e38 passes the finiteness check, then overflows inside Adam's step."""
    done = cli("run", "--algo", "sgail", "--suite", "grid2", "--iterations", "1", "--out",
               str(tmp_path), "--set", "disc_lr=1e38", *FAST)
    assert_one_line(done, 1, "numerical fault", "overflow", "iteration 0")


def _trajectories(actions: torch.Tensor, obs_dim: int, n_tasks: int) -> Trajectories:
    t, n = actions.shape[:2]
    return Trajectories(obs=torch.zeros(t + 1, n, obs_dim), actions=actions,
                        task=torch.zeros(n, dtype=torch.int64), context=torch.zeros(n, n_tasks),
                        valid=torch.ones(t, n, dtype=torch.bool),
                        absorbing=torch.zeros(t + 1, n, dtype=torch.bool),
                        done=torch.zeros(t, n, dtype=torch.bool), reward=torch.zeros(t, n),
                        success=torch.zeros(n, dtype=torch.bool),
                        length=torch.full((n,), t, dtype=torch.int64))


def test_non_finite_continuous_demonstration_actions_are_refused(tmp_path):
    from mtirl_tasks.reacher2 import Reacher2

    suite = Reacher2()
    spec = suite.spec
    actions = torch.zeros(spec.horizon, 2, spec.action_dim)
    actions[3, 1, 0] = float("nan")
    demos = _trajectories(actions, spec.obs_dim, spec.n_tasks)
    with pytest.raises(MtirlError, match="actions hold NaN or infinity"):
        validate_demos(demos, suite, tmp_path / "d.npz")


def test_float_actions_in_a_discrete_demonstration_file_say_what_is_wrong(tmp_path):
    arrays = {k: v.numpy() for k, v in vars(_trajectories(
        torch.zeros(25, 2, dtype=torch.int64), 121, 2)).items()}
    arrays["actions"] = arrays["actions"].astype(np.float32)
    np.savez(tmp_path / "d.npz", **arrays)
    with pytest.raises(MtirlError, match="discrete actions are int64 indices"):
        load_demos(tmp_path / "d.npz")


def test_report_leaves_out_unreadable_metrics_and_names_a_missing_folder(tmp_path):
    out = tmp_path / "m"
    for seed in ("0", "1"):  # bc: no reward measures, so the report is quick
        done = runner.invoke(app, ["run", "--algo", "bc", "--suite", "grid2", "--iterations",
                                   "1", "--seed", seed, "--out", str(out), *FAST])
        assert done.exit_code == 0, done.output
    metrics = out / "grid2/bc/seed1/metrics.jsonl"
    metrics.write_text('{"iteration": 0, "torn\n')
    done = cli("report", str(out))
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr and "left out" in done.stderr
    table = (out / "table.md").read_text()
    assert "| bc | grid2 | 30 | all tasks | greedy, 4 random starts | 1 |" in table
    assert_one_line(cli("report", str(tmp_path / "nowhere")), 2, "does not exist")


def test_compare_refuses_a_folder_as_its_output_and_leaves_no_temporary(tmp_path):
    out = tmp_path / "m"
    done = runner.invoke(app, ["run", "--algo", "sgail", "--suite", "grid2", "--iterations", "1",
                               "--out", str(out), *FAST])
    assert done.exit_code == 0, done.output
    target = tmp_path / "adir"
    target.mkdir()
    assert_one_line(cli("compare", str(out), "--out", str(target), "--force"), 2, "is a folder")
    assert not (tmp_path / "adir.tmp").exists() and target.is_dir()
    assert json.loads((out / "grid2/sgail/seed0/summary.json").read_text())["status"] == "complete"


def test_retrain_names_an_uninstalled_suite_and_a_retrain_folder(tiny_run, tmp_path):
    import shutil

    copy = tmp_path / "run"
    shutil.copytree(tiny_run, copy)
    config = json.loads((copy / "config.json").read_text())
    config["suite"] = "grid-not-installed"
    (copy / "config.json").write_text(json.dumps(config))
    done = runner.invoke(app, ["retrain", str(copy)])
    assert done.exit_code == 2 and "lacks the key" not in done.output, done.output
    assert "grid-not-installed" in done.output and "installed" in done.output
    out = tmp_path / "re"
    ok = runner.invoke(app, ["retrain", str(tiny_run), "--iterations", "1", "--out", str(out),
                             "--set", "run.sinks="])
    assert ok.exit_code == 0, ok.output
    again = runner.invoke(app, ["retrain", str(out)])
    assert again.exit_code == 2 and "retrain's folder" in again.output, again.output


def test_a_numerical_fault_before_any_checkpoint_says_so(tmp_path, monkeypatch):
    from mtirl_plugins.sgail import SGAIL

    monkeypatch.setattr(SGAIL, "update", lambda self, expert, generated: {"disc/loss": float("nan")})
    done = runner.invoke(app, ["run", "--algo", "sgail", "--suite", "grid2", "--iterations", "3",
                               "--out", str(tmp_path), *FAST])
    assert done.exit_code == 1, done.output
    assert "disc/loss" in done.output
    assert "no checkpoint was written" in done.output and "is kept" not in done.output


def test_view_dry_run_quotes_paths(tmp_path):
    out = tmp_path / "a folder with spaces"
    done = runner.invoke(app, ["run", "--algo", "sgail", "--suite", "grid2", "--iterations", "1",
                               "--out", str(out), "--set", "run.envs_per_task=4",
                               "--set", "run.eval_trials=4", "--set", "run.eval_all_starts=false"])
    assert done.exit_code == 0, done.output
    printed = cli("view", str(out), "--dry-run").stdout.strip()
    import shlex

    parts = shlex.split(printed)
    assert any(p.endswith("recording.rrd") and " " in p for p in parts), printed


def test_a_piped_matrix_prints_one_line_per_cell(tmp_path):
    done = cli("matrix", "--algos", "sgail", "--suites", "grid2", "--seeds", "0-1",
               "--iterations", "1", "--jobs", "1", "--out", str(tmp_path), *FAST)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert "1/2 complete grid2/sgail/seed0" in lines and "2/2 complete grid2/sgail/seed1" in lines
    assert any(ln.startswith("matrix folder:") for ln in lines), done.stdout


def test_an_out_that_is_a_file_is_one_line(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    for args in (["run", "--algo", "sgail", "--iterations", "1", "--out", str(afile)],
                 ["run", "--algo", "sgail", "--iterations", "1", "--out", str(afile / "sub")],
                 ["matrix", "--algos", "sgail", "--iterations", "1", "--out", str(afile)]):
        assert_one_line(cli(*args), 2, "is a file")
    assert afile.read_text() == "x"


def test_a_read_only_out_is_one_line(tmp_path, tmpfs):
    """A folder on a read-only file system (root writes into a chmod 555 folder anyway)."""
    import os

    if os.geteuid() == 0:
        ro = tmpfs(1, read_only=True)
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
    try:
        for args in (["run", "--algo", "sgail", "--iterations", "1", "--out", str(ro), *FAST],
                     ["matrix", "--algos", "sgail", "--iterations", "1", "--out", str(ro / "m")]):
            assert_one_line(cli(*args), 1, "cannot write")
        assert not list(ro.iterdir())
    finally:
        if os.geteuid() != 0:
            ro.chmod(0o755)


def test_view_web_checks_its_ports_first_and_serves_on_loopback(tmp_path):
    import socket

    from mtirl.review import viewer_command

    out = tmp_path / "m"
    done = runner.invoke(app, ["run", "--algo", "sgail", "--suite", "grid2", "--iterations", "1",
                               "--out", str(out), "--set", "run.envs_per_task=4",
                               "--set", "run.eval_trials=4", "--set", "run.eval_all_starts=false"])
    assert done.exit_code == 0, done.output
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        viewed = cli("view", str(out), "--web", "--port", str(port), "--web-port", "0")
    assert_one_line(viewed, 2, f"port {port}", "in use")
    assert "http://" not in viewed.stdout  # no address printed for a server that never started
    command = viewer_command([out / "x.rrd"], web=True)
    assert command[command.index("--bind") + 1] == "127.0.0.1"
