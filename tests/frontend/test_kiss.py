"""KISS-ICP adapter on a synthetic LiDAR in a furnished box room."""

from __future__ import annotations

import numpy as np
import pytest

from calibtool.errors import FrontendError
from calibtool.frontend.kiss import (
    kiss_config,
    normalized_point_times,
    run_sensor_odometry,
    wheel_motion_predictor,
)
from calibtool.frontend.motion import pose_interpolator, relative_motions
from calibtool.frontend.settings import FrontendConfig, KissByType, KissSettings
from calibtool.geometry import T_from_xyz_rpy, interpolate_T, pose_error, rotation_angle_rad
from calibtool.model import PointCloud

from .synthetic import FURNITURE, box_room, cast_rays, lidar_dirs, planar_pose, sensor_trajectory

ROOM = box_room()
X_LIDAR = T_from_xyz_rpy([0.2, 0.0, 0.8], [0.0, 0.0, 0.0])
FRAME_NS = 100_000_000


def _base_path(n: int, yaw_step_rad: float) -> np.ndarray:
    """(n, 4, 4) base poses moving 5 cm and turning ``yaw_step_rad`` per 0.1 s frame."""
    return np.stack([planar_pose(-2.0 + 0.05 * k, 0.3 + 0.01 * k, yaw_step_rad * k) for k in range(n)])


def _sweeps(T_world_base: np.ndarray, seed: int, skewed: bool) -> list[PointCloud]:
    """One LiDAR sweep per base pose; skewed sweeps are taken while moving to the next pose."""
    rng = np.random.default_rng(seed)
    stamps = np.arange(len(T_world_base)) * FRAME_NS
    clouds = []
    for k in range(len(T_world_base) - 1):
        dirs, phase = lidar_dirs()
        dirs = dirs + rng.normal(0, 0.002, dirs.shape)  # beam jitter: rings differ between sweeps
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        point_ns = stamps[k] + (phase * FRAME_NS).astype(np.int64)
        T = interpolate_T(stamps, T_world_base, point_ns) @ X_LIDAR if skewed else T_world_base[k] @ X_LIDAR
        pts, _ = cast_rays(ROOM, T, dirs, 30.0, FURNITURE)
        pts = pts * (1.0 + rng.normal(0, 0.01, (len(pts), 1)) / np.linalg.norm(pts, axis=1, keepdims=True))
        clouds.append(
            PointCloud(
                topic="/points",
                frame_id="lidar",
                stamp_ns=int(stamps[k]),
                points_xyz=pts.astype(np.float32),
                point_stamps_ns=point_ns if skewed else None,
                intensity=None,
                height=1,
                width=len(pts),
                n_raw=len(pts),
            )
        )
    return clouds


