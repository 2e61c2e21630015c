"""Recognizing the floor among plane observations.

Frames: the world frame is the wheel-odometry frame, in which the base moves in its z = 0 plane, so
the floor lies at ``z = FloorSettings.z_base_m`` there as in the base frame. Planar odometry drift
(x, y, heading) does not move the floor, so floor observations can be grouped across a whole log.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibtool.frontend.planes import transform_plane
from calibtool.frontend.settings import FloorSettings
from calibtool.model import PlaneObs


def floor_candidates(
    coeffs_base: ArrayLike, floor: FloorSettings, centroids_xyz: ArrayLike | None = None
) -> NDArray[np.bool_]:
    """(K,) which planes (K, 4), given in the base (or world) frame, can be the floor.

    The normal must point up within ``angle_gate_rad`` (observed planes face their sensor, and the
    sensor is above the floor) and the plane's height within ``height_gate_m`` of ``z_base_m``: the
    height of its centroid (K, 3) when given (use it far from the origin, where a tilt matters), else
    where the plane crosses the z axis.
    """
    q = np.asarray(coeffs_base, float).reshape(-1, 4)
    up = q[:, 2] >= np.cos(floor.angle_gate_rad)
    if centroids_xyz is not None:
        z = np.asarray(centroids_xyz, float).reshape(-1, 3)[:, 2]
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(up, -q[:, 3] / q[:, 2], np.inf)
    return up & (np.abs(z - floor.z_m) <= floor.height_gate_m)


@dataclass(frozen=True)
class SensorFloor:
    """The floor as one sensor sees it, pooled over frames.

    coeffs_sensor: (4,) median plane in the sensor frame (normal up, towards the sensor; d = the
    sensor's height above the floor, metres). n_frames: frames contributing. spread_rad, spread_m:
    median absolute deviation of the per-frame normals (angle) and offsets.
    """

    coeffs_sensor: NDArray[np.float64]
    n_frames: int
    spread_rad: float
    spread_m: float


def find_floor_in_sensor(
    planes: Sequence[PlaneObs], T_base_sensor_nominal: ArrayLike, floor: FloorSettings
) -> SensorFloor | None:
    """The floor in one sensor's frame from its plane observations, using a rough extrinsic.

    Per frame (stamp), the largest plane passing :func:`floor_candidates` through
    ``T_base_sensor_nominal`` is taken; the per-frame planes are pooled by component-wise median.
    None when no frame shows a floor.
    """
    if not planes:
        return None
    X = np.asarray(T_base_sensor_nominal, float)
    coeffs = np.stack([p.coeffs for p in planes])
    ok = floor_candidates(np.stack([transform_plane(q, X) for q in coeffs]), floor)
    best: dict[int, int] = {}
    for i in np.flatnonzero(ok).tolist():
        s = planes[i].stamp_ns
        if s not in best or planes[i].n_inliers > planes[best[s]].n_inliers:
            best[s] = i
    if not best:
        return None
    Q = coeffs[sorted(best.values())]
    n = np.median(Q[:, :3], axis=0)
    n /= np.linalg.norm(n)
    d = float(np.median(Q[:, 3]))
    ang = np.arccos(np.clip(Q[:, :3] @ n, -1.0, 1.0))
    return SensorFloor(np.r_[n, d], len(Q), float(np.median(ang)), float(np.median(np.abs(Q[:, 3] - d))))
