"""The reward measures read against their controls, end to end: a barely trained S-GAIL reward
does not get full marks, the run prints its controls, and retraining has its two controls."""

import json

from typer.testing import CliRunner

from mtirl.cli import app
from mtirl.record import read_metrics

runner = CliRunner()
NAMES = ("bottom_left", "top_right")


def test_a_one_iteration_sgail_reward_does_not_get_full_marks(tmp_path):
    result = runner.invoke(app, ["run", "--algo", "sgail", "--suite", "grid2", "--iterations", "1",
                                 "--out", str(tmp_path), "--set", "run.sinks="],
                           terminal_width=200)
    assert result.exit_code == 0, result.output
    assert "learned reward and its controls" in result.output
    final = json.loads((tmp_path / "grid2/sgail/seed0/summary.json").read_text())["final"]
    # one discriminator update: the reward is far from the true one, and value iteration on the
    # shared dynamics fails from many starts ...
    assert min(final[n]["reward_vi_success"] for n in NAMES) < 0.9
    assert min(final[n]["reward_epic"] for n in NAMES) > 0.3
    assert min(final[n]["reward_dard"] for n in NAMES) > 0.3
    # ... where each task's own dynamics, which end the episode at its goal only, give it
    # every start: the measure that used to be primary
    assert all(final[n]["reward_vi_success__pertask"] == 1.0 for n in NAMES)
    # the fixed controls sit beside it in the summary, the true reward perfect
    for n in NAMES:
        assert final[n]["reward_epic__ctl_true"] == 0.0
        assert final[n]["reward_vi_success__ctl_true"] == 1.0
        assert final[n]["reward_epic__ctl_constant"] > 0.7


def test_retrain_has_a_constant_and_a_true_reward_control(tiny_run, tmp_path):
    means = {}
    for reward in ("constant", "true"):
        out = tmp_path / reward
        result = runner.invoke(app, ["retrain", str(tiny_run), "--iterations", "2", "--out",
                                     str(out), "--set", f"reward={reward}",
                                     "--set", "run.sinks=", "--set", "run.envs_per_task=64"])
        assert result.exit_code == 0, result.output
        assert json.loads((out / "config.json").read_text())["algorithm"]["reward"] == reward
        rows = read_metrics(out / "metrics.jsonl")
        means[reward] = [(r["reward/mean"], sum(r[f"train/{n}/success"] for n in NAMES))
                         for r in rows]
    assert [m for m, _ in means["constant"]] == [0.0, 0.0]
    # grid2's true reward: 1 on the step into the task's goal, 0 elsewhere (absorbing rows
    # included): paid exactly when a training episode succeeds, and below 1 on average
    assert all((m > 0.0) == (won > 0.0) and m < 1.0 for m, won in means["true"])
    assert any(won > 0.0 for _, won in means["true"])  # 128 random episodes: some succeed
    # the default folder names the control, so it never replaces the learned reward's retrain
    bad = runner.invoke(app, ["retrain", str(tiny_run), "--set", "reward=bogus"])
    assert bad.exit_code == 2 and "bogus" in bad.output and "Traceback" not in bad.output
