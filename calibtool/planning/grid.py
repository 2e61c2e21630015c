"""A 2D occupancy grid of a log's ``odom`` frame, built from the keyframe clouds; clearance and path checks.

Cell ``cells[iy, ix]`` covers ``x in [ox + ix * r, ox + (ix + 1) * r)`` and
``y in [oy + iy * r, oy + (iy + 1) * r)`` with ``(ox, oy) = origin_xy_m`` and ``r = resolution_m``.
Values are :data:`UNKNOWN` (never observed), :data:`FREE` or :data:`OCCUPIED`.

How a cell is decided (:func:`build_occupancy_grid`), counted per scan (one sensor's cloud at one
keyframe, with the sensor origin):

- a point whose height above the floor is in ``[min_height_m, max_height_m]`` *hits* its cell;
- the 2D ray from the origin to every point (any height) *crosses* the cells before it; a point
  below ``min_height_m`` (the floor) also crosses its own cell; a ray is cut at ``max_range_m``;
- a crossing of a cell that some scan hit counts only where the 3D ray passes the cell within the
  height span of that cell's hits (``[lowest, highest]`` hit height, widened by a quarter cell): a
  ray over a 0.8 m crate, or under a table top, says nothing about the crate or the table; a ray
  through where a person stood says the person has gone;
- within one scan a hit wins over a crossing; over all scans a cell is OCCUPIED when
  ``hit_scans >= min_hit_fraction * (hit_scans + crossed_scans)``, FREE when it was crossed and not
  occupied, UNKNOWN otherwise. A static obstacle is hit in nearly every scan that sees it; a person
  who walked through is hit in a few scans and crossed in the others, so the cell is free again.

A crossing is decided in polar form per scan (fast: one pass over the cells around the origin
instead of sampling every ray): a cell whose centre is at distance ``d`` and bearing ``b`` from the
origin is crossed when some ray with bearing within ``(r / 2) / d`` of ``b`` (the cell's inscribed
circle) reaches beyond ``d``. Rays are binned by bearing, with bins narrow enough that the
sideways offset at the longest reach stays below a quarter cell.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibtool.errors import ConfigError, one_line

UNKNOWN = -1
FREE = 0
OCCUPIED = 1
#: default share of the scans seeing a cell that must hit it for the cell to be occupied
MIN_HIT_FRACTION = 0.25
#: an occupied cell hit (it or a neighbour) within this of the height band's top is taken to be
#: taller than the band
TALL_MARGIN_M = 0.5
_MAX_BEARING_BINS = 1 << 16


@dataclass(frozen=True, eq=False)  # arrays: compare fields with numpy
class OccupancyGrid:
    """A 2D grid: ``origin_xy_m`` (2,) corner of cell (0, 0), ``resolution_m`` cell size,
    ``cells`` (H, W) int8 of UNKNOWN / FREE / OCCUPIED, indexed ``[iy, ix]`` (odom frame);
    ``top_z_m`` (H, W) float32 or None: the odom z of the highest hit in each occupied cell and its
    8 neighbours, +inf where that is within :data:`TALL_MARGIN_M` of the height band's top (it may
    be taller), NaN in the other cells; None: not known, every occupied cell is of any height.

    The arrays are read-only copies (the grid is immutable); edits return a new grid.
    """

    origin_xy_m: NDArray[np.float64]
    resolution_m: float
    cells: NDArray[np.int8]
    top_z_m: NDArray[np.float32] | None = None

    def __post_init__(self) -> None:
        origin = np.array(self.origin_xy_m, dtype=np.float64).reshape(-1)
        cells = np.array(self.cells, dtype=np.int8)
        if origin.shape != (2,) or not np.all(np.isfinite(origin)):
            raise ValueError(f"origin_xy_m must be 2 finite numbers, got {self.origin_xy_m!r}")
        if not (math.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise ValueError(f"resolution_m must be a positive number, got {self.resolution_m!r}")
        if cells.ndim != 2 or min(cells.shape) < 1:
            raise ValueError(f"cells must be a non-empty (H, W) array, got shape {cells.shape}")
        if not np.all(np.isin(cells, (UNKNOWN, FREE, OCCUPIED))):
            raise ValueError("cells may hold only -1 (unknown), 0 (free) and 1 (occupied)")
        if self.top_z_m is not None:
            top = np.array(self.top_z_m, dtype=np.float32)
            if top.shape != cells.shape:
                raise ValueError(f"top_z_m must have the cells' shape {cells.shape}, got {top.shape}")
            top.setflags(write=False)
            object.__setattr__(self, "top_z_m", top)
        origin.setflags(write=False)
        cells.setflags(write=False)
        object.__setattr__(self, "origin_xy_m", origin)
        object.__setattr__(self, "resolution_m", float(self.resolution_m))
        object.__setattr__(self, "cells", cells)

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W): rows along y, columns along x."""
        return int(self.cells.shape[0]), int(self.cells.shape[1])

    @property
    def extent_xy_m(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the grid's outer edges, m (matplotlib's ``extent``)."""
        h, w = self.shape
        ox, oy = self.origin_xy_m
        return float(ox), float(ox + w * self.resolution_m), float(oy), float(oy + h * self.resolution_m)

    def cell_index(self, xy_m: ArrayLike) -> NDArray[np.int64]:
        """(K, 2) int ``[iy, ix]`` of the cells holding points ``xy_m`` (K, 2) (may be outside)."""
        xy = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
        ixy = np.floor((xy - self.origin_xy_m) / self.resolution_m)
        ixy = np.where(np.isfinite(ixy), ixy, np.iinfo(np.int32).min)  # NaN points: outside
        return ixy[:, ::-1].astype(np.int64)

    def contains(self, index: ArrayLike) -> NDArray[np.bool_]:
        """(K,) whether cell indices ``[iy, ix]`` (K, 2) lie inside the grid."""
        idx = np.asarray(index, dtype=np.int64).reshape(-1, 2)
        h, w = self.shape
        return (idx[:, 0] >= 0) & (idx[:, 0] < h) & (idx[:, 1] >= 0) & (idx[:, 1] < w)

    def cell_centers_xy(self, index: ArrayLike) -> NDArray[np.float64]:
        """(K, 2) odom x, y of the centres of cells ``[iy, ix]`` (K, 2), m."""
        idx = np.asarray(index, dtype=np.float64).reshape(-1, 2)
        return self.origin_xy_m + (idx[:, ::-1] + 0.5) * self.resolution_m

    def values_at(self, xy_m: ArrayLike, outside: int = UNKNOWN) -> NDArray[np.int8]:
        """(K,) cell values at points ``xy_m`` (K, 2); ``outside`` for points off the grid."""
        idx = self.cell_index(xy_m)
        inside = self.contains(idx)
        out = np.full(len(idx), outside, dtype=np.int8)
        out[inside] = self.cells[idx[inside, 0], idx[inside, 1]]
        return out

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        """Plain arrays for ``np.savez``: ``origin_xy_m`` (2,), ``resolution_m`` (), ``cells`` (H, W) int8,
        and ``top_z_m`` (H, W) float32 when known."""
        out: dict[str, NDArray[Any]] = {
            "origin_xy_m": self.origin_xy_m.copy(),
            "resolution_m": np.array(self.resolution_m, dtype=np.float64),
            "cells": self.cells.copy(),
        }
        if self.top_z_m is not None:
            out["top_z_m"] = self.top_z_m.copy()
        return out

    @staticmethod
    def from_arrays(arrays: Mapping[str, Any], source: str = "occupancy grid") -> OccupancyGrid:
        """The grid saved by :meth:`to_arrays` (a mapping or an ``np.load`` of an .npz).

        Raises:
            ConfigError: a key is missing or an array has the wrong shape or values.
        """
        missing = [k for k in ("origin_xy_m", "resolution_m", "cells") if k not in arrays]
        if missing:
            raise ConfigError(
                f"{source} lacks {', '.join(missing)}; expected origin_xy_m, resolution_m and cells "
                "as written by OccupancyGrid.to_arrays (save it again)"
            )
        try:
            cells = np.asarray(arrays["cells"])
            if cells.dtype.kind not in "iu":
                raise ValueError(f"cells must be integers, found dtype {cells.dtype}")
            return OccupancyGrid(
                origin_xy_m=np.asarray(arrays["origin_xy_m"], dtype=np.float64),
                resolution_m=float(np.asarray(arrays["resolution_m"], dtype=np.float64).reshape(-1)[0]),
                cells=cells.astype(np.int8),
                top_z_m=np.asarray(arrays["top_z_m"]) if "top_z_m" in arrays else None,
            )
        except (ValueError, TypeError, IndexError) as err:
            raise ConfigError(one_line(f"{source} is not a valid occupancy grid: {err}")) from err


# ------------------------------------------------------------------------------------------ building
@dataclass(frozen=True)
class _ScanRays:
    """One scan reduced to what the grid needs: origin (2,), the reach of its rays per bearing bin
    (n_bins,) m, and the bounding box (x_min, y_min, x_max, y_max) of the ray ends and hits."""

    origin_xy_m: NDArray[np.float64]
    reach_per_bin_m: NDArray[np.float64]
    bbox_xy_m: NDArray[np.float64]


def _bounds(origin: ArrayLike, points: ArrayLike, max_range_m: float | None, i: int) -> list[float]:
    """(x_min, y_min, x_max, y_max) of a scan's origin and points (cut at max_range_m), m."""
    o = np.asarray(origin, dtype=np.float64).reshape(-1)
    p = np.asarray(points)
    if o.shape != (3,) or p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(
            f"scan {i}: expected origin_xyz (3,) and points_xyz (N, 3), got {o.shape} and {p.shape}"
        )
    lo, hi = o[:2].copy(), o[:2].copy()
    if len(p):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN column: nothing seen
            for k in (0, 1):
                col_lo, col_hi = np.nanmin(p[:, k]), np.nanmax(p[:, k])
                if np.isfinite(col_lo):
                    lo[k], hi[k] = min(lo[k], col_lo), max(hi[k], col_hi)
    if max_range_m is not None:
        lo, hi = np.maximum(lo, o[:2] - max_range_m), np.minimum(hi, o[:2] + max_range_m)
    return [*lo, *hi]


