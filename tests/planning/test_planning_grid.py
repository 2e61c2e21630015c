"""The occupancy grid: hits and crossings per scan, walking people freed, clearance and path checks."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from calibtool.errors import ConfigError
from calibtool.planning.grid import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    OccupancyGrid,
    build_occupancy_grid,
    clear_samples,
    clearance_map,
    close_ray_gaps,
    mark_free_disc,
    path_is_clear,
    squared_distance_cells,
)

HALF_ROOM_M = 2.025  # walls at x, y = +-2.025: mid-cell
RES_M = 0.05
SENSOR_Z_M = 0.5


def _room_scan(
    origin_xy: tuple[float, float],
    rng: np.random.Generator,
    n_bearings: int = 720,
    box: tuple[float, float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """A scan of the square room from ``origin_xy``: wall points in the height band, floor points
    on the way, and (optionally) a round obstacle ``box`` = (x, y, radius) hit first where in the way."""
    o = np.array([*origin_xy, SENSOR_Z_M])
    bearing = np.linspace(-math.pi, math.pi, n_bearings, endpoint=False) + rng.uniform(0, 1e-3)
    d = np.column_stack([np.cos(bearing), np.sin(bearing)])
    with np.errstate(divide="ignore"):
        t = np.min(np.where(d != 0, (np.sign(d) * HALF_ROOM_M - o[:2]) / d, np.inf), axis=1)
    if box is not None:
        c = np.array(box[:2]) - o[:2]
        proj = d @ c
        perp2 = c @ c - proj**2
        hit = (proj > 0) & (perp2 < box[2] ** 2)
        t_box = proj - np.sqrt(np.maximum(box[2] ** 2 - perp2, 0))
        t = np.where(hit & (t_box < t), t_box, t)
    walls = np.column_stack([o[:2] + d * t[:, None], rng.uniform(0.3, 1.5, n_bearings)])
    frac = rng.uniform(0.2, 0.9, n_bearings)
    floor = np.column_stack([o[:2] + d * (t * frac)[:, None], np.zeros(n_bearings)])
    return o, np.vstack([walls, floor])


def _room_grid(rng: np.random.Generator, **kw) -> OccupancyGrid:
    scans = [_room_scan((x, y), rng, **kw) for x, y in [(0.0, 0.0), (0.5, -0.3), (-0.6, 0.4)]]
    return build_occupancy_grid(scans, RES_M, floor_z_m=0.0)


def test_room_walls_occupied_inside_free_outside_unknown():
    g = _room_grid(np.random.default_rng(0))
    v = g.values_at
    assert list(v([[0.0, 0.0], [1.5, 1.5], [-1.7, 0.2], [1.0, -1.8]])) == [FREE] * 4
    assert list(v([[HALF_ROOM_M, 0.3], [-0.4, -HALF_ROOM_M], [0.2, HALF_ROOM_M]])) == [OCCUPIED] * 3
    assert list(v([[HALF_ROOM_M + 0.07, 0.0], [100.0, 0.0]])) == [UNKNOWN, UNKNOWN]
    # the wall is one ring of cells: no occupied cell well inside the room
    idx = np.argwhere(g.cells == OCCUPIED)
    centres = g.cell_centers_xy(idx)
    assert np.all(np.max(np.abs(centres), axis=1) > HALF_ROOM_M - RES_M)


def test_a_static_obstacle_stays_and_a_passing_person_is_freed():
    rng = np.random.default_rng(1)
    person = (1.0, 0.0, 0.2)
    origins = [(-0.5, y) for y in np.linspace(-0.6, 0.6, 10)]
    static = [_room_scan(o, rng, box=person) for o in origins]
    passing = [_room_scan(o, rng, box=person if i == 0 else None) for i, o in enumerate(origins)]
    g_static = build_occupancy_grid(static, RES_M, floor_z_m=0.0)
    g_passing = build_occupancy_grid(passing, RES_M, floor_z_m=0.0)
    front = [[person[0] - person[1] - 0.18, 0.0]]  # on the obstacle's near face
    assert g_static.values_at(front)[0] == OCCUPIED
    assert g_passing.values_at(front)[0] == FREE
    # a higher fraction frees the obstacle too; a fraction of 1/10 keeps the person
    kept = build_occupancy_grid(passing, RES_M, floor_z_m=0.0, min_hit_fraction=0.05)
    assert kept.values_at(front)[0] == OCCUPIED


def _crate_scan(
    origin_xy: tuple[float, float], rng: np.random.Generator, crate: tuple[float, float, float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """A scan of the room from a sensor 1 m up with a round crate ``(x, y, radius, top_m)`` in it:
    each ray aims at a wall point (0.1 to 1.9 m up) or a floor point and ends on the crate where it
    passes the crate's circle below its top."""
    zs = 1.0
    o = np.array([*origin_xy, zs])
    n = 720
    bearing = np.linspace(-math.pi, math.pi, n, endpoint=False) + rng.uniform(0, 1e-3)
    d = np.column_stack([np.cos(bearing), np.sin(bearing)])
    with np.errstate(divide="ignore"):
        t_wall = np.min(np.where(d != 0, (np.sign(d) * HALF_ROOM_M - o[:2]) / d, np.inf), axis=1)
    c = np.array(crate[:2]) - o[:2]
    proj = d @ c
    perp2 = c @ c - proj**2
    meets = (proj > 0) & (perp2 < crate[2] ** 2)
    t_box = proj - np.sqrt(np.maximum(crate[2] ** 2 - perp2, 0))
    clouds = []
    for t_end, z_end in ((t_wall, rng.uniform(0.1, 1.9, n)), (t_wall * rng.uniform(0.2, 0.95, n), 0.0)):
        z_at_box = zs + (z_end - zs) * t_box / t_end
        blocked = meets & (t_box < t_end) & (z_at_box <= crate[3])
        t = np.where(blocked, t_box, t_end)
        z = np.where(blocked, z_at_box, z_end)
        clouds.append(np.column_stack([o[:2] + d * t[:, None], z]))
    return o, np.vstack(clouds)


