import pytest
from mtirl_plugins.sgail import SGAILConfig

from mtirl.config import apply_overrides, describe_rows, from_dict, parse_set_options, to_dict
from mtirl.errors import ConfigError


def test_overrides_coerce_types_and_nest():
    cfg = apply_overrides(SGAILConfig(), {"beta": "0.6", "beta_end": "0.0", "generator.max_kl": "0.02",
                                          "disc_hidden": "64,64", "generator.learner": "ppo"})
    assert cfg.beta == 0.6 and cfg.beta_end == 0.0 and cfg.generator.max_kl == 0.02
    assert cfg.disc_hidden == (64, 64) and cfg.generator.learner == "ppo"
    assert from_dict(SGAILConfig, to_dict(cfg)) == cfg


@pytest.mark.parametrize("overrides, message", [
    ({"betta": "0.5"}, "did you mean beta"),
    ({"beta": "high"}, "not a number"),
    ({"beta": "1.5"}, "out of range"),
    ({"disc_lr": "0"}, "out of range"),
    ({"generator.learner": "sac"}, "not one of"),
    ({"generator": "1"}, "is a group"),
])
def test_bad_overrides_are_refused(overrides, message):
    with pytest.raises(ConfigError, match=message):
        apply_overrides(SGAILConfig(), overrides)


def test_set_option_parsing_and_describe():
    assert parse_set_options(["a=1", "b.c = x"]) == {"a": "1", "b.c": "x"}
    with pytest.raises(ConfigError):
        parse_set_options(["novalue"])
    keys = [r[0] for r in describe_rows(SGAILConfig)]
    assert "beta" in keys and "generator.max_kl" in keys
    assert all(r[3] for r in describe_rows(SGAILConfig)), "every field has a doc"