def _relative(
    origin: ArrayLike, points: ArrayLike, floor_z_m: float, i: int
) -> tuple[NDArray[np.float64], NDArray[Any], NDArray[Any], NDArray[Any]]:
    """Origin (3,) and the points' x, y relative to it and heights above the floor (1-D, finite)."""
    o = np.asarray(origin, dtype=np.float64).reshape(-1)
    p = np.asarray(points)
    if o.shape != (3,) or p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(
            f"scan {i}: expected origin_xyz (3,) and points_xyz (N, 3), got {o.shape} and {p.shape}"
        )
    if p.dtype != np.float32:
        p = p.astype(np.float64, copy=False)
    x = p[:, 0] - p.dtype.type(o[0])
    y = p[:, 1] - p.dtype.type(o[1])
    z = p[:, 2] - p.dtype.type(floor_z_m)
    finite = np.isfinite(x + y + z)
    if not finite.all():
        x, y, z = x[finite], y[finite], z[finite]
    return o, x, y, z


def _reach(
    x: NDArray[Any],
    y: NDArray[Any],
    z: NDArray[Any],
    resolution_m: float,
    min_height_m: float,
    max_height_m: float,
    max_range_m: float | None,
) -> tuple[NDArray[Any], NDArray[np.bool_]]:
    """(reach of each ray's crossing m, whether the point hits its cell)."""
    length = np.hypot(x, y)
    if max_range_m is None:
        in_range = np.ones(len(x), bool)
        reach = length
    else:
        in_range = length <= max_range_m
        reach = np.minimum(length, max_range_m)
    floor = z < min_height_m
    band = in_range & ~floor & (z <= max_height_m)
    # a ray stops before the cell it hits, except on the floor (the point's own cell is seen free)
    reach = np.where(in_range & floor, reach, np.maximum(reach - 0.5 * resolution_m, 0.0))
    return reach, band