def test_a_low_crate_stays_occupied_under_rays_that_pass_over_it():
    """Rays from a sensor above a 0.6 m crate to the wall behind cross the crate's cells in 2D; they
    pass over it, so they must not free it (the grid is the planner's collision map)."""
    rng = np.random.default_rng(3)
    crate = (0.8, 0.0, 0.2, 0.6)
    origins = [(x, y) for x in (-1.5, -0.8, 0.0) for y in (-1.0, 0.0, 1.0)]
    g = build_occupancy_grid([_crate_scan(o, rng, crate) for o in origins], RES_M, floor_z_m=0.0)
    ring = np.linspace(-math.pi, math.pi, 72, endpoint=False)
    face = np.column_stack([crate[0] + 0.17 * np.cos(ring), 0.17 * np.sin(ring)])
    seen = g.values_at(face) != UNKNOWN
    assert seen.sum() > 20  # the sensor saw much of the crate's rim
    near = (np.abs(face[:, 0] - crate[0]) < 0.2) & (face[:, 0] < crate[0] + 0.05)
    occupied_near = g.values_at(face[near]) == OCCUPIED
    assert occupied_near.mean() > 0.5, occupied_near
    # a robot is not planned through the crate, and is planned past it
    through = np.column_stack([np.linspace(-1.0, 1.6, 60), np.zeros(60)])
    past = np.column_stack([np.linspace(-1.0, 1.6, 60), np.full(60, -0.7)])
    assert not path_is_clear(g, through, radius_m=0.1, clearance_m=0.05)
    assert path_is_clear(g, past, radius_m=0.1, clearance_m=0.05)


def test_heights_outside_the_band_are_not_obstacles_and_max_range_cuts_rays():
    o = np.array([0.0, 0.0, 0.5])
    pts = np.array([[1.0, 0.0, 0.05], [0.0, 1.0, 2.5], [-1.0, 0.0, 0.8], [0.0, -3.0, 0.8]])
    g = build_occupancy_grid([(o, pts)], RES_M, floor_z_m=0.0, max_range_m=2.0)
    v = g.values_at
    assert v([[0.99, 0.0]])[0] == FREE  # a floor point's own cell is seen free
    assert v([[0.0, 0.99]])[0] != OCCUPIED  # above the band: not an obstacle
    assert v([[-0.99, 0.0]])[0] == OCCUPIED
    assert v([[-1.3, 0.0]])[0] == UNKNOWN and v([[-0.9, 0.0]])[0] == FREE  # rays stop at the hit
    assert v([[0.0, -1.5]])[0] == FREE and v([[0.0, -2.8]])[0] == UNKNOWN  # cut at 2 m, no hit
    # the floor height is taken into account
    g_low = build_occupancy_grid([(o, pts)], RES_M, floor_z_m=-1.0)
    assert g_low.values_at([[1.0, 0.0]])[0] == OCCUPIED


