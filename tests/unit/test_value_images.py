"""Value-map images: a recording draws every map of one shape on one figure
(:class:`mtirl.record.ValuePainter`), which must give the pixels a fresh figure gives."""

import numpy as np
import pytest

from mtirl.record import ValuePainter, value_image


def _case(rng: np.random.Generator, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    grid = rng.normal(size=shape) * rng.uniform(0.1, 50.0)
    mask = rng.uniform(size=shape) > 0.15
    return grid, mask


def test_a_reused_figure_draws_what_a_fresh_one_draws():
    rng = np.random.default_rng(3)
    shape = (9, 14)
    paint = ValuePainter(shape)
    # ranges, colour maps and titles that change from one image to the next, a flat map among
    # them (its range is widened), as a recording's value and difference images do
    for k in range(6):
        grid, mask = _case(rng, shape)
        lo, hi = float(grid[mask].min()), float(grid[mask].max())
        if k == 3:
            grid[:] = 2.5
            lo = hi = 2.5
        cmap = "RdBu_r" if k % 2 else "viridis"
        title = f"V(s, c=task{k}), iteration {10 * k}"
        got = paint(grid, mask, lo, hi, title, cmap=cmap)
        want = value_image(grid, mask, lo, hi, title, cmap=cmap)
        assert got.dtype == np.uint8 and got.shape == want.shape and got.shape[2] == 3
        assert np.array_equal(got, want), f"image {k} differs from a fresh figure's"


def test_the_images_show_the_values():
    # the same map on two ranges colours differently: the pixels follow the data
    rng = np.random.default_rng(4)
    grid, mask = _case(rng, (6, 6))
    paint = ValuePainter((6, 6))
    a = paint(grid, mask, -1.0, 1.0, "t")
    b = paint(grid, mask, -100.0, 100.0, "t")
    assert not np.array_equal(a, b)


def test_a_painter_refuses_another_shape():
    paint = ValuePainter((4, 5))
    with pytest.raises(ValueError, match="a painter for"):
        paint(np.zeros((5, 4)), np.ones((5, 4), bool), 0.0, 1.0, "t")
