"""The top-down rasters the map figure is drawn from: what a cell holds and where the grid lies."""

from __future__ import annotations

import numpy as np
import pytest

from calibtool.report.top_down import Grid, count_per_cell, fit_grid, latest_per_cell


def _cloud(seed: int, n: int = 5000) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    xy = rng.uniform([-4.0, -3.0], [5.0, 2.0], size=(n, 2)).astype(np.float32)
    return xy, np.sort(rng.uniform(0.0, 35.0, n)).astype(np.float32)


def test_grid_covers_every_point_with_the_margin_and_fits_the_panel() -> None:
    xy, _ = _cloud(1)
    other = xy[:100] + np.float32([3.0, 0.0])  # a second cloud reaching farther right
    grid = fit_grid([xy, other], 300.0, 200.0, margin=0.05)
    left, right, bottom, top = grid.extent_m
    span = np.array([other[:, 0].max() - xy[:, 0].min(), xy[:, 1].max() - xy[:, 1].min()])
    assert left == pytest.approx(xy[:, 0].min() - 0.05 * span[0])
    assert bottom == pytest.approx(xy[:, 1].min() - 0.05 * span[1])
    assert (
        right >= other[:, 0].max() + 0.05 * span[0] - 1e-9 and top >= xy[:, 1].max() + 0.05 * span[1] - 1e-9
    )
    rows, cols = grid.shape
    assert cols <= 300 and rows <= 200
    assert cols == 300 or rows == 200  # the limiting side fills the panel
    assert right - left == pytest.approx(cols * grid.cell_m) and top - bottom == pytest.approx(
        rows * grid.cell_m
    )


def test_latest_per_cell_keeps_the_extent_and_the_colour_range_of_the_points() -> None:
    xy, t = _cloud(2)
    grid = fit_grid([xy], 120.0, 80.0)
    latest = latest_per_cell(grid, xy, t)
    filled = np.argwhere(np.isfinite(latest))
    cells = grid.cells(xy)
    rows, cols = np.divmod(cells, grid.shape[1])
    # the occupied cells are exactly those of the points: same extent in the image
    assert set(map(tuple, filled)) == set(zip(rows, cols, strict=True))
    assert filled[:, 1].min() == cols[np.argmin(xy[:, 0])] and filled[:, 1].max() == cols[np.argmax(xy[:, 0])]
    assert filled[:, 0].min() == rows[np.argmin(xy[:, 1])] and filled[:, 0].max() == rows[np.argmax(xy[:, 1])]
    # each cell shows its latest point; the latest of all is shown, no value is invented
    for c in np.unique(cells)[:50]:
        assert latest.flat[c] == pytest.approx(float(t[cells == c].max()))
    assert np.nanmax(latest) == pytest.approx(float(t.max()))
    assert np.nanmin(latest) >= float(t.min())
    assert set(np.unique(latest[np.isfinite(latest)])) <= set(t.astype(np.float64))


def test_count_per_cell_counts_every_point_once() -> None:
    xy, _ = _cloud(3)
    grid = fit_grid([xy], 50.0, 50.0)
    counts = count_per_cell(grid, xy)
    assert counts.shape == grid.shape and counts.sum() == len(xy)
    assert np.array_equal(counts > 0, np.isfinite(latest_per_cell(grid, xy, np.zeros(len(xy)))))


def test_points_outside_the_grid_land_on_its_border() -> None:
    grid = Grid(x0_m=0.0, y0_m=0.0, cell_m=1.0, shape=(2, 3))
    cells = grid.cells(np.array([[-5.0, -5.0], [10.0, 0.5], [1.5, 9.0]]))
    assert cells.tolist() == [0, 2, 1 * 3 + 1]


def test_grid_without_points_is_a_square_around_the_origin() -> None:
    grid = fit_grid([np.zeros((0, 2)), np.array([[np.nan, 1.0]])], 100.0, 100.0, margin=0.0)
    assert grid.extent_m == pytest.approx((-1.0, 1.0, -1.0, 1.0))