def test_building_is_fast_enough_for_a_drive():
    rng = np.random.default_rng(2)
    base = [_room_scan((0.0, 0.0), rng, n_bearings=12_000) for _ in range(3)]
    shift = np.array([0.001, 0.0, 0.0])
    scans = [(o + i * shift, p) for i in range(150) for o, p in base[:2]]  # 300 scans of 24k points
    t0 = time.perf_counter()
    g = build_occupancy_grid(scans, RES_M, floor_z_m=0.0)
    assert time.perf_counter() - t0 < 10.0  # about 1 s on one core; generous for a loaded machine
    assert g.values_at([[0.0, 0.0]])[0] == FREE


def test_npz_round_trip_and_malformed_arrays(tmp_path):
    g = _room_grid(np.random.default_rng(3))
    path = tmp_path / "grid.npz"
    np.savez(path, **g.to_arrays())
    with np.load(path) as data:
        back = OccupancyGrid.from_arrays(data, str(path))
    assert np.array_equal(back.cells, g.cells) and back.resolution_m == g.resolution_m
    assert np.array_equal(back.origin_xy_m, g.origin_xy_m)
    # the tops: the walls' highest hits (wall points are 0.3 to 1.5 m up), NaN off them
    occ = g.cells == OCCUPIED
    assert np.array_equal(back.top_z_m, g.top_z_m, equal_nan=True)
    assert np.all(np.isnan(g.top_z_m[~occ])) and np.all((g.top_z_m[occ] > 0.3) & (g.top_z_m[occ] <= 1.5))
    assert (
        OccupancyGrid.from_arrays({k: v for k, v in g.to_arrays().items() if k != "top_z_m"}).top_z_m is None
    )
    with pytest.raises(ConfigError, match="top_z_m"):
        OccupancyGrid.from_arrays({**g.to_arrays(), "top_z_m": np.zeros((2, 2))})
    arrays = g.to_arrays()
    with pytest.raises(ConfigError, match="lacks cells"):
        OccupancyGrid.from_arrays({k: v for k, v in arrays.items() if k != "cells"})
    with pytest.raises(ConfigError, match="only -1"):
        OccupancyGrid.from_arrays({**arrays, "cells": np.full((2, 2), 5)})
    with pytest.raises(ConfigError, match="integers"):
        OccupancyGrid.from_arrays({**arrays, "cells": np.zeros((2, 2), float)})
    assert not g.cells.flags.writeable


def _free_grid(h: int = 40, w: int = 60) -> np.ndarray:
    return np.full((h, w), FREE, np.int8)


def test_clearance_is_distance_to_the_nearest_non_free_cell_edge():
    cells = _free_grid()
    cells[20, 30] = OCCUPIED
    g = OccupancyGrid(np.array([0.0, 0.0]), 0.1, cells)
    c = clearance_map(g)
    assert c[20, 30] == 0.0
    assert c[20, 31] == pytest.approx(0.05)  # half a cell: the shared edge
    assert c[20, 35] == pytest.approx(0.45)
    assert c[24, 33] == pytest.approx(0.5 - 0.05)
    assert c[0, 10] == pytest.approx(0.05)  # beyond the grid counts as unknown
    cells[5, 5] = UNKNOWN
    assert clearance_map(OccupancyGrid(np.zeros(2), 0.1, cells))[5, 7] == pytest.approx(0.15)


def test_squared_distances_equal_scipys_exact_transform():
    from scipy.ndimage import distance_transform_edt

    rng = np.random.default_rng(7)
    for _ in range(60):
        h, w = (int(v) for v in rng.integers(1, 30, 2))
        free = np.pad(rng.random((h, w)) < rng.uniform(0.3, 1.0), 1, constant_values=False)
        d2 = squared_distance_cells(free)
        assert d2.dtype == np.int64
        assert np.array_equal(np.sqrt(d2), distance_transform_edt(free))