def _bin_rays(
    o: NDArray[np.float64], x: NDArray[Any], y: NDArray[Any], reach: NDArray[Any], resolution_m: float
) -> _ScanRays:
    r_max = float(reach.max()) if len(reach) else 0.0
    n_bins = int(min(_MAX_BEARING_BINS, max(8, math.ceil(2 * math.pi * r_max / (0.25 * resolution_m)))))
    reach_per_bin = np.zeros(n_bins)
    if len(reach):
        bearing = np.arctan2(y, x)
        bins = (np.floor((bearing + math.pi) * (n_bins / (2 * math.pi))).astype(np.int64)) % n_bins
        np.maximum.at(reach_per_bin, bins, reach.astype(np.float64, copy=False))
    centre = (np.arange(n_bins) + 0.5) * (2 * math.pi / n_bins) - math.pi
    seen = reach_per_bin > 0
    ex = o[0] + reach_per_bin[seen] * np.cos(centre[seen])
    ey = o[1] + reach_per_bin[seen] * np.sin(centre[seen])
    pad = 1.5 * resolution_m  # a ray end lies within a quarter cell of its bin's centre line; hits beyond
    bbox = np.array(
        [
            min(o[0], ex.min(initial=o[0])) - pad,
            min(o[1], ey.min(initial=o[1])) - pad,
            max(o[0], ex.max(initial=o[0])) + pad,
            max(o[1], ey.max(initial=o[1])) + pad,
        ]
    )
    return _ScanRays(o[:2].copy(), reach_per_bin, bbox)


