"""benchmarks/limits.py's alternated mode: a case against its Meta-World baseline, round by
round."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
limits = pytest.importorskip("limits")


def test_pair_ratios_are_taken_within_each_round():
    rows = {"mw-reach2": [{"env": 10.0, "training": 6.0}, {"env": 4.0, "training": 3.0},
                          {"env": 9.0, "training": 8.0}],
            "mw-reach2+suite.stepping=metaworld": [{"env": 5.0, "training": 2.0},
                                                   {"env": 1.0, "training": 1.0},
                                                   {"env": 3.0, "training": 4.0}],
            "reacher2": [{"env": 1.0, "training": 1.0}] * 3}
    (pair,) = limits.pair_ratios(rows)
    assert pair["case"] == "mw-reach2" and pair["baseline"].endswith("stepping=metaworld")
    # per round 2, 4, 3 and 3, 3, 2: medians of the rounds' ratios, not ratios of medians
    assert pair["env"] == {"median": 3.0, "min": 2.0, "max": 4.0, "repeats": 3}
    assert pair["training"] == {"median": 3.0, "min": 2.0, "max": 3.0, "repeats": 3}


def test_a_baseline_without_its_case_pairs_with_nothing():
    rows = {"mw-push2+suite.stepping=metaworld": [{"env": 1.0, "training": 1.0}]}
    assert limits.pair_ratios(rows) == []


def test_the_bound_is_taken_over_the_baselines_training_within_each_round():
    rows = {"mw-mt10": [{"env": 8.0, "training": 4.0, "bound": 6.0},
                        {"env": 6.0, "training": 3.0, "bound": 9.0}],
            "mw-mt10+suite.stepping=metaworld": [{"env": 2.0, "training": 2.0},
                                                 {"env": 2.0, "training": 1.0}]}
    (pair,) = limits.pair_ratios(rows)
    # per round 6 / 2 and 9 / 1: the case's bound over the baseline's training
    assert pair["bound"] == {"median": 6.0, "min": 3.0, "max": 9.0, "repeats": 2}
    assert pair["training"]["median"] == 2.5


def test_a_pair_without_a_bound_reports_none():
    rows = {"mw-reach2": [{"env": 2.0, "training": 2.0}],
            "mw-reach2+suite.stepping=metaworld": [{"env": 1.0, "training": 1.0}]}
    (pair,) = limits.pair_ratios(rows)
    assert "bound" not in pair and pair["env"]["median"] == 2.0


def test_the_bound_adds_the_floor_to_the_physics_time():
    # the bound is the limit's formula at the Meta-World calls' own physics rate
    # 1,000 steps: 0.25 s of physics at 4,000/s plus a 0.25 s floor is 0.5 s, 2,000 steps/s
    assert limits.limit_rate(1000, 0.25, 4000.0) == pytest.approx(2000.0)
    # never above the physics alone, nor above the update alone
    assert limits.limit_rate(1000, 0.25, 4000.0) < 4000.0
    assert limits.limit_rate(1000, 0.25, 4000.0) < 1000 / 0.25
