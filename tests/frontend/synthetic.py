"""Synthetic clouds and motions for the front-end tests (numpy only, no simulator).

The world is a box room: floor z = 0, ceiling z = height, walls at x = +-half_x and y = +-half_y.
Rooms are described by planes ``n . p + d = 0`` with inward normals (inside: ``n . p + d > 0``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calibtool.geometry import T_from_xyz_rpy, inv_T, transform_points

# Optical frame (z forward, x right, y down) expressed in a body frame (x forward, y left, z up).
R_BODY_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def box_room(half_x: float = 5.0, half_y: float = 4.0, height: float = 3.0) -> NDArray[np.float64]:
    """(6, 4) inward planes [nx, ny, nz, d]: floor, ceiling, +x, -x, +y, -y walls."""
    return np.array(
        [
            [0, 0, 1, 0.0],
            [0, 0, -1, height],
            [-1, 0, 0, half_x],
            [1, 0, 0, half_x],
            [0, -1, 0, half_y],
            [0, 1, 0, half_y],
        ],
        float,
    )


# Axis-aligned boxes standing in the room (furniture, pillars): rows [xmin, ymin, zmin, xmax, ymax, zmax].
FURNITURE = np.array(
    [
        [2.0, 1.5, 0.0, 2.6, 2.3, 1.2],
        [-3.5, -3.0, 0.0, -2.9, -2.4, 3.0],
        [1.0, -3.6, 0.0, 3.0, -3.0, 0.8],
        [-4.6, 2.0, 0.0, -3.8, 3.2, 1.8],
    ]
)


def _box_hits(o: NDArray, d: NDArray, boxes: NDArray) -> NDArray:
    """(K, B) entry distances of rays (K, 3) from outside into boxes (B, 6); inf when missed."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (boxes[None, :, :3] - o[:, None]) * inv[:, None]
        t2 = (boxes[None, :, 3:] - o[:, None]) * inv[:, None]
    t_near = np.nanmax(np.minimum(t1, t2), axis=2)
    t_far = np.nanmin(np.maximum(t1, t2), axis=2)
    return np.where((t_near <= t_far) & (t_near > 0), t_near, np.inf)


def cast_rays(
    planes_world: NDArray,
    T_world_sensor: NDArray,
    dirs_sensor: NDArray,
    max_range_m: float,
    boxes: NDArray | None = None,
) -> tuple[NDArray, NDArray]:
    """Ray-cast unit directions (K, 3) from a sensor inside a convex room with optional boxes in it.

    T_world_sensor: (4, 4) or (K, 4, 4) (one pose per ray). Returns (points in the sensor frame (K', 3),
    index of the room plane hit (K',), -1 for a box); rays beyond max range are dropped.
    """
    T = np.broadcast_to(T_world_sensor, (len(dirs_sensor), 4, 4))
    o = T[:, :3, 3]
    d = np.einsum("kab,kb->ka", T[:, :3, :3], dirs_sensor)
    n, c = planes_world[:, :3], planes_world[:, 3]
    num = -(o @ n.T + c)  # (K, P) negative inside
    den = d @ n.T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(den < -1e-12, num / den, np.inf)
    hit = np.argmin(t, axis=1)
    rng = t[np.arange(len(t)), hit]
    if boxes is not None and len(boxes):
        t_box = _box_hits(o, d, boxes).min(axis=1)
        hit = np.where(t_box < rng, -1, hit)
        rng = np.minimum(rng, t_box)
    keep = np.isfinite(rng) & (rng < max_range_m)
    return dirs_sensor[keep] * rng[keep, None], hit[keep]


def lidar_dirs(n_beams: int = 16, fov_deg: float = 30.0, az_step_deg: float = 0.4) -> tuple[NDArray, NDArray]:
    """Unit ray directions (K, 3) of a spinning LiDAR (x forward, z up), sweep phase (K,) in [0, 1)."""
    elev = np.radians(np.linspace(-fov_deg / 2, fov_deg / 2, n_beams))
    az = np.radians(np.arange(0.0, 360.0, az_step_deg))
    A, E = np.meshgrid(az, elev, indexing="ij")
    dirs = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1).reshape(-1, 3)
    return dirs, (A / (2 * np.pi)).reshape(-1)


