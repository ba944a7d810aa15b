"""Config fields without defaults, demonstration-file messages, the run report and curves' axes."""

import importlib.metadata as md
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mtirl import registry
from mtirl.cli import app, print_summary, progress_line
from mtirl.config import apply_overrides, build_config, describe_rows, param
from mtirl.errors import ConfigError, MtirlError

runner = CliRunner()


@dataclass(frozen=True)
class Inner:
    width: int = param(32, "hidden units", ge=1)


@dataclass(frozen=True)
class Needs:
    lr: float = param(doc="learning rate (no default on purpose)", gt=0.0)
    steps: int = param(5, "update steps", ge=1)
    inner: Inner = param(factory=lambda: Inner(width=7), doc="a group with a chosen default")


@dataclass(frozen=True)
class NeedsGroup:
    group: Inner = param(doc="a group with no default")
    name: str = param("x", "a name")


# --- 1. config fields without a default --------------------------------------------------------

def test_build_config_takes_required_fields_from_overrides_and_coerces_them():
    cfg = build_config(Needs, {"lr": "0.01", "steps": "3", "inner.width": "9"},
                       what="algorithm 'x'")
    assert cfg == Needs(lr=0.01, steps=3, inner=Inner(width=9))
    assert isinstance(cfg.lr, float)


def test_build_config_names_the_missing_field_and_the_set_to_pass():
    with pytest.raises(ConfigError) as info:
        build_config(Needs, {"steps": "3"}, what="algorithm 'x'")
    assert str(info.value) == ("algorithm 'x' needs a value for 'lr' (no default): "
                               "pass --set lr=...")
    with pytest.raises(ConfigError, match=r"needs a value for 'suite.lr' .* --set suite.lr=\.\.\."):
        build_config(Needs, {}, what="suite 'y'", prefix="suite.")


def test_build_config_prefers_the_typo_hint_and_checks_bounds_and_types():
    with pytest.raises(ConfigError, match="unknown algorithm 'x' key 'lrr'; did you mean lr"):
        build_config(Needs, {"lrr": "0.1"}, what="algorithm 'x'")
    with pytest.raises(ConfigError, match="lr='fast' is not a number"):
        build_config(Needs, {"lr": "fast"})
    with pytest.raises(ConfigError, match="lr=0.0 is out of range"):
        build_config(Needs, {"lr": "0"})


def test_build_config_builds_a_group_without_default_from_its_dotted_keys():
    assert build_config(NeedsGroup, {"group.width": "4"}) == NeedsGroup(group=Inner(width=4))
    assert build_config(NeedsGroup, {}) == NeedsGroup(group=Inner())
    with pytest.raises(ConfigError, match="group.width=0 is out of range"):
        build_config(NeedsGroup, {"group.width": "0"})


def test_build_config_equals_apply_overrides_when_every_field_has_a_default():
    assert build_config(Inner, {"width": "3"}) == apply_overrides(Inner(), {"width": "3"}) == Inner(3)


def test_describe_rows_shows_required_fields_without_instantiating():
    rows = {r[0]: r for r in describe_rows(Needs)}
    assert rows["lr"][1:] == ("float", "(required)", "learning rate (no default on purpose)")
    assert rows["steps"][2] == "5"
    assert rows["inner.width"][2] == "7", "a group's factory default, not its class default"
    assert {r[0]: r[2] for r in describe_rows(NeedsGroup)} == {"group.width": "32", "name": "'x'"}