def _window_max(
    values: NDArray[np.float64], lo: NDArray[np.int64], hi: NDArray[np.int64]
) -> NDArray[np.float64]:
    """max(values[lo..hi]) for each (lo, hi) on a circular array, hi - lo < len(values) (sparse table)."""
    n = len(values)
    ext = np.concatenate([values, values])
    levels = [ext]
    k = 1
    while 2 * k <= n:
        prev = levels[-1]
        levels.append(np.maximum(prev[:-k], prev[k:]))
        k *= 2
    lo_m = np.mod(lo, n)
    length = hi - lo + 1
    level = np.floor(np.log2(np.maximum(length, 1))).astype(np.int64)
    out = np.empty(len(lo), dtype=np.float64)
    for lv in np.unique(level):
        sel = level == lv
        arr = levels[int(lv)]
        a = lo_m[sel]
        out[sel] = np.maximum(arr[a], arr[a + length[sel] - (1 << int(lv))])
    return out


def _crossed_cells(
    shape: tuple[int, int], origin_grid_xy: NDArray[np.float64], resolution_m: float, scan: _ScanRays
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(iy, ix) of the cells the scan's rays cross (polar test, see the module docstring)."""
    h, w = shape
    lo_xy = np.floor((scan.bbox_xy_m[:2] - origin_grid_xy) / resolution_m).astype(np.int64)
    hi_xy = np.floor((scan.bbox_xy_m[2:] - origin_grid_xy) / resolution_m).astype(np.int64)
    ix = np.arange(max(lo_xy[0], 0), min(hi_xy[0], w - 1) + 1)
    iy = np.arange(max(lo_xy[1], 0), min(hi_xy[1], h - 1) + 1)
    if len(ix) == 0 or len(iy) == 0 or not np.any(scan.reach_per_bin_m > 0):
        return np.empty(0, np.int64), np.empty(0, np.int64)
    o_xy = scan.origin_xy_m
    cx = origin_grid_xy[0] + (ix + 0.5) * resolution_m - o_xy[0]
    cy = origin_grid_xy[1] + (iy + 0.5) * resolution_m - o_xy[1]
    dist = np.hypot(cx[None, :], cy[:, None]).ravel()
    bearing = np.arctan2(cy[:, None], cx[None, :]).ravel()
    n_bins = len(scan.reach_per_bin_m)
    near = dist < scan.reach_per_bin_m.max()
    dist, bearing = dist[near], bearing[near]
    half_angle = np.arcsin(np.minimum(1.0, 0.5 * resolution_m / np.maximum(dist, 1e-12)))
    to_bin = n_bins / (2 * math.pi)
    lo = np.floor((bearing - half_angle + math.pi) * to_bin).astype(np.int64)
    hi = np.floor((bearing + half_angle + math.pi) * to_bin).astype(np.int64)
    hi = np.minimum(hi, lo + n_bins - 1)
    crossed = _window_max(scan.reach_per_bin_m, lo, hi) > dist
    flat = np.flatnonzero(near)[crossed]
    return iy[flat // len(ix)], ix[flat % len(ix)]


def _crossed_within_span(
    origin_xy_m: NDArray[np.float64],
    centres_xy_m: NDArray[np.float64],
    low_m: NDArray[np.float64],
    high_m: NDArray[np.float64],
    rays: tuple[NDArray[Any], NDArray[Any], NDArray[Any], NDArray[Any]],
    origin_height_m: float,
    resolution_m: float,
) -> NDArray[np.bool_]:
    """Whether some ray of the scan passes each cell (centre (K, 2)) at a height in [low, high].

    ``rays`` are the points' x, y relative to the origin, their heights above the floor and the reach
    of their crossings; a ray passes a cell when its bearing is within the cell's inscribed circle
    (as in :func:`_crossed_cells`) and it reaches beyond the centre; its height there is interpolated
    from the sensor's to the point's.
    """
    x, y, z, reach = rays
    keep = reach > 0
    x, y, z, reach = x[keep], y[keep], z[keep], reach[keep].astype(np.float64, copy=False)
    out = np.zeros(len(centres_xy_m), bool)
    if not len(x):
        return out
    bearing = np.arctan2(y, x).astype(np.float64)
    order = np.argsort(bearing, kind="stable")
    bearing, reach = bearing[order], reach[order]
    length = np.hypot(x, y).astype(np.float64)[order]
    z_end = z.astype(np.float64)[order]
    rel = centres_xy_m - origin_xy_m
    dist = np.hypot(rel[:, 0], rel[:, 1])
    b = np.arctan2(rel[:, 1], rel[:, 0])
    half = np.arcsin(np.minimum(1.0, 0.5 * resolution_m / np.maximum(dist, 1e-12)))
    # each cell's bearing window as index ranges into the sorted rays (two where it wraps at +-pi)
    starts, stops, owner = [], [], []
    for shift in (-2 * math.pi, 0.0, 2 * math.pi):
        lo = np.searchsorted(bearing, b - half + shift, side="left")
        hi = np.searchsorted(bearing, b + half + shift, side="right")
        sel = hi > lo
        starts.append(lo[sel])
        stops.append(hi[sel])
        owner.append(np.flatnonzero(sel))
    lo_i, hi_i, cell = np.concatenate(starts), np.concatenate(stops), np.concatenate(owner)
    if not len(cell):
        return out
    counts = hi_i - lo_i
    pair_cell = np.repeat(cell, counts)
    first = np.repeat(lo_i - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
    ray = first + np.arange(len(pair_cell))
    d = dist[pair_cell]
    height = origin_height_m + (z_end[ray] - origin_height_m) * d / np.maximum(length[ray], 1e-12)
    ok = (reach[ray] > d) & (height >= low_m[pair_cell]) & (height <= high_m[pair_cell])
    out[pair_cell[ok]] = True
    return out


def build_occupancy_grid(
    scans: Iterable[tuple[ArrayLike, ArrayLike]],
    resolution_m: float,
    floor_z_m: float,
    min_height_m: float = 0.10,
    max_height_m: float = 2.0,
    max_range_m: float | None = None,
    *,
    min_hit_fraction: float = MIN_HIT_FRACTION,
    margin_m: float | None = None,
) -> OccupancyGrid:
    """The occupancy grid seen by ``scans`` (rules in the module docstring).

    Args:
        scans: ``(origin_xyz (3,), points_xyz (N, 3))`` per sensor per keyframe, odom frame, metres
            (float32 or float64; NaN points are ignored).
        resolution_m: cell size.
        floor_z_m: z of the floor in odom; heights are ``z - floor_z_m``.
        min_height_m, max_height_m: the height band whose points are obstacles.
        max_range_m: rays are cut at this 2D distance from the origin (their points then hit nothing).
        min_hit_fraction: share of the scans seeing a cell that must hit it, in (0, 1].
        margin_m: unknown border around everything seen (default: two cells).

    The grid covers every origin and every (cut) ray end, plus the margin.
    """
    if not (math.isfinite(resolution_m) and resolution_m > 0):
        raise ValueError(f"resolution_m must be positive, got {resolution_m}")
    if not min_height_m < max_height_m:
        raise ValueError(f"min_height_m {min_height_m} must be below max_height_m {max_height_m}")
    if not 0 < min_hit_fraction <= 1:
        raise ValueError(f"min_hit_fraction must be in (0, 1], got {min_hit_fraction}")
    scan_list = list(scans)
    if not scan_list:
        raise ValueError("build_occupancy_grid needs at least one scan")
    bands = (resolution_m, min_height_m, max_height_m, max_range_m)
    boxes = np.array([_bounds(o, p, max_range_m, i) for i, (o, p) in enumerate(scan_list)])
    margin = 2 * resolution_m if margin_m is None else margin_m
    origin_grid = np.floor((boxes[:, :2].min(axis=0) - margin) / resolution_m) * resolution_m
    top = boxes[:, 2:].max(axis=0) + margin
    w, h = (np.floor((top - origin_grid) / resolution_m).astype(np.int64) + 1).tolist()
    hit_scans = np.zeros(h * w, np.int32)
    crossed_scans = np.zeros(h * w, np.int32)
    hit_low_m = np.full(h * w, np.inf)
    hit_high_m = np.full(h * w, -np.inf)

    def scan_hits(i: int, origin: ArrayLike, points: ArrayLike):  # type: ignore[no-untyped-def]
        o, x, y, z = _relative(origin, points, floor_z_m, i)
        reach, band = _reach(x, y, z, *bands)
        gx = np.floor((x[band] + (o[0] - origin_grid[0])) / resolution_m).astype(np.int64)
        gy = np.floor((y[band] + (o[1] - origin_grid[1])) / resolution_m).astype(np.int64)
        ok = (gx >= 0) & (gx < w) & (gy >= 0) & (gy < h)
        return o, x, y, z, reach, gy[ok] * w + gx[ok], z[band][ok].astype(np.float64, copy=False)

    # pass 1: the hits, and the height span of each cell's hits over all scans
    for i, (origin, points) in enumerate(scan_list):
        *_, hit_flat, z_hit = scan_hits(i, origin, points)
        hit_scans[np.unique(hit_flat)] += 1
        np.minimum.at(hit_low_m, hit_flat, z_hit)
        np.maximum.at(hit_high_m, hit_flat, z_hit)
    ever_hit = hit_scans > 0
    tol_m = 0.25 * resolution_m
    hit_here = np.zeros(h * w, bool)  # this scan's hits, cleared after each scan
    # pass 2: the crossings; of a cell something was hit in, only those within its height span
    for i, (origin, points) in enumerate(scan_list):
        o, x, y, z, reach, hit_flat, _ = scan_hits(i, origin, points)
        cy, cx = _crossed_cells((h, w), origin_grid, resolution_m, _bin_rays(o, x, y, reach, resolution_m))
        crossed_flat = cy * w + cx  # distinct and increasing (row-major)
        hit_here[hit_flat] = True
        crossed_flat = crossed_flat[~hit_here[crossed_flat]]  # within one scan a hit wins
        hit_here[hit_flat] = False
        crossed_scans[crossed_flat[~ever_hit[crossed_flat]]] += 1
        cand = crossed_flat[ever_hit[crossed_flat]]
        if len(cand):
            centre = origin_grid + (np.column_stack([cand % w, cand // w]) + 0.5) * resolution_m
            through = _crossed_within_span(
                o[:2],
                centre,
                hit_low_m[cand] - tol_m,
                hit_high_m[cand] + tol_m,
                (x, y, z, reach),
                float(o[2] - floor_z_m),
                resolution_m,
            )
            crossed_scans[cand[through]] += 1
    occupied = (hit_scans > 0) & (hit_scans >= min_hit_fraction * (hit_scans + crossed_scans))
    cells = np.full(h * w, UNKNOWN, np.int8)
    cells[(crossed_scans > 0) & ~occupied] = FREE
    cells[occupied] = OCCUPIED
    # a cell's top: the highest hit in it and its 8 neighbours (the map points are a sample: one
    # cell's highest hit is often well below the obstacle's top); near the band's top: of any height
    padded = np.pad(hit_high_m.reshape(h, w), 1, constant_values=-np.inf)
    high = np.max([padded[i : i + h, j : j + w] for i in range(3) for j in range(3)], axis=0).ravel()
    tall = high >= max_height_m - TALL_MARGIN_M
    top = np.where(occupied, np.where(tall, np.inf, floor_z_m + high), np.nan).astype(np.float32)
    return OccupancyGrid(origin_grid, resolution_m, cells.reshape(h, w), top.reshape(h, w))


def mark_free_disc(grid: OccupancyGrid, xy_m: ArrayLike, radius_m: float) -> OccupancyGrid:
    """A copy of ``grid`` with every cell whose centre is within ``radius_m`` of a point of
    ``xy_m`` (K, 2) set FREE (the robot's own driven path: it was there). Off-grid parts are dropped."""
    xy = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    cells = grid.cells.copy()
    res = grid.resolution_m
    n = math.ceil(radius_m / res) + 1
    offs = np.arange(-n, n + 1)
    oy2, ox2 = np.meshgrid(offs, offs, indexing="ij")
    oy, ox = oy2.ravel(), ox2.ravel()
    h, w = grid.shape
    for chunk in np.array_split(xy, max(1, len(xy) // 2048 + 1)):
        if not len(chunk):
            continue
        base = grid.cell_index(chunk)
        iy = base[:, :1] + oy[None, :]
        ix = base[:, 1:] + ox[None, :]
        cx = grid.origin_xy_m[0] + (ix + 0.5) * res - chunk[:, :1]
        cy = grid.origin_xy_m[1] + (iy + 0.5) * res - chunk[:, 1:]
        sel = (cx**2 + cy**2 <= radius_m**2) & (iy >= 0) & (iy < h) & (ix >= 0) & (ix < w)
        cells[iy[sel], ix[sel]] = FREE
    top = None
    if grid.top_z_m is not None:
        top = np.where(cells == OCCUPIED, grid.top_z_m, np.float32(np.nan)).astype(np.float32)
    return OccupancyGrid(grid.origin_xy_m, res, cells, top)


RAY_GAP_CELLS = 2
"""Unknown gaps up to this many cells wide between free cells are closed (:func:`close_ray_gaps`)."""


def close_ray_gaps(grid: OccupancyGrid, max_gap_cells: int = RAY_GAP_CELLS) -> OccupancyGrid:
    """A copy of ``grid`` with the unknown cells that lie in a gap of at most ``max_gap_cells``
    between two free cells (along a row, a column or a diagonal) set FREE, unless an occupied cell
    is within ``max_gap_cells`` of them.

    Far from the sensor, neighbouring rays of a scan pass more than a cell apart: the free space
    they cross is combed with single unknown cells, and strips of them a cell wide, where no ray
    passed. Counted as obstacles, they leave the open floor metres from any wall short of the
    clearance a plan keeps (a 30 m hall's goals in front of its walls all were). An obstacle there
    would have been hit by the rays on either side, unless thinner than the gap; cells near a hit
    (a shadow behind an obstacle) stay unknown, as do wider unknown regions."""
    cells = grid.cells
    unknown = cells == UNKNOWN
    if not unknown.any():
        return grid
    g = max(int(max_gap_cells), 1)
    free = np.pad(cells == FREE, g, constant_values=False)
    occ = np.pad(cells == OCCUPIED, g, constant_values=False)
    h, w = cells.shape

    def shifted(a: NDArray[np.bool_], dy: int, dx: int) -> NDArray[np.bool_]:
        return a[g + dy : g + dy + h, g + dx : g + dx + w]

    near_hit = np.zeros_like(unknown)
    for dy in range(-g, g + 1):
        for dx in range(-g, g + 1):
            near_hit |= shifted(occ, dy, dx)
    # a free cell within the gap on both sides of the cell, along one of four directions: the gap
    # from the free cell at -a to the one at +b holds a + b - 1 <= g cells
    bridged = np.zeros_like(unknown)
    for uy, ux in ((0, 1), (1, 0), (1, 1), (1, -1)):
        for a in range(1, g + 1):
            before = shifted(free, -a * uy, -a * ux)
            for b in range(1, g + 2 - a):
                bridged |= before & shifted(free, b * uy, b * ux)
    fill = unknown & bridged & ~near_hit
    if not fill.any():
        return grid
    out = cells.copy()
    out[fill] = FREE
    return OccupancyGrid(grid.origin_xy_m, grid.resolution_m, out, grid.top_z_m)


# ------------------------------------------------------------------------------------------ clearance
def clearance_map(grid: OccupancyGrid) -> NDArray[np.float64]:
    """(H, W) metres from each cell centre to the nearest non-free cell (OCCUPIED or UNKNOWN; beyond
    the grid counts as unknown), measured to that cell's near edge: centre distance minus half a
    cell, 0 on non-free cells. A 1-Lipschitz lower bound of the distance to unseen or blocked space."""
    free = np.pad(grid.cells == FREE, 1, constant_values=False)
    dist_cells = np.sqrt(squared_distance_cells(free))[1:-1, 1:-1]
    return np.where(dist_cells > 0, (dist_cells - 0.5) * grid.resolution_m, 0.0)


def squared_distance_cells(free: NDArray[np.bool_]) -> NDArray[np.int64]:
    """(H, W) squared distance, in cells, from each cell to the nearest cell where ``free`` (H, W) is
    False (0 there), exact in integers: ``scipy.ndimage.distance_transform_edt(free) ** 2`` without
    importing scipy (a tenth of a second of every plan-next). Separable, as that transform: the
    distance along each column, then per row the least ``g(i, k)^2 + (j - k)^2`` over the columns k.
    ``free`` must hold at least one False in every column (a padded border does)."""
    free = np.asarray(free, bool)
    h, w = free.shape
    if not w:
        return np.zeros((h, w), np.int64)
    rows = np.arange(h)[:, None]
    above = np.maximum.accumulate(np.where(free, -h - 1, rows), axis=0)  # last blocked row at or above
    below = np.minimum.accumulate(np.where(free, 2 * h + 1, rows)[::-1], axis=0)[::-1]
    g = np.minimum(rows - above, below - rows).astype(np.int64)  # along the column
    g2 = g * g
    cols = np.arange(w)
    dj2 = (cols[:, None] - cols[None, :]) ** 2  # (j, k)
    out = np.empty((h, w), np.int64)
    step = max(1, 2_000_000 // max(w * w, 1))  # rows at a time: a few MB
    for a in range(0, h, step):
        out[a : a + step] = np.min(g2[a : a + step, None, :] + dj2[None], axis=2)
    return out


def clear_samples(
    grid: OccupancyGrid,
    xy_m: ArrayLike,
    radius_m: float,
    clearance_m: float,
    clearance: NDArray[np.float64] | None = None,
) -> NDArray[np.bool_]:
    """(K,) whether a disc of ``radius_m`` at each sample ``xy_m`` (K, 2) keeps ``clearance_m`` from
    every non-free cell: the cell's clearance minus the sample's offset from the cell centre
    (a lower bound of the clearance at the sample) >= radius + clearance. Off-grid samples are not
    clear. ``clearance``: :func:`clearance_map` of the grid, to reuse it over many paths."""
    cmap = clearance_map(grid) if clearance is None else clearance
    if cmap.shape != grid.shape:
        raise ValueError(f"clearance map shape {cmap.shape} differs from the grid's {grid.shape}")
    xy = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    idx = grid.cell_index(xy)
    inside = grid.contains(idx)
    out = np.zeros(len(xy), bool)
    ii = idx[inside]
    offset = np.hypot(*(xy[inside] - grid.cell_centers_xy(ii)).T)
    out[inside] = cmap[ii[:, 0], ii[:, 1]] - offset >= radius_m + clearance_m
    return out


def path_is_clear(
    grid: OccupancyGrid,
    xy_m: ArrayLike,
    radius_m: float,
    clearance_m: float,
    clearance: NDArray[np.float64] | None = None,
) -> bool:
    """Whether every sample of a path ``xy_m`` (K, 2) is clear (:func:`clear_samples`)."""
    return bool(np.all(clear_samples(grid, xy_m, radius_m, clearance_m, clearance)))