def test_path_checks_keep_radius_plus_clearance_and_refuse_unknown_and_off_grid():
    cells = _free_grid()
    cells[:, 45:] = UNKNOWN
    cells[10, 20] = OCCUPIED
    g = OccupancyGrid(np.array([-1.0, -1.0]), 0.1, cells)
    # obstacle cell centre at (1.05, 0.05); unknown from x = 3.5
    clear = clear_samples(g, [[1.05, 1.0], [1.05, 0.45], [3.0, 1.5], [2.5, 1.5], [9.0, 0.0]], 0.3, 0.1)
    assert list(clear) == [True, False, False, True, False]
    assert path_is_clear(g, [[0.0, 1.5], [2.0, 1.5]], 0.3, 0.1)
    assert not path_is_clear(g, [[0.0, 1.5], [3.3, 1.5]], 0.3, 0.1)
    cmap = clearance_map(g)
    assert path_is_clear(g, [[0.0, 1.5]], 0.3, 0.1, clearance=cmap)
    with pytest.raises(ValueError, match="shape"):
        clear_samples(g, [[0.0, 0.0]], 0.3, 0.1, clearance=cmap[1:])


def test_mark_free_disc_frees_the_driven_path_only():
    cells = np.full((40, 40), UNKNOWN, np.int8)
    cells[0, 0] = OCCUPIED
    g = OccupancyGrid(np.array([0.0, 0.0]), 0.1, cells)
    freed = mark_free_disc(g, [[2.0, 2.0], [2.5, 2.0], [100.0, 0.0]], 0.3)
    assert freed.values_at([[2.0, 2.25], [2.75, 2.0], [2.25, 2.0]]).tolist() == [FREE, FREE, FREE]
    assert freed.values_at([[2.0, 2.45], [1.6, 2.0]]).tolist() == [UNKNOWN, UNKNOWN]
    assert freed.cells[0, 0] == OCCUPIED and g.cells[20, 20] == UNKNOWN  # input unchanged


def _comb(h: int = 40, w: int = 40) -> np.ndarray:
    """Free space with the gaps far rays leave: single unknown cells and a one-cell strip."""
    cells = np.full((h, w), FREE, np.int8)
    cells[10, 10] = UNKNOWN
    cells[20, 5:15] = UNKNOWN  # a strip a cell wide: bridged across it
    cells[30:32, 30:32] = UNKNOWN  # a 2 x 2 pocket: bridged
    return cells


def test_close_ray_gaps_frees_the_gaps_between_rays() -> None:
    cells = _comb()
    grid = OccupancyGrid(np.zeros(2), RES_M, cells)
    closed = close_ray_gaps(grid)
    assert (closed.cells == FREE).all()
    assert (grid.cells == cells).all()  # the input is not changed
    # the clearance in the middle of the comb is the open space's, not a cell's
    assert clearance_map(closed)[20, 10] > 10 * RES_M
    assert clearance_map(grid)[20, 10] == 0.0


def test_close_ray_gaps_keeps_wide_unknown_regions_and_shadows() -> None:
    cells = np.full((40, 40), FREE, np.int8)
    cells[5:15, 5:15] = UNKNOWN  # never seen: wider than a gap
    cells[25, 25] = OCCUPIED  # a pole, its shadow behind it a cell wide
    cells[25, 26:36] = UNKNOWN
    cells[0:40, 38:40] = UNKNOWN  # beyond the last ray, at the edge: only one side free
    closed = close_ray_gaps(OccupancyGrid(np.zeros(2), RES_M, cells))
    assert (closed.cells[7:13, 7:13] == UNKNOWN).all()  # the inside of the region stays unknown
    assert closed.cells[25, 25] == OCCUPIED
    assert (closed.cells[25, 26:28] == UNKNOWN).all()  # next to the hit: stays unknown
    assert (closed.cells[:, 39] == UNKNOWN).all()
    # a gap of three cells is not bridged with the default of two
    cells = np.full((20, 20), FREE, np.int8)
    cells[5:8, 10] = UNKNOWN
    cells[5:8, 9] = UNKNOWN
    cells[5:8, 11] = UNKNOWN
    closed = close_ray_gaps(OccupancyGrid(np.zeros(2), RES_M, cells))
    assert closed.cells[6, 10] == UNKNOWN
    assert (close_ray_gaps(OccupancyGrid(np.zeros(2), RES_M, cells), 3).cells == FREE).all()