def _errors(traj, T_world_base: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    """(per-frame motion errors m (N-1,), end-to-end translation error m, rotation error rad, and
    its heading part rad: the sensor's z is the base's)."""
    stamps = np.arange(len(T_world_base)) * FRAME_NS
    truth = sensor_trajectory(interpolate_T(stamps, T_world_base, traj.stamps_ns), X_LIDAR)
    T = traj.T_first_sensor
    rel_est = relative_motions(T[:-1], T[1:])
    rel_true = relative_motions(truth[:-1], truth[1:])
    step = np.linalg.norm(rel_est[:, :3, 3] - rel_true[:, :3, 3], axis=1)
    dt, dr = pose_error(T[-1], truth[-1])
    E = np.linalg.inv(truth[-1]) @ T[-1]
    return step, dt, dr, float(np.arctan2(E[1, 0], E[0, 0]))


def test_recovers_motion_of_a_sweep_sequence() -> None:
    path = _base_path(21, 0.02)
    traj = run_sensor_odometry(_sweeps(path, 0, skewed=False), "lidar", FrontendConfig())
    assert len(traj) == 20 and traj.skipped_stamps_ns.size == 0
    assert np.array_equal(traj.stamps_ns, np.arange(20) * FRAME_NS)
    assert np.allclose(traj.T_first_sensor[0], np.eye(4))
    step, dt, dr, _ = _errors(traj, path)
    assert np.median(step) < 0.008  # 5 cm steps
    assert dt < 0.03 and np.degrees(dr) < 0.6  # 1 m travelled and 22 degrees turned
    assert np.all(traj.n_points > 300) and np.all(traj.register_time_s > 0)


def test_deskew_uses_point_times_and_stamps_the_sweep_end() -> None:
    path = _base_path(21, 0.06)  # 0.6 rad/s: a sweep smears by 3.4 degrees
    clouds = _sweeps(path, 1, skewed=True)
    deskewed = run_sensor_odometry(clouds, "lidar", FrontendConfig())
    assert np.array_equal(deskewed.stamps_ns, [int(c.point_stamps_ns.max()) for c in clouds])
    raw_cfg = FrontendConfig(kiss=KissByType(lidar=KissSettings(deskew=False)))
    raw = run_sensor_odometry(clouds, "lidar", raw_cfg)
    assert np.array_equal(raw.stamps_ns, [c.stamp_ns for c in clouds])
    _, _, dr_deskewed, yaw_deskewed = _errors(deskewed, path)
    _, _, _, yaw_raw = _errors(raw, path)
    assert abs(yaw_deskewed) < 0.5 * abs(yaw_raw)
    assert np.degrees(dr_deskewed) < 0.6


def test_seeding_with_wheel_odometry() -> None:
    path = _base_path(21, 0.06)
    clouds = _sweeps(path, 2, skewed=True)
    stamps = np.arange(len(path)) * FRAME_NS
    nominal = T_from_xyz_rpy([0.25, 0.03, 0.75], [0.0, 0.0, 0.05])  # a rough extrinsic is enough
    predict = wheel_motion_predictor(pose_interpolator(stamps, path, "wheel odometry"), nominal)
    traj = run_sensor_odometry(clouds, "lidar", FrontendConfig(), predict_motion=predict)
    step, dt, dr, _ = _errors(traj, path)
    assert np.median(step) < 0.008 and dt < 0.03 and np.degrees(dr) < 0.6


def test_a_badly_wrong_guess_degrades_seeded_lidar_odometry() -> None:
    """The prediction goes through the extrinsic guess and kiss-icp deskews with it: a guess 10 deg
    off smears the sweeps of a fast turn. Why ``solve`` measures such a sensor again from its first
    solution (``frontend.reseed``)."""
    path = _base_path(21, 0.1)
    clouds = _sweeps(path, 3, skewed=True)
    stamps = np.arange(len(path)) * FRAME_NS
    wrong = X_LIDAR @ T_from_xyz_rpy([0.1, -0.1, 0.05], np.radians([10.0, -6.0, 4.0]))
    predict = wheel_motion_predictor(pose_interpolator(stamps, path, "wheel odometry"), wrong)
    cfg = FrontendConfig()
    assert cfg.kiss.lidar.seed_with_wheel_odometry
    seeded = run_sensor_odometry(clouds, "lidar", cfg, predict_motion=predict)
    unseeded_cfg = FrontendConfig(kiss=KissByType(lidar=KissSettings(seed_with_wheel_odometry=False)))
    unseeded = run_sensor_odometry(clouds, "lidar", unseeded_cfg, predict_motion=predict)
    _, _, dr_seeded, _ = _errors(seeded, path)
    _, _, dr_unseeded, _ = _errors(unseeded, path)
    assert np.degrees(dr_unseeded) < 0.6 < np.degrees(dr_seeded)


def test_sparse_clouds_are_skipped_and_order_is_checked() -> None:
    clouds = _sweeps(_base_path(5, 0.0), 3, skewed=False)
    empty = PointCloud("/points", "lidar", 450_000_000, np.zeros((10, 3), np.float32), None, None, 1, 10, 10)
    traj = run_sensor_odometry([*clouds, empty], "lidar", FrontendConfig())
    assert len(traj) == 4 and traj.skipped_stamps_ns.tolist() == [450_000_000]
    with pytest.raises(FrontendError, match="increasing stamp order"):
        run_sensor_odometry([clouds[1], clouds[0]], "lidar", FrontendConfig())
    with pytest.raises(FrontendError, match="at least 2 clouds"):
        run_sensor_odometry([clouds[0], empty], "lidar", FrontendConfig())


def test_config_is_unpacked_explicitly(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("KISS_ICP_DATA", '{"max_range": 1.0}')  # kiss-icp's config would read this
    cfg = kiss_config(KissSettings(voxel_size_m=0.3, max_range_m=12.0, fixed_threshold_m=0.2))
    assert cfg.data.max_range == 12.0 and cfg.mapping.voxel_size == 0.3
    assert cfg.adaptive_threshold.fixed_threshold == 0.2


def test_normalized_point_times() -> None:
    assert normalized_point_times(None).size == 0
    assert normalized_point_times(np.full(5, 7, np.int64)).size == 0
    t = normalized_point_times(np.array([10, 30, 20], np.int64))
    assert t.tolist() == [0.0, 1.0, 0.5]


def test_predictor_is_relative_motion_through_the_extrinsic() -> None:
    stamps = np.array([0, 1_000_000_000], np.int64)
    path = np.stack([planar_pose(0, 0, 0), planar_pose(1.0, 0.0, np.pi / 2)])
    X = T_from_xyz_rpy([0.5, 0.0, 0.0], [0.0, 0.0, 0.0])
    motion = wheel_motion_predictor(pose_interpolator(stamps, path), X)(0, 1_000_000_000)
    assert rotation_angle_rad(motion[:3, :3]) == pytest.approx(np.pi / 2)
    assert np.allclose(motion[:3, 3], [0.5, 0.5, 0.0])  # the lever arm swings as the base turns
