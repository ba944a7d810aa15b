"""`mtirl report`'s intervals: rliable's stratified bootstrap, computed over all resamples at once."""

import numpy as np
import pytest
from rliable import library as rly
from rliable import metrics

from mtirl.report import _interval


@pytest.mark.parametrize("shape", [(3, 2), (5, 10), (3, 1)])
def test_the_intervals_are_rliables_within_the_bootstrap_noise(shape):
    x = np.random.default_rng(1).uniform(size=shape)
    mean, lo, hi, iqm, iqm_lo = _interval(x)

    def agg(a):
        return np.array([metrics.aggregate_mean(a), metrics.aggregate_iqm(a)])

    np.random.seed(0)
    point, ci = rly.get_interval_estimates({"x": x}, agg, reps=2000)
    assert mean == pytest.approx(point["x"][0]) and iqm == pytest.approx(point["x"][1])
    # independent draws of 2,000 resamples each: the percentiles agree to within about 0.01
    np.testing.assert_allclose([lo, hi, iqm_lo], [ci["x"][0, 0], ci["x"][1, 0], ci["x"][0, 1]],
                               atol=0.015)
    assert lo <= mean <= hi
    assert _interval(x) == (mean, lo, hi, iqm, iqm_lo)  # seeded: a report is reproducible
