"""The front end chained on one synthetic LiDAR log: KISS-ICP, keyframes, deskewed planes, floor,
initialization from a 20 cm / 10 degree wrong nominal, and the classic baseline for comparison."""

from __future__ import annotations

import numpy as np

from calibtool.frontend.floor import find_floor_in_sensor
from calibtool.frontend.handeye import ParamStatus, init_extrinsic, opencv_hand_eye
from calibtool.frontend.keyframes import select_keyframes
from calibtool.frontend.kiss import run_sensor_odometry, wheel_motion_predictor
from calibtool.frontend.motion import make_motion_pairs, pose_interpolator
from calibtool.frontend.planes import deskew_points, extract_planes
from calibtool.frontend.settings import FrontendConfig
from calibtool.geometry import T_from_xyz_rpy, interpolate_T, pose_error
from calibtool.model import PointCloud

from .synthetic import box_room, cast_rays, integrate_unicycle, lidar_dirs

FRAME_NS = 100_000_000
ROOM = box_room(half_x=6.0, half_y=5.0)
BOXES = np.array(
    [[4.5, 3.5, 0, 5.5, 4.5, 1.0], [-5.5, -4.5, 0, -4.8, -3.8, 2.0], [4.0, -4.6, 0, 5.5, -4.0, 0.8]]
)
X_TRUE = T_from_xyz_rpy([0.25, -0.05, 0.7], [0.01, -0.015, 0.05])
X_NOMINAL = X_TRUE @ T_from_xyz_rpy([0.12, -0.1, 0.1], np.radians([5.0, -5.0, 7.0]))


def _path() -> np.ndarray:
    """24 s: straight, spin, arcs of both signs, straight; (N, 4, 4) base poses at 10 Hz."""
    segments = [(0.3, 0.0, 3.0), (0.0, 0.8, 5.0), (0.3, 0.4, 6.0), (0.25, -0.5, 6.0), (0.3, 0.0, 4.0)]
    v = np.concatenate([np.full(round(s * 10), a) for a, _, s in segments])
    w = np.concatenate([np.full(round(s * 10), b) for _, b, s in segments])
    path = integrate_unicycle(v, w, 0.1)
    path[:, :2, 3] -= [1.5, 0.5]
    return path


def _log(path: np.ndarray, rng: np.random.Generator) -> list[PointCloud]:
    """Sweeps taken while moving (per-point time), 16 beams, 0.8 degree azimuth steps, 1 cm noise."""
    stamps = np.arange(len(path)) * FRAME_NS
    clouds = []
    for k in range(len(path) - 1):
        dirs, phase = lidar_dirs(az_step_deg=0.8)
        dirs = dirs + rng.normal(0, 0.002, dirs.shape)
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        point_ns = stamps[k] + (phase * FRAME_NS).astype(np.int64)
        pts, _ = cast_rays(ROOM, interpolate_T(stamps, path, point_ns) @ X_TRUE, dirs, 30.0, BOXES)
        pts = pts * (1.0 + rng.normal(0, 0.01, (len(pts), 1)) / np.linalg.norm(pts, axis=1, keepdims=True))
        clouds.append(
            PointCloud(
                "/points",
                "lidar",
                int(stamps[k]),
                pts.astype(np.float32),
                point_ns,
                None,
                1,
                len(pts),
                len(pts),
            )
        )
    return clouds


def test_front_end_initializes_a_lidar_from_a_poor_guess() -> None:
    cfg = FrontendConfig()
    path = _path()
    clouds = _log(path, np.random.default_rng(0))
    odom = pose_interpolator(np.arange(len(path)) * FRAME_NS, path, "wheel odometry")
    traj = run_sensor_odometry(clouds, "lidar", cfg, predict_motion=wheel_motion_predictor(odom, X_NOMINAL))
    hs = cfg.handeye
    pairs = make_motion_pairs(
        traj.stamps_ns, odom(traj.stamps_ns), traj.T_first_sensor, hs.pair_baseline_s, hs.pair_stride_s
    )
    keys = select_keyframes(np.array([c.stamp_ns for c in clouds]), odom, cfg.keyframes)
    sweep_motion = traj.pose_function()
    planes = []
    for k in keys[1::4]:  # the first sweep starts before the first pose
        c = clouds[k]
        pts = deskew_points(c.points_xyz, c.point_stamps_ns, sweep_motion, c.stamp_ns)
        planes += extract_planes(pts, "lidar", c.stamp_ns, cfg.planes.lidar)
    floor = find_floor_in_sensor(planes, X_NOMINAL, cfg.floor)
    assert floor is not None and floor.n_frames == len(keys[1::4])

    init = init_extrinsic(pairs, hs, floor, cfg.floor.z_m, X_NOMINAL)
    dt, dr = pose_error(init.T_base_sensor, X_TRUE)
    assert pose_error(X_NOMINAL, X_TRUE)[0] > 0.18  # the nominal is 18 cm / 10 degrees off
    assert dt < 0.015 and np.degrees(dr) < 0.5  # measured 7 mm / 0.16 degree (KISS-ICP's scale bias)
    assert abs(init.T_base_sensor[2, 3] - X_TRUE[2, 3]) < 0.002  # z from the floor
    assert all(s is ParamStatus.OBSERVABLE for s in init.status.values())
    baseline = opencv_hand_eye(pairs.T_base_pairs, pairs.T_sensor_pairs, "tsai")
    assert baseline.failure is not None or pose_error(baseline.T_base_sensor, X_TRUE)[0] > 10 * dt
