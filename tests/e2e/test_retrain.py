"""mtirl retrain: a fresh generator trained on a finished run's frozen reward, through the
runner's own loop."""

import json
import shutil

import pytest
import torch
from typer.testing import CliRunner

from mtirl.cli import app
from mtirl.record import read_metrics
from mtirl.retrain import Retrain, _no_demos, resolve_retrain, retrain
from mtirl.rewards import load_run
from mtirl.rollout import collect

runner = CliRunner()




def test_retrain_writes_a_run_folder_with_true_success_per_task(tiny_run, tmp_path):
    out = tmp_path / "retrain"
    args = ["retrain", str(tiny_run), "--iterations", "4", "--seed", "1", "--out", str(out),
            "--set", "run.eval_every=3", "--set", "run.envs_per_task=16", "--set", "run.sinks=rerun"]
    result = runner.invoke(app, args, terminal_width=200)
    assert result.exit_code == 0, result.output
    assert "final evaluation" in result.output and str(out) in result.output
    assert (out / "recording.rrd").stat().st_size > 0
    rows = read_metrics(out / "metrics.jsonl")
    assert [r["iteration"] for r in rows] == [0, 1, 2, 3]
    for name in ("bottom_left", "top_right"):
        assert f"eval/{name}/success" in rows[3] and f"train/{name}/success" in rows[0]
    assert all("reward/mean" in r and "gen/value_loss" in r for r in rows)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "complete" and summary["algo"] == "retrain"
    assert summary["source"] == str(tiny_run) and summary["source_iteration"] == 2
    for name in ("bottom_left", "top_right"):
        assert {"success", "success_sampled", "return"} <= set(summary["final"][name])
    config = json.loads((out / "config.json").read_text())
    assert config["algorithm"]["source"] == str(tiny_run)
    source_generator = json.loads((tiny_run / "config.json").read_text())["algorithm"]["generator"]
    assert config["algorithm"]["generator"] == source_generator | {"bc_init_steps": 0}
    # the same folder again is refused, --force replaces it
    again = runner.invoke(app, args)
    assert again.exit_code == 2 and "--force" in again.output
    assert runner.invoke(app, [*args, "--force"]).exit_code == 0


@pytest.mark.slow
def test_the_frozen_sgail_reward_teaches_a_fresh_generator(sgail_run, tmp_path):
    """30 iterations on the frozen reward of a 60-iteration S-GAIL run: from about 3% of the
    starts to most of them on each task (measured when written: 98.1% bottom_left, 69.4%
    top_right from every start; at iteration 0, 0% and 3.7%)."""
    summary = retrain(sgail_run, iterations=30, out=tmp_path / "r",
                      overrides={"run.eval_every": "29", "run.sinks": ""})
    rows = read_metrics(tmp_path / "r" / "metrics.jsonl")
    first = [rows[0][f"eval/{n}/success_all_starts"] for n in ("bottom_left", "top_right")]
    last = [summary["final"][n]["success_all_starts"] for n in ("bottom_left", "top_right")]
    assert max(first) < 0.15, first
    assert min(last) >= 0.5, f"success from every start after 30 iterations: {last}"


def test_default_folder_and_another_layout(tiny_run):
    spec = resolve_retrain(tiny_run, iterations=5, seed=3)
    assert spec.path == tiny_run / "retrain" / "grid2" / "seed3"
    assert spec.run_spec.run.iterations == 5
    shifted = resolve_retrain(tiny_run, overrides={"suite.layout": "shifted"})
    assert shifted.path == tiny_run / "retrain" / "grid2-layout=shifted" / "seed0"
    assert shifted.suite.config.layout == "shifted" and shifted.run_spec.run.iterations == 2


def test_the_generator_is_paid_the_frozen_reward(tiny_run, monkeypatch):
    """Every valid generated step's reward is the source algorithm's reward of that transition
    (absorbing rows included), and nothing else is paid."""
    spec = resolve_retrain(tiny_run, iterations=2)
    source = load_run(tiny_run)
    algo = Retrain(source.algo.setup, spec.run_spec.algo_config, spec.source)
    env = spec.suite.make_env(8, 0)
    task = torch.as_tensor(env.task_ids)
    batch = collect(env, algo.policy(), algo.context(task), horizon=spec.suite.spec.horizon,
                    terminal="absorbing", deterministic=False, generator=torch.Generator().manual_seed(0),
                    seed=0)
    assert torch.equal(algo.context(task), torch.nn.functional.one_hot(task, 2).float())
    paid = {}

    def spy(generated, rewards):
        paid["r"] = rewards
        return {}

    monkeypatch.setattr(algo.learner, "update", spy)
    algo.update(_no_demos(spec.suite.spec), batch)
    steps = batch.flat()
    want = source.algo.reward(steps.obs, steps.actions, steps.next_obs, steps.done, steps.context,
                              absorbing=steps.absorbing, next_absorbing=steps.next_absorbing)
    assert batch.absorbing.any()
    assert torch.equal(paid["r"][batch.valid], want)
    assert not paid["r"][~batch.valid].any()
    assert torch.equal(algo.reward(steps.obs, steps.actions, steps.next_obs, steps.done,
                                   steps.context, absorbing=steps.absorbing,
                                   next_absorbing=steps.next_absorbing), want)


def one_line_error(args):
    result = runner.invoke(app, ["retrain", *args], terminal_width=300)
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output and result.output.strip().count("\n") == 0, result.output
    return result.output


def test_errors_are_one_line(tiny_run, tmp_path, trained_run):
    assert "not a folder" in one_line_error([str(tmp_path / "absent")])
    shutil.copy(tiny_run / "config.json", tmp_path / "config.json")
    assert "checkpoint.pt" in one_line_error([str(tmp_path)])
    bc = trained_run("bc", "grid2", 0, {"run.sinks": ""}, 1)
    assert "learns no reward" in one_line_error([str(bc)])
    assert "tasks" in one_line_error([str(tiny_run), "--suite", "reacher2"])
    assert "observes" in one_line_error([str(tiny_run), "--set", "suite.encoding=xy"])
    assert "unknown" in one_line_error([str(tiny_run), "--set", "generator.foo=1"])
