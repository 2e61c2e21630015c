"""The belief's plane extents: a far wall seen as a LiDAR's rings is filled between them; the
planner's thinned samples stand for the area they were thinned from; a short-range sensor's samples
lie on a grid of its own, one per cube of a plane however densely the plane was seen."""

from __future__ import annotations

import numpy as np

from calibtool.pipeline.belief import EXTENT_VOXEL_M, WALL_GAP_M, _close_vertical_gaps
from calibtool.planning.belief import N_AZIMUTH_BINS, N_ELEVATION_BINS, Grid, LogBelief, SensorModel
from calibtool.planning.predict import MAX_SAMPLES_PER_LANDMARK, SeenParts, seen_parts_for


def _rings(heights_m: list[float], x_m: np.ndarray) -> np.ndarray:
    """Samples of the wall y = 3 at the given heights (rows), along x."""
    return np.array([[x, 3.0, z] for z in heights_m for x in x_m], np.float32)


def test_gaps_between_rings_are_filled_and_doorways_and_floors_are_not() -> None:
    x = np.arange(0.05, 2.0, EXTENT_VOXEL_M)
    wall = _rings([0.35, 0.75, 1.15], x)  # rings 0.4 m apart: gaps of 3 pixels
    tall = _rings([0.35, 0.35 + WALL_GAP_M + 0.4], x + 3.0)  # a window taller than WALL_GAP_M
    floor = np.array([[x_, y_, 0.0] for x_ in x for y_ in (0.05, 0.75)], np.float32)
    xyz = np.concatenate([wall, tall, floor])
    lm = np.r_[np.full(len(wall), 1), np.full(len(tall), 1), np.full(len(floor), 0)].astype(np.int64)
    mask = np.r_[
        np.full(len(wall) // 3 * 2, 0b01),
        np.full(len(wall) // 3, 0b10),
        np.full(len(tall), 0b01),
        np.full(len(floor), 0b01),
    ].astype(np.int64)
    coeffs = {0: np.array([0.0, 0.0, 1.0, 0.0]), 1: np.array([0.0, -1.0, 0.0, 3.0])}
    out_xyz, out_lm, out_mask = _close_vertical_gaps(xyz, lm, mask, coeffs)
    added = out_xyz[len(xyz) :]
    assert np.array_equal(out_xyz[: len(xyz)], xyz) and np.array_equal(out_lm[: len(xyz)], lm)
    assert np.all(out_lm[len(xyz) :] == 1)  # the floor is not filled
    assert np.allclose(added[:, 1], 3.0, atol=1e-6)  # on the wall's plane
    # between the rings of the first wall: every column, 3 pixels per gap, 2 gaps
    in_wall = added[:, 0] < 2.0
    assert in_wall.sum() == len(x) * 2 * 3
    assert not np.any(~in_wall)  # the window is not filled
    z = np.sort(np.unique(np.round(added[in_wall, 2], 3)))
    assert np.allclose(z, [0.45, 0.55, 0.65, 0.85, 0.95, 1.05], atol=1e-3)
    # a filled pixel carries the sensors of the rings on both sides
    upper = added[in_wall, 2] > 0.8
    assert np.all(out_mask[len(xyz) :][in_wall][upper] == 0b11)
    assert np.all(out_mask[len(xyz) :][in_wall][~upper] == 0b01)


def _log(xyz: np.ndarray, ext_lm: np.ndarray) -> LogBelief:
    return LogBelief(
        name="log",
        T_odom_last=np.eye(4),
        last_stamp_ns=0,
        landmark_ids=np.array([3, 7]),
        landmark_coeffs=np.array([[0.0, 0.0, 1.0, 0.0], [1.0, 0.0, 0.0, -2.0]]),
        landmark_is_floor=np.array([True, False]),
        extent_xyz=np.asarray(xyz, np.float32),
        extent_landmark=ext_lm,
        extent_sensors=np.ones(len(ext_lm), np.int64),
        obs_sensor=np.zeros(0, np.int64),
        obs_landmark=np.zeros(0, np.int64),
        obs_T_odom_sensor=np.zeros((0, 4, 4)),
        obs_n_inliers=np.zeros(0, np.int64),
        obs_rms_m=np.zeros(0),
        path_xy_m=np.zeros((1, 2)),
        grid=Grid(np.zeros(2), 0.1, np.zeros((2, 2), np.int8)),
    )


def test_the_thinned_samples_stand_for_the_area_they_were_thinned_from() -> None:
    rng = np.random.default_rng(0)
    sizes = {3: 50, 7: 10 * MAX_SAMPLES_PER_LANDMARK + 3}
    ext_lm = np.concatenate([np.full(n, j) for j, n in sizes.items()]).astype(np.int64)
    log = _log(rng.uniform(-1, 1, (len(ext_lm), 3)), ext_lm)
    parts = SeenParts.of(log)
    w = parts.weights()
    for j, n in sizes.items():
        kept = parts.landmark == j
        assert kept.sum() <= MAX_SAMPLES_PER_LANDMARK
        assert abs(w[kept].sum() - n) < 1e-9
    assert np.all(w[parts.landmark == 3] == 1.0) and np.all(w[parts.landmark == 7] > 10.0)


def _sensor(range_hi_m: float) -> SensorModel:
    mask = np.ones((N_ELEVATION_BINS, N_AZIMUTH_BINS), bool)
    return SensorModel("s", "rgbd", 10.0, mask, (0.5, range_hi_m), 1.0)


def test_a_short_range_sensors_samples_count_area_not_how_densely_a_part_was_seen() -> None:
    # the wall x = 2 (landmark 7), 20 m long and 2 m tall: its first half seen densely (a camera
    # close by, 10 cm samples), its second half sparsely (a LiDAR from far, 40 cm samples)
    dense = np.array([[2.0, y, z] for y in np.arange(0.05, 10.0, 0.1) for z in np.arange(0.05, 2.0, 0.1)])
    sparse = np.array([[2.0, y, z] for y in np.arange(10.2, 20.0, 0.4) for z in np.arange(0.2, 2.0, 0.4)])
    floor = np.array([[x, y, 0.0] for x in np.arange(-2.0, 2.0, 0.1) for y in np.arange(0.0, 20.0, 0.1)])
    xyz = np.concatenate([dense, sparse, floor])
    ext_lm = np.r_[np.full(len(dense) + len(sparse), 7), np.full(len(floor), 3)].astype(np.int64)
    log = _log(xyz, ext_lm)
    camera = seen_parts_for(log, _sensor(4.8))  # spacing 0.4 m
    assert np.all(camera.weights() == 1.0)
    wall = camera.landmark == 7
    first = wall & (camera.xyz[:, 1] < 10.0)
    second = wall & (camera.xyz[:, 1] >= 10.0)
    # as many samples per square metre on both halves (within a cube's rounding at the edges)
    assert abs(first.sum() - second.sum()) <= 0.15 * first.sum()
    # evenly thinned to a fixed count, the sparse half weighs a sixteenth of the dense one
    coarse = SeenParts.of(log)
    cw = coarse.weights()
    cw_first = cw[(coarse.landmark == 7) & (coarse.xyz[:, 1] < 10.0)].sum()
    cw_second = cw[(coarse.landmark == 7) & (coarse.xyz[:, 1] >= 10.0)].sum()
    assert cw_second < 0.1 * cw_first
    # a long-range sensor keeps the shared samples
    assert seen_parts_for(log, _sensor(30.0), coarse) is coarse
    # near: the samples within reach of the poses, the rest dropped, the rows kept
    T = np.eye(4)
    T[:3, 3] = (0.0, 5.0, 0.5)
    near = camera.near(T[None], 3.0)
    assert len(near.xyz) < len(camera.xyz)
    assert np.all(np.abs(near.xyz[:, 1] - 5.0) <= 3.0) and np.all(np.abs(near.xyz[:, 0]) <= 3.0)
    inside = (np.abs(camera.xyz[:, 1] - 5.0) <= 3.0) & (np.abs(camera.xyz[:, 0]) <= 3.0)
    assert len(near.xyz) == inside.sum()
    assert np.array_equal(near.row, camera.row[inside])
