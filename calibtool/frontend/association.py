"""Plane landmark association across keyframes and sensors (the E-step of the EM loop).

Each observation is mapped to the world frame with its ``T_world_sensor`` (current base pose and
extrinsic estimates) and compared, cloud by cloud in time order, with the landmarks found so far:

- normals within ``angle_gate_rad``;
- each plane's centroid within ``distance_gate_m`` of the other plane;
- in-plane centroid distance at most the two largest half widths plus ``overlap_margin_m``, so
  disjoint coplanar patches far apart stay apart;
- a Mahalanobis test on (normal angle, centroid distance) with the plane covariances plus an
  allowance for the pose error (``pose_sigma_rot_rad`` with the centroid's range as lever arm,
  ``pose_sigma_trans_m``); matching a landmark that no observation of the same sensor is in yet,
  the rotation errors of both extrinsics are allowed for too (``extrinsic_sigma_rot_rad`` each,
  the angle gate widened by three times their combination): two sensors whose guesses are a
  few degrees off in opposite directions still share a wall;
- one observation per cloud per landmark.

The reference of a landmark is its latest observation (``match_to="recent"``: planar odometry drift
over a log can exceed the gates, while between consecutive sightings it is small) or the fusion of
all its observations (``"fused"``, for re-association under an optimized trajectory). Landmark
normals keep the orientation they are observed with (towards the sensors), so ``d`` of a world-frame
landmark may be negative. The floor is recognized with :mod:`calibtool.frontend.floor`; all floor
observations are grouped into one landmark, which planar odometry drift cannot move.

The result depends only on the inputs (ordering by stamp, sensor name, size and index).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibtool.errors import FrontendError
from calibtool.frontend.floor import floor_candidates
from calibtool.frontend.planes import transform_plane
from calibtool.frontend.settings import AssociationSettings, FloorSettings
from calibtool.model import PlaneObs


@dataclass(frozen=True)
class WorldPlanes:
    """Observations in the world frame. coeffs (M, 4), centroid_xyz (M, 3), var_normal_rad2 (M,)
    (per tangent axis), var_dist_m2 (M,) of the centroid's distance, half_width_m (M,) largest,
    range_m (M,) sensor to centroid, weight (M,) inlier counts."""

    coeffs: NDArray[np.float64]
    centroid_xyz: NDArray[np.float64]
    var_normal_rad2: NDArray[np.float64]
    var_dist_m2: NDArray[np.float64]
    half_width_m: NDArray[np.float64]
    range_m: NDArray[np.float64]
    weight: NDArray[np.float64]
    sensor: tuple[str, ...] = ()


def planes_in_world(observations: Sequence[PlaneObs], T_world_sensor: ArrayLike) -> WorldPlanes:
    """Map (M,) observations with their (M, 4, 4) sensor poses into the world frame."""
    T = np.asarray(T_world_sensor, float).reshape(-1, 4, 4)
    if len(T) != len(observations):
        raise FrontendError(
            f"association needs one T_world_sensor per observation, got {len(T)} for {len(observations)}"
        )
    coeffs = np.stack([transform_plane(o.coeffs, Ti) for o, Ti in zip(observations, T, strict=True)])
    c_s = np.stack([o.centroid_xyz for o in observations])
    c_w = np.einsum("mab,mb->ma", T[:, :3, :3], c_s) + T[:, :3, 3]
    var_n = np.array([np.trace(o.covariance[:3, :3]) / 2.0 for o in observations])
    h = np.c_[c_s, np.ones(len(c_s))]
    var_d = np.einsum("ma,mab,mb->m", h, np.stack([o.covariance for o in observations]), h)
    return WorldPlanes(
        coeffs=coeffs,
        centroid_xyz=c_w,
        var_normal_rad2=var_n,
        var_dist_m2=np.maximum(var_d, 0.0),
        half_width_m=np.array([float(o.extent_m[0]) for o in observations]),
        range_m=np.linalg.norm(c_s, axis=1),
        weight=np.array([float(o.n_inliers) for o in observations]),
        sensor=tuple(o.sensor for o in observations),
    )


@dataclass
class _Landmarks:
    """Growing set of landmark references (one row per landmark) and their members."""

    wp: WorldPlanes
    settings: AssociationSettings
    members: list[list[int]] = field(default_factory=list)
    ref: list[NDArray[np.float64]] = field(default_factory=list)  # rows [n(3), d, c(3), w, var_n, var_d]
    sensors: list[set[str]] = field(default_factory=list)  # the sensors each landmark's members come from

    def add(self, i: int) -> None:
        self.members.append([i])
        self.ref.append(self._row_of([i]))
        self.sensors.append({self.wp.sensor[i]} if self.wp.sensor else set())

    def extend(self, lm: int, i: int) -> None:
        self.members[lm].append(i)
        if self.wp.sensor:
            self.sensors[lm].add(self.wp.sensor[i])
        rows = [i] if self.settings.match_to == "recent" else self.members[lm]
        self.ref[lm] = self._row_of(rows)

    def _row_of(self, rows: list[int]) -> NDArray[np.float64]:
        wp, idx = self.wp, np.asarray(rows)
        w = wp.weight[idx] / wp.weight[idx].sum()
        n = w @ wp.coeffs[idx, :3]
        n /= np.linalg.norm(n)
        c = w @ wp.centroid_xyz[idx]
        spread = np.linalg.norm(wp.centroid_xyz[idx] - c, axis=1) + wp.half_width_m[idx]
        k = float(len(idx))
        var_n, var_d = wp.var_normal_rad2[idx].mean() / k, wp.var_dist_m2[idx].mean() / k
        return np.r_[n, -n @ c, c, spread.max(), var_n, var_d]


def _gate_scores(lms: _Landmarks, R: NDArray[np.float64], i: int) -> NDArray[np.float64]:
    """(L,) squared Mahalanobis distance of observation i to each landmark; inf where a gate fails.

    R: (L, 10) the landmarks' reference rows (``np.stack(lms.ref)``).
    """
    s, wp = lms.settings, lms.wp
    n_o, c_o = wp.coeffs[i, :3], wp.centroid_xyz[i]
    cos = np.clip(R[:, :3] @ n_o, -1.0, 1.0)
    angle = np.arccos(cos)
    dist_o = np.abs(R[:, :3] @ c_o + R[:, 3])
    dist_r = np.abs(R[:, 4:7] @ n_o + wp.coeffs[i, 3])
    dist = np.maximum(dist_o, dist_r)
    dc = c_o - R[:, 4:7]
    in_plane = np.linalg.norm(dc - (dc @ n_o)[:, None] * n_o, axis=1)
    # a landmark none of whose members this observation's sensor saw: both extrinsics' rotation
    # errors come in (the first association runs on the guesses)
    other = np.array([bool(wp.sensor) and wp.sensor[i] not in seen for seen in lms.sensors], bool)
    var_rot = s.pose_sigma_rot_rad**2 + np.where(other, 2.0 * s.extrinsic_sigma_rot_rad**2, 0.0)
    var_a = wp.var_normal_rad2[i] + R[:, 8] + var_rot
    var_d = wp.var_dist_m2[i] + R[:, 9] + s.pose_sigma_trans_m**2 + var_rot * wp.range_m[i] ** 2
    m2 = angle**2 / var_a + dist**2 / var_d
    gate = s.angle_gate_rad + np.where(other, 3.0 * np.sqrt(2.0) * s.extrinsic_sigma_rot_rad, 0.0)
    ok = (
        (angle <= gate)
        & (dist <= s.distance_gate_m)
        & (in_plane <= wp.half_width_m[i] + R[:, 7] + s.overlap_margin_m)
        & (m2 <= s.mahalanobis_gate)
    )
    return np.where(ok, m2, np.inf)


def _assign_cloud(lms: _Landmarks, cloud: list[int]) -> None:
    """Assign one cloud's observations: best pairs first, each landmark at most once per cloud."""
    if lms.ref:
        R = np.stack(lms.ref)
        scores = np.stack([_gate_scores(lms, R, i) for i in cloud])  # (m, L)
        pairs = np.argwhere(np.isfinite(scores))
        order = np.lexsort((pairs[:, 1], pairs[:, 0], scores[pairs[:, 0], pairs[:, 1]]))
        used_obs: set[int] = set()
        used_lm: set[int] = set()
        for r, lm in pairs[order]:
            if r in used_obs or lm in used_lm:
                continue
            used_obs.add(int(r))
            used_lm.add(int(lm))
            lms.extend(int(lm), cloud[int(r)])
        rest = [i for r, i in enumerate(cloud) if r not in used_obs]
    else:
        rest = list(cloud)
    for i in rest:
        lms.add(i)


