"""How well a map built from keyframe scans agrees with itself: the scan-to-map residual.

Each keyframe's map points (``odom``, metres) are compared with the map points of the sensor's
other keyframes of the same log: a point's residual is its distance to the nearest of them. With
the extrinsic and the trajectory right, the walls seen from one pose lie on the walls seen from the
others and the residual is the scans' noise and the spacing of the sampled points (not zero);
a wrong extrinsic moves each scan with the robot's pose and the residual grows.

What exactly counts (the same points before and after, so the two numbers compare):

- floor points are left out (:func:`floor_mask`, as in the map figure): the floor is seen by every
  keyframe and would measure the scans' height alone, diluting the walls;
- the query points are a seeded subsample (:data:`MAX_QUERY_POINTS_PER_SENSOR`) of the points off
  the floor in both maps;
- a point with no other keyframe's point within :data:`MAX_RESIDUAL_M` in either map (a surface
  seen once, a passer-by) is left out; one with a neighbour in one map only counts as
  :data:`MAX_RESIDUAL_M` in the other (the residual is capped there, never dropped, so a map made
  worse cannot look better by losing its worst points).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from calibtool.result import MapConsistency

FLOOR_BAND_M = 0.15
"""Points less than this above the lowest ones (2nd percentile of z) are the floor."""
MAX_RESIDUAL_M = 0.25
"""Distances are capped here; farther than this in both maps, a point has no counterpart."""
MAX_QUERY_POINTS_PER_SENSOR = 4000
"""Query points per sensor (over all its logs); the cost is mostly the two trees over every point."""
_K_NEAREST = 16


def floor_mask(points_xyz: NDArray[np.floating], band_m: float = FLOOR_BAND_M) -> NDArray[np.bool_]:
    """(N,) True for the points more than ``band_m`` above the lowest ones (the floor's 2nd
    percentile); every point when there are fewer than 100 or that would keep under a tenth."""
    keep = np.ones(len(points_xyz), bool)
    if len(points_xyz) < 100:
        return keep
    z = points_xyz[:, 2]
    above = z > np.percentile(z, 2.0) + band_m
    return above if np.count_nonzero(above) >= 0.1 * len(points_xyz) else keep


def _labels(clouds: Sequence[NDArray[np.floating]]) -> NDArray[np.intp]:
    return np.repeat(np.arange(len(clouds)), [len(c) for c in clouds])


def _nearest_other(
    targets_xyz: NDArray[np.float64],
    target_labels: NDArray[np.intp],
    queries_xyz: NDArray[np.float64],
    query_labels: NDArray[np.intp],
) -> NDArray[np.float64]:
    """(Q,) distance from each query to the nearest target of another label (inf: none within
    :data:`MAX_RESIDUAL_M`). Exact: the k nearest first, a radius search where all k share the
    query's label."""
    from scipy.spatial import cKDTree

    out = np.full(len(queries_xyz), np.inf)
    if len(targets_xyz) == 0 or len(queries_xyz) == 0:
        return out
    tree = cKDTree(targets_xyz, balanced_tree=False, compact_nodes=False)  # built once, queried once
    k = min(_K_NEAREST, len(targets_xyz))
    dist, idx = tree.query(queries_xyz, k=k, distance_upper_bound=MAX_RESIDUAL_M)
    dist, idx = dist.reshape(len(queries_xyz), k), idx.reshape(len(queries_xyz), k)
    found = idx < len(targets_xyz)  # cKDTree marks a missing neighbour with index n
    other = found & (target_labels[np.minimum(idx, len(targets_xyz) - 1)] != query_labels[:, None])
    first = np.argmax(other, axis=1)
    hit = other[np.arange(len(first)), first]
    out[hit] = dist[hit, first[hit]]
    # all k within the bound and of the query's own scan: the nearest other one may lie farther out
    for q in np.flatnonzero(~hit & found[:, -1]):
        near = np.asarray(tree.query_ball_point(queries_xyz[q], MAX_RESIDUAL_M), np.intp)
        near = near[target_labels[near] != query_labels[q]]
        if len(near):
            out[q] = float(np.min(np.linalg.norm(targets_xyz[near] - queries_xyz[q], axis=1)))
    return out


def scan_to_map_residual(
    before: Sequence[Sequence[NDArray[np.floating]]],
    after: Sequence[Sequence[NDArray[np.floating]]],
    seed: int = 0,
) -> MapConsistency:
    """The scan-to-map residual of one sensor before and after calibration (see the module docstring).

    before / after: per log, per keyframe, (n_i, 3) map points in that log's ``odom`` (metres); the
    same keyframes with the same points in both, through different poses and extrinsics.
    """
    if len(before) != len(after) or any(
        len(b) != len(a) or any(len(p) != len(q) for p, q in zip(b, a, strict=True))
        for b, a in zip(before, after, strict=False)
    ):
        raise ValueError("before and after must hold the same keyframes with the same number of points")
    per_log = []
    for b_clouds, a_clouds in zip(before, after, strict=True):
        if len(b_clouds) < 2:
            continue
        labels = _labels(b_clouds)
        B = np.concatenate([np.asarray(c, np.float64) for c in b_clouds]).reshape(-1, 3)
        A = np.concatenate([np.asarray(c, np.float64) for c in a_clouds]).reshape(-1, 3)
        kb, ka = floor_mask(B), floor_mask(A)
        per_log.append((labels, B, A, kb, ka, np.flatnonzero(kb & ka)))
    total = sum(len(c[-1]) for c in per_log)
    rng = np.random.default_rng(seed)
    d_before, d_after = [], []
    for labels, B, A, kb, ka, candidates in per_log:
        n = (
            len(candidates)
            if total <= MAX_QUERY_POINTS_PER_SENSOR
            else round(MAX_QUERY_POINTS_PER_SENSOR * len(candidates) / total)
        )
        q = np.sort(rng.choice(candidates, size=n, replace=False))
        d_before.append(_nearest_other(B[kb], labels[kb], B[q], labels[q]))
        d_after.append(_nearest_other(A[ka], labels[ka], A[q], labels[q]))
    db = np.concatenate(d_before) if d_before else np.zeros(0)
    da = np.concatenate(d_after) if d_after else np.zeros(0)
    counted = np.isfinite(db) | np.isfinite(da)
    db, da = np.minimum(db[counted], MAX_RESIDUAL_M), np.minimum(da[counted], MAX_RESIDUAL_M)
    if not len(db):
        return MapConsistency(np.nan, np.nan, np.nan, np.nan, 0)
    return MapConsistency(
        before_median_m=float(np.median(db)),
        after_median_m=float(np.median(da)),
        before_p90_m=float(np.percentile(db, 90.0)),
        after_p90_m=float(np.percentile(da, 90.0)),
        n_points=len(db),
    )
