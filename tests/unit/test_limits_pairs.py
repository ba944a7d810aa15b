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