def _canonical_key(o: PlaneObs, i: int) -> tuple:
    """Sort key of an observation independent of its position in the input (the index breaks
    only exact duplicates)."""
    return (o.stamp_ns, o.sensor, -o.n_inliers, *np.round(o.coeffs, 12).tolist(), i)


def _clouds_in_order(observations: Sequence[PlaneObs]) -> list[list[int]]:
    """Observation indices grouped per cloud (sensor, stamp), clouds by time then sensor name."""
    order = sorted(range(len(observations)), key=lambda i: _canonical_key(observations[i], i))
    clouds: list[list[int]] = []
    last = None
    for i in order:
        key = (observations[i].stamp_ns, observations[i].sensor)
        if key != last:
            clouds.append([])
            last = key
        clouds[-1].append(i)
    return clouds


@dataclass(frozen=True)
class PlaneAssociation:
    """Landmarks found among M observations.

    landmark_ids: (M,) int64 landmark of each observation, -1 when it joined none kept.
    landmarks_world: (L, 4) fused world-frame coefficients (normal as observed, unit; d any sign).
    n_observations: (L,) observations per landmark. floor_landmark: index of the floor or -1.
    """

    landmark_ids: NDArray[np.int64]
    landmarks_world: NDArray[np.float64]
    n_observations: NDArray[np.int64]
    floor_landmark: int

    def apply(self, observations: Sequence[PlaneObs]) -> list[PlaneObs]:
        """The observations with their ``landmark`` field set."""
        return [replace(o, landmark=int(k)) for o, k in zip(observations, self.landmark_ids, strict=True)]


