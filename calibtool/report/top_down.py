"""Top-down rasters of map points: what a figure of a given pixel size can show of a cloud.

A scatter of tens of thousands of points draws every marker (most of the map figure's time) to
colour a few thousand pixels; binning the points into cells of about a marker's size and drawing
the grid as one image shows the same: a cell holds the latest time of its points (later passes drawn over
earlier ones, as a scatter in time order draws them) or the number of its points.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Grid:
    """A grid of square cells over the x-y plane: ``shape`` (rows along y, columns along x),
    lower-left corner ``x0_m``, ``y0_m`` and ``cell_m`` (metres, the points' frame)."""

    x0_m: float
    y0_m: float
    cell_m: float
    shape: tuple[int, int]

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """(left, right, bottom, top) of the grid, as matplotlib's ``imshow(extent=...)`` takes it."""
        rows, cols = self.shape
        return (self.x0_m, self.x0_m + cols * self.cell_m, self.y0_m, self.y0_m + rows * self.cell_m)

    def cells(self, points_xy: NDArray[np.floating]) -> NDArray[np.intp]:
        """(N,) flat index (row-major, row 0 at ``y0_m``) of the cell of each (N, 2) point; points
        outside the grid go to its border cells."""
        rows, cols = self.shape
        ix = np.clip(np.floor((points_xy[:, 0] - self.x0_m) / self.cell_m), 0, cols - 1).astype(np.intp)
        iy = np.clip(np.floor((points_xy[:, 1] - self.y0_m) / self.cell_m), 0, rows - 1).astype(np.intp)
        return iy * cols + ix


def fit_grid(
    clouds_xy: Sequence[NDArray[np.floating]], width_cells: float, height_cells: float, margin: float = 0.03
) -> Grid:
    """The grid over every point of ``clouds_xy`` (each (N, 2)) with ``margin`` of the span on
    each side and square cells, as fine as fits ``width_cells`` x ``height_cells`` (a panel's
    size in cells, drawn at equal aspect: the limiting side fills it). Without points: a 2 m
    square around the origin."""
    pts = [np.asarray(c, np.float64).reshape(-1, 2) for c in clouds_xy]
    pts = [p[np.all(np.isfinite(p), axis=1)] for p in pts]
    pts = [p for p in pts if len(p)]
    if pts:
        lo = np.min([p.min(axis=0) for p in pts], axis=0)
        hi = np.max([p.max(axis=0) for p in pts], axis=0)
    else:
        lo, hi = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    span = np.maximum(hi - lo, 1e-3)
    lo, span = lo - margin * span, span * (1.0 + 2.0 * margin)
    cell_m = float(max(span[0] / max(width_cells, 1.0), span[1] / max(height_cells, 1.0)))
    cols, rows = (int(n) for n in np.ceil(span / cell_m - 1e-9).astype(int))
    return Grid(float(lo[0]), float(lo[1]), cell_m, (max(rows, 1), max(cols, 1)))


def latest_per_cell(
    grid: Grid, points_xy: NDArray[np.floating], values: NDArray[np.floating]
) -> NDArray[np.float64]:
    """``grid.shape`` array of the largest of ``values`` ((N,), e.g. keyframe times) among the
    points ((N, 2)) of each cell; NaN in the cells without a point."""
    out = np.full(grid.shape[0] * grid.shape[1], -np.inf)
    np.maximum.at(out, grid.cells(points_xy), np.asarray(values, np.float64))
    out[np.isneginf(out)] = np.nan
    return out.reshape(grid.shape)


def count_per_cell(grid: Grid, points_xy: NDArray[np.floating]) -> NDArray[np.int64]:
    """``grid.shape`` array of the number of points ((N, 2)) in each cell."""
    counts = np.bincount(grid.cells(points_xy), minlength=grid.shape[0] * grid.shape[1])
    return counts.reshape(grid.shape).astype(np.int64)
