"""The scan-to-map residual: exact nearest other keyframe, floor left out, capped, falls with a better map."""

from __future__ import annotations

import numpy as np
import pytest

from calibtool.geometry import T_from_xyz_rpy, transform_points
from calibtool.report.map_consistency import (
    MAX_RESIDUAL_M,
    _nearest_other,
    floor_mask,
    scan_to_map_residual,
)


def _room_scans(rng: np.random.Generator, n_keyframes: int, n_points: int) -> list[np.ndarray]:
    """Keyframe scans of a 6 m x 4 m room (walls 2.5 m high, a floor at z = 0), in odom."""
    scans = []
    for _ in range(n_keyframes):
        side = rng.integers(0, 5, n_points)
        u, v = rng.uniform(0, 1, n_points), rng.uniform(0, 2.5, n_points)
        x = np.where(side == 0, 0.0, np.where(side == 1, 6.0, 6.0 * u))
        y = np.where(side == 2, 0.0, np.where(side == 3, 4.0, 4.0 * u))
        y = np.where(side == 4, 4.0 * rng.uniform(0, 1, n_points), y)
        z = np.where(side == 4, 0.0, v)
        scans.append(np.stack([x, y, z], axis=1) + rng.normal(scale=0.003, size=(n_points, 3)))
    return scans


def _brute_force(targets, target_labels, queries, query_labels) -> np.ndarray:
    d = np.linalg.norm(queries[:, None, :] - targets[None, :, :], axis=2)
    d[query_labels[:, None] == target_labels[None, :]] = np.inf
    best = d.min(axis=1)
    return np.where(best <= MAX_RESIDUAL_M, best, np.inf)


def test_nearest_other_keyframe_is_exact_even_where_a_scan_is_dense() -> None:
    rng = np.random.default_rng(3)
    # keyframe 0: a dense 2 cm patch (its 16 nearest are its own), keyframes 1-2 sparse around it
    dense = rng.uniform(0, 0.02, size=(200, 3))
    sparse = rng.uniform(-0.3, 0.3, size=(60, 3))
    targets = np.concatenate([dense, sparse])
    labels = np.concatenate([np.zeros(200, np.intp), np.repeat([1, 2], 30)])
    q = rng.choice(len(targets), 80, replace=False)
    got = _nearest_other(targets, labels, targets[q], labels[q])
    want = _brute_force(targets, labels, targets[q], labels[q])
    assert np.array_equal(np.isfinite(got), np.isfinite(want))
    assert np.allclose(got[np.isfinite(got)], want[np.isfinite(want)], atol=1e-12)
    assert np.isfinite(got[labels[q] == 0]).all()  # found beyond the 16 nearest, by the radius search


def test_residual_falls_when_the_scans_line_up() -> None:
    rng = np.random.default_rng(11)
    after = _room_scans(rng, 40, 400)
    # before: each keyframe carried by a pose error of its own (a wrong extrinsic seen from a turning robot)
    before = [
        transform_points(
            T_from_xyz_rpy(rng.normal(scale=0.04, size=3), [0.0, 0.0, rng.normal(scale=0.01)]), P
        )
        for P in after
    ]
    m = scan_to_map_residual([before], [after])
    assert m.n_points > 3000
    assert m.after_median_m < 0.03 and m.after_p90_m < 0.06
    assert m.before_median_m > 1.5 * m.after_median_m and m.before_p90_m > 1.5 * m.after_p90_m
    assert scan_to_map_residual([before], [after]) == m  # seeded
    same = scan_to_map_residual([after], [after])
    assert same.before_median_m == same.after_median_m


def test_floor_points_do_not_count() -> None:
    rng = np.random.default_rng(5)
    after = _room_scans(rng, 20, 300)
    # before: only the floor points moved (by a lot); the walls are the same points
    before = [np.where((P[:, 2] < 0.01)[:, None], P + np.array([0.2, 0.1, 0.0]), P) for P in after]
    m = scan_to_map_residual([before], [after])
    assert m.before_median_m == pytest.approx(m.after_median_m) and m.before_p90_m == pytest.approx(
        m.after_p90_m
    )
    P = np.concatenate(after)
    assert not floor_mask(P)[P[:, 2] < 0.01].any() and floor_mask(P)[P[:, 2] > 0.2].all()


def test_a_point_lost_in_one_map_counts_at_the_cap_and_logs_are_kept_apart() -> None:
    a = [np.array([[0.0, 0.0, 1.0]]), np.array([[0.01, 0.0, 1.0]])]
    b = [a[0], a[1] + np.array([1.0, 0.0, 0.0])]  # one metre apart in the before map
    m = scan_to_map_residual([b], [a])
    assert m.n_points == 2
    assert m.after_median_m == pytest.approx(0.01) and m.before_median_m == MAX_RESIDUAL_M
    # the same keyframes as two logs of one keyframe each: no other keyframe to compare with
    split = scan_to_map_residual([[b[0]], [b[1]]], [[a[0]], [a[1]]])
    assert split.n_points == 0 and np.isnan(split.after_median_m)


def test_before_and_after_must_hold_the_same_keyframes() -> None:
    P = np.zeros((5, 3))
    with pytest.raises(ValueError, match="same keyframes"):
        scan_to_map_residual([[P, P]], [[P]])
    with pytest.raises(ValueError, match="same keyframes"):
        scan_to_map_residual([[P, P]], [[P, P[:3]]])
