"""The f(s, a, s') test plugin overrides only the discriminator hooks and passes the checks."""

import dataclasses

import torch
from mtirl_plugins.sgail import SGAIL
from mtirl_tasks.grid2 import Grid2
from shaped_plugin import ShapedSGAIL

from mtirl.api import AlgorithmContext
from mtirl.demos import make_demos
from mtirl.plugin import state_features
from mtirl.testing import check_algorithm


def test_overrides_only_the_discriminator_hooks():
    own = {k for k in vars(ShapedSGAIL) if not k.startswith("_")}
    assert own == {"build_discriminator", "f"}
    assert issubclass(ShapedSGAIL, SGAIL)


def test_passes_the_conformance_checks():
    results = check_algorithm(ShapedSGAIL, suite="grid2")
    assert results and all(c.ok for c in results)


def test_f_reads_the_next_state_and_drops_it_when_done():
    suite = Grid2()
    algo = ShapedSGAIL(AlgorithmContext(suite.spec, 0, 5), ShapedSGAIL.Config())
    steps = make_demos(suite, 2, seed=0, terminal="absorbing").flat()
    with torch.no_grad():
        base = algo.f(steps)
        moved = algo.f(dataclasses.replace(steps, next_obs=torch.roll(steps.next_obs, 1, 0)))
        assert not torch.allclose(base, moved)  # s' enters f
        ended = algo.f(dataclasses.replace(steps, done=torch.ones_like(steps.done)))
        x = torch.cat([state_features(steps.obs, steps.absorbing), steps.context], -1)
        g, h = algo.disc["g"](x).squeeze(-1), algo.disc["h"](x).squeeze(-1)
    torch.testing.assert_close(ended, g - h)  # where done, f = g(s) - h(s)