def depth_dirs(width: int = 80, height: int = 60, hfov_deg: float = 62.0, vfov_deg: float = 48.0) -> NDArray:
    """Unit ray directions (K, 3) of a pinhole depth camera in its optical frame (z forward)."""
    u = np.tan(np.radians(hfov_deg / 2)) * np.linspace(-1, 1, width)
    v = np.tan(np.radians(vfov_deg / 2)) * np.linspace(-1, 1, height)
    U, V = np.meshgrid(u, v)
    d = np.stack([U, V, np.ones_like(U)], axis=-1).reshape(-1, 3)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def noisy_scan(
    planes_world: NDArray,
    T_world_sensor: NDArray,
    dirs: NDArray,
    rng: np.random.Generator,
    noise_m: float,
    max_range_m: float = 30.0,
    boxes: NDArray | None = None,
) -> tuple[NDArray, NDArray]:
    """Ray-cast with Gaussian range noise. Returns (points (K, 3) sensor frame, plane index (K,))."""
    pts, hit = cast_rays(planes_world, T_world_sensor, dirs, max_range_m, boxes)
    r = np.linalg.norm(pts, axis=1, keepdims=True)
    pts = pts * (1.0 + rng.normal(0.0, noise_m, (len(pts), 1)) / r)
    return pts, hit


def plane_in_sensor(plane_world: NDArray, T_world_sensor: NDArray) -> NDArray:
    """World plane (4,) expressed in the sensor frame, signed so that d >= 0."""
    n_w, d_w = plane_world[:3], plane_world[3]
    R, t = T_world_sensor[:3, :3], T_world_sensor[:3, 3]
    n_s = R.T @ n_w
    d_s = d_w + n_w @ t
    out = np.r_[n_s, d_s]
    return out if d_s >= 0 else -out


def planar_pose(x: float, y: float, yaw: float) -> NDArray:
    """(4, 4) base pose on the floor."""
    return T_from_xyz_rpy([x, y, 0.0], [0.0, 0.0, yaw])


def integrate_unicycle(v_mps: NDArray, w_radps: NDArray, dt_s: float) -> NDArray:
    """(N + 1, 4, 4) planar poses from speed and turn-rate commands (N,) held for dt_s each."""
    x = y = th = 0.0
    out = [planar_pose(0, 0, 0)]
    for v, w in zip(v_mps, w_radps, strict=True):
        th_mid = th + 0.5 * w * dt_s
        x += v * dt_s * np.cos(th_mid)
        y += v * dt_s * np.sin(th_mid)
        th += w * dt_s
        out.append(planar_pose(x, y, th))
    return np.stack(out)


def rich_planar_path(dt_s: float = 0.1) -> NDArray:
    """Straight segments, spins in place and arcs of both signs: (N, 4, 4) base poses, ~60 s."""
    segments = [
        (0.3, 0.0, 4.0),
        (0.0, 0.8, 4.0),
        (0.3, 0.4, 6.0),
        (0.3, 0.0, 3.0),
        (0.0, -0.8, 4.0),
        (0.25, -0.5, 8.0),
        (0.3, 0.3, 8.0),
        (-0.2, 0.0, 3.0),
        (0.2, 0.6, 8.0),
        (0.0, 1.0, 6.0),
        (0.3, -0.3, 6.0),
    ]
    v = np.concatenate([np.full(round(s / dt_s), a) for a, _, s in segments])
    w = np.concatenate([np.full(round(s / dt_s), b) for _, b, s in segments])
    return integrate_unicycle(v, w, dt_s)


def straight_path(dt_s: float = 0.1, seconds: float = 30.0) -> NDArray:
    """Back and forth along x: (N, 4, 4) base poses."""
    n = round(seconds / dt_s)
    v = np.where((np.arange(n) // int(5.0 / dt_s)) % 2 == 0, 0.3, -0.3)
    return integrate_unicycle(v, np.zeros(n), dt_s)


def perturb_poses(Ts: NDArray, rng: np.random.Generator, sigma_m: float, sigma_rad: float) -> NDArray:
    """Poses (N, 4, 4) with independent noise right-multiplied (small-angle approximation)."""
    from scipy.spatial.transform import Rotation

    out = Ts.copy()
    dR = Rotation.from_rotvec(rng.normal(0, sigma_rad, (len(Ts), 3))).as_matrix()
    out[:, :3, :3] = Ts[:, :3, :3] @ dR
    out[:, :3, 3] += rng.normal(0, sigma_m, (len(Ts), 3))
    return out


def sensor_trajectory(T_world_base: NDArray, T_base_sensor: NDArray) -> NDArray:
    """(N, 4, 4) sensor poses relative to the sensor's first pose."""
    Ts = T_world_base @ T_base_sensor
    return inv_T(Ts[0])[None] @ Ts


__all__ = [
    "FURNITURE",
    "R_BODY_OPTICAL",
    "box_room",
    "cast_rays",
    "depth_dirs",
    "lidar_dirs",
    "noisy_scan",
    "perturb_poses",
    "planar_pose",
    "plane_in_sensor",
    "rich_planar_path",
    "sensor_trajectory",
    "straight_path",
    "transform_points",
]