def _fused(wp: WorldPlanes, members: list[int]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Inlier-weighted fusion of member planes: (coeffs (4,): mean normal, plane through the mean
    centroid; that centroid (3,))."""
    idx = np.asarray(members)
    w = wp.weight[idx] / wp.weight[idx].sum()
    n = w @ wp.coeffs[idx, :3]
    n /= np.linalg.norm(n)
    c = w @ wp.centroid_xyz[idx]
    return np.r_[n, -n @ c], c


def _floor_groups(
    wp: WorldPlanes, groups: list[list[int]], floor: FloorSettings, distance_gate_m: float
) -> tuple[list[list[int]], int]:
    """Merge every floor-like group into the best-supported one; (groups, floor group index or -1)."""
    fused = [_fused(wp, g) for g in groups]
    coeffs, z = np.stack([f[0] for f in fused]), np.array([f[1][2] for f in fused])
    cand = np.flatnonzero(floor_candidates(coeffs, floor, np.stack([f[1] for f in fused])))
    if len(cand) == 0:
        return groups, -1
    support = np.array([wp.weight[groups[k]].sum() for k in cand])
    main = int(cand[np.argmax(support)])
    merge = [int(k) for k in cand if abs(z[k] - z[main]) <= distance_gate_m]
    merged = sorted(i for k in merge for i in groups[k])
    out = [g for k, g in enumerate(groups) if k not in merge or k == main]
    main_new = [k for k in range(len(groups)) if k not in merge or k == main].index(main)
    out[main_new] = merged
    return out, main_new


def associate_planes(
    observations: Sequence[PlaneObs],
    T_world_sensor: ArrayLike,
    settings: AssociationSettings,
    floor: FloorSettings,
) -> PlaneAssociation:
    """Group plane observations into landmarks (see the module docstring).

    observations: (M,) PlaneObs in their sensor frames; T_world_sensor: (M, 4, 4) the pose of each
    one's sensor at its stamp under the current estimates. Landmarks with fewer than
    ``min_observations`` members (the floor excepted) are dropped: their observations get -1.
    Landmarks are numbered by their first observation in time.
    """
    M = len(observations)
    if M == 0:
        return PlaneAssociation(np.zeros(0, np.int64), np.zeros((0, 4)), np.zeros(0, np.int64), -1)
    wp = planes_in_world(observations, T_world_sensor)
    lms = _Landmarks(wp, settings)
    for cloud in _clouds_in_order(observations):
        _assign_cloud(lms, cloud)
    groups, floor_k = _floor_groups(wp, lms.members, floor, settings.distance_gate_m)
    keep = [k for k, g in enumerate(groups) if len(g) >= settings.min_observations or k == floor_k]
    first = {k: min(_canonical_key(observations[i], i) for i in groups[k]) for k in keep}
    keep.sort(key=lambda k: first[k])
    ids = np.full(M, -1, np.int64)
    for new, k in enumerate(keep):
        ids[groups[k]] = new
    return PlaneAssociation(
        landmark_ids=ids,
        landmarks_world=np.stack([_fused(wp, groups[k])[0] for k in keep]) if keep else np.zeros((0, 4)),
        n_observations=np.array([len(groups[k]) for k in keep], np.int64),
        floor_landmark=keep.index(floor_k) if floor_k in keep else -1,
    )