@pytest.fixture
def required_plugin(monkeypatch, tmp_path):
    """An algorithm registered by entry point whose Config has a field with no default."""
    (tmp_path / "needs_lr_plugin.py").write_text(
        "from dataclasses import dataclass\n"
        "from mtirl.api import Algorithm\n"
        "from mtirl.config import param\n\n"
        "@dataclass(frozen=True)\n"
        "class Config:\n"
        "    lr: float = param(doc='learning rate', gt=0.0)\n"
        "    steps: int = param(5, 'update steps')\n\n"
        "class NeedsLR(Algorithm):\n"
        "    '''An algorithm whose learning rate has no default.'''\n"
        "    Config = Config\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    real = registry._entry_points
    extra = md.EntryPoint("needs-lr", "needs_lr_plugin:NeedsLR", "mtirl.algorithms")
    monkeypatch.setattr(registry, "_entry_points", lambda group: real(group) + (
        [extra] if group == "mtirl.algorithms" else []))
    yield
    sys.modules.pop("needs_lr_plugin", None)


def test_describe_prints_required_field_and_exits_0(required_plugin):
    result = runner.invoke(app, ["describe", "needs-lr"], terminal_width=200)
    assert result.exit_code == 0, result.output
    line = next(ln for ln in result.output.splitlines() if "│ lr " in ln)
    assert "(required)" in line and "learning rate" in line
    assert "Traceback" not in result.output


def test_run_with_a_required_field_needs_it_and_takes_it_from_set(required_plugin, tmp_path):
    from mtirl.runner import resolve

    out = tmp_path / "out"
    result = runner.invoke(app, ["run", "--algo", "needs-lr", "--out", str(out)],
                           terminal_width=300)
    assert result.exit_code == 2
    assert result.output.strip() == ("error: algorithm 'needs-lr' needs a value for 'lr' "
                                     "(no default): pass --set lr=...")
    assert not out.exists()
    spec = resolve("needs-lr", "grid2", 0, {"lr": "0.01"})
    assert spec.algo_config.lr == 0.01 and spec.algo_config.steps == 5


# --- 5. demonstration files: user files are never to be deleted -------------------------------

def test_user_demo_file_that_is_a_directory_gets_one_line_without_deletion_advice(tmp_path):
    from mtirl.demos import load_demos

    with pytest.raises(MtirlError) as info:
        load_demos(tmp_path)
    msg = str(info.value)
    assert msg == f"demonstration file {tmp_path} is a directory, not an .npz file"
    assert "\n" not in msg


def test_unreadable_demo_file_advises_deletion_only_for_the_cache(tmp_path):
    from mtirl.demos import load_demos

    junk = tmp_path / "mine.npz"
    junk.write_text("not a zip archive")
    with pytest.raises(MtirlError) as info:
        load_demos(junk)
    assert f"demonstration file {junk} is unreadable (" in str(info.value)
    assert "delete" not in str(info.value)
    with pytest.raises(MtirlError, match=r"is unreadable \(.*\); delete it to regenerate$"):
        load_demos(junk, user_file=False)
    with pytest.raises(MtirlError, match="is a directory, not an .npz file; delete it to regenerate"):
        load_demos(tmp_path, user_file=False)


def test_a_broken_cache_file_says_delete_it_to_regenerate(tmp_path, monkeypatch):
    from mtirl.demos import demo_path, get_demos_info

    monkeypatch.setenv("MTIRL_CACHE", str(tmp_path))
    suite = registry.load_suite("grid2")
    suite = suite(suite.Config())
    path = demo_path(suite, 2, 0, "absorbing")
    path.parent.mkdir(parents=True)
    path.write_text("garbage")
    with pytest.raises(MtirlError, match="unreadable .*; delete it to regenerate"):
        get_demos_info(suite, 2, 0, "absorbing")


# --- 6. whether demonstrations were generated -------------------------------------------------

def test_get_demos_info_says_generated_then_found(tmp_path, monkeypatch):
    from mtirl.demos import get_demos, get_demos_info

    monkeypatch.setenv("MTIRL_CACHE", str(tmp_path))
    suite = registry.load_suite("grid2")
    suite = suite(suite.Config())
    trajs, path, generated = get_demos_info(suite, 2, 0, "absorbing")
    assert generated and path.is_file() and path.is_relative_to(tmp_path)
    again, path2, generated2 = get_demos_info(suite, 2, 0, "absorbing")
    assert not generated2 and path2 == path
    assert np.array_equal(again.obs.numpy(), trajs.obs.numpy())
    old, old_path = get_demos(suite, 2, 0, "absorbing")  # the two-value form still works
    assert old_path == path and old.n_episodes == trajs.n_episodes


def test_demos_command_says_generated_or_found_in_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MTIRL_CACHE", str(tmp_path))
    first = runner.invoke(app, ["demos", "--set", "run.demos=2"], terminal_width=300)
    assert first.exit_code == 0, first.output
    lines = first.output.strip().splitlines()
    assert lines[-2] == "demonstrations generated now and cached ($MTIRL_CACHE, default ~/.cache/mtirl)"
    assert lines[-1].startswith(f"demonstrations: {tmp_path}") and lines[-1].endswith(".npz")
    second = runner.invoke(app, ["demos", "--set", "run.demos=2"], terminal_width=300)
    lines2 = second.output.strip().splitlines()
    assert lines2[-2] == "demonstrations found in the cache ($MTIRL_CACHE, default ~/.cache/mtirl)"
    assert lines2[-1] == lines[-1]


# --- 2. the plain progress line ---------------------------------------------------------------

def test_progress_line_format():
    line = progress_line(10, 150, {"env_steps": 17280, "wall_time": 12.34},
                         "bottom_left 12/40  top_right 30/40")
    assert line == "iteration 10/150  env steps 17,280  bottom_left 12/40  top_right 30/40  12.3 s"


# --- 7. the final report after `mtirl run` ----------------------------------------------------

def _summary(**extra):
    point = {"iteration": 20, "env_steps": 34_560, "wall_time": 9.5}
    return {"eval_trials": 40, "success_bar": 0.975, "bar_hold": 3, "env_steps": 99_000,
            "wall_time": 30.0, "demos": "/data/mine.npz", "first_bar": point, "bar_held": point,
            "final": {"bottom_left": {"success": 1.0, "success_sampled": 0.9, "return": -5.0},
                      "top_right": {"success": 0.75, "success_sampled": 0.7, "return": -9.0}},
            **extra}


def _report(capsys, summary):
    print_summary(summary, ["bottom_left", "top_right"], Path("/runs/x"))
    return capsys.readouterr().out


def test_report_names_the_tasks_that_fell_below_the_bar_after_holding_it(capsys):
    out = _report(capsys, _summary(final_at_bar=False))
    assert ("the run held the bar from iteration 20 but its final evaluation fell below it: "
            "top_right 30/40 (bar 97.5%)") in out
    rows = {ln.split("│")[1].strip(): ln for ln in out.splitlines() if ln.startswith("│")}
    assert "below" in rows["top_right"] and "below" not in rows["bottom_left"]
    assert "demonstrations: /data/mine.npz" in out
    assert "$MTIRL_CACHE" not in out, "a user's own file is not in the cache"


def test_report_says_nothing_of_a_dip_when_the_final_eval_is_at_the_bar_or_unknown(capsys):
    assert "fell below" not in _report(capsys, _summary(final_at_bar=True))
    assert "fell below" not in _report(capsys, _summary())  # summaries without the key


def test_report_notes_the_cache_for_cached_demonstrations(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("MTIRL_CACHE", str(tmp_path))
    out = _report(capsys, _summary(demos=str(tmp_path / "demos" / "grid2.npz")))
    assert f"demonstrations: {tmp_path}" in out and "$MTIRL_CACHE" in out


# --- 4. curves: compact step labels and an explained band -------------------------------------

def test_compact_number():
    from mtirl.report import compact_number

    assert [compact_number(v) for v in (0, 500, 1000, 1500, 100_000, 120_000, 999_999, 1.2e6,
                                        3e9, -2000)] == \
        ["0", "500", "1k", "1.5k", "100k", "120k", "1M", "1.2M", "3B", "-2k"]


def _tiny_matrix(folder: Path) -> None:
    """Two complete sgail seeds on grid2, written as the runner writes them."""
    for seed in (0, 1):
        run = folder / "grid2" / "sgail" / f"seed{seed}"
        run.mkdir(parents=True)
        rows = [{"iteration": i, "env_steps": 100_000 + 20_000 * i,
                 "eval/bottom_left/success": 0.2 * i + 0.1 * seed,
                 "eval/top_right/success": 0.1 * i} for i in range(4)]
        (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        final = {t: {"success": rows[-1][f"eval/{t}/success"]} for t in ("bottom_left", "top_right")}
        (run / "summary.json").write_text(json.dumps({
            "status": "complete", "algo": "sgail", "label": "sgail", "suite": "grid2", "seed": seed,
            "eval_trials": 40, "success_bar": 0.975, "first_bar": None, "final": final}))


def test_curves_have_compact_step_ticks_and_a_caption_for_the_band(tmp_path):
    from mtirl.report import BAND_TEXT, curves_figure, make_report

    _tiny_matrix(tmp_path)
    paths = make_report(tmp_path)
    assert (tmp_path / "curves.png") in paths and (tmp_path / "curves.png").stat().st_size > 10_000
    assert BAND_TEXT in (tmp_path / "table.md").read_text()
    assert "95% bootstrap confidence interval" in BAND_TEXT

    fig = curves_figure(tmp_path)
    fig.canvas.draw()
    assert BAND_TEXT in [t.get_text() for t in fig.texts]
    steps_axes = [ax for ax in fig.axes if ax.get_xlabel() == "environment steps"]
    assert len(steps_axes) == 2
    labels = [t.get_text() for t in steps_axes[0].get_xticklabels() if t.get_text()]
    assert 2 <= len(labels) <= 6, labels
    assert all(lab.endswith("k") and len(lab) <= 4 for lab in labels), labels
    assert "120k" in labels or "140k" in labels
