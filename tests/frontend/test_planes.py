"""Plane extraction precision, covariance consistency, plane algebra and deskewing."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from calibtool.errors import FrontendError
from calibtool.frontend.planes import (
    _refit,
    deskew_points,
    extract_planes,
    fit_plane,
    plane_covariance,
    transform_plane,
    transform_plane_covariance,
)
from calibtool.frontend.settings import PlanesByType, PlaneSettings
from calibtool.geometry import T_from_xyz_rpy, interpolate_T, make_T, transform_points
from calibtool.model import PlaneObs

from .synthetic import (
    R_BODY_OPTICAL,
    box_room,
    cast_rays,
    depth_dirs,
    lidar_dirs,
    noisy_scan,
    planar_pose,
    plane_in_sensor,
)

ROOM = box_room()
LIDAR_SETTINGS = PlanesByType().lidar
RGBD_SETTINGS = PlanesByType().rgbd
T_WORLD_LIDAR = planar_pose(-1.5, 0.4, 0.3) @ T_from_xyz_rpy([0.2, 0.0, 0.8], [0.01, -0.02, 0.1])
T_WORLD_CAMERA = planar_pose(-1.0, 0.0, 0.2) @ make_T(
    T_from_xyz_rpy([0, 0, 0], [0.0, 0.35, 0.0])[:3, :3] @ R_BODY_OPTICAL, [0.3, 0.0, 0.6]
)


def _match(obs: PlaneObs, T_world_sensor: np.ndarray) -> tuple[int, np.ndarray]:
    """Index of the room plane closest to an observation, and that plane in the sensor frame."""
    truths = [plane_in_sensor(q, T_world_sensor) for q in ROOM]
    k = int(np.argmin([np.linalg.norm(obs.coeffs - q) for q in truths]))
    return k, truths[k]


def _angle_deg(n1: np.ndarray, n2: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(n1 @ n2, -1.0, 1.0))))


def test_lidar_sweep_planes_are_recovered_precisely() -> None:
    rng = np.random.default_rng(0)
    points, _ = noisy_scan(ROOM, T_WORLD_LIDAR, lidar_dirs()[0], rng, 0.012)
    obs = extract_planes(points.astype(np.float32), "lidar", 123, LIDAR_SETTINGS)
    found = {}
    for o in obs:
        k, truth = _match(o, T_WORLD_LIDAR)
        found[k] = (_angle_deg(o.coeffs[:3], truth[:3]), abs(o.coeffs[3] - truth[3]))
        assert o.coeffs[3] >= 0 and abs(np.linalg.norm(o.coeffs[:3]) - 1) < 1e-12
        assert o.sensor == "lidar" and o.stamp_ns == 123 and o.landmark == -1
    # floor and the four walls (the ceiling is above the beams); the largest first
    assert sorted(found) == [0, 2, 3, 4, 5]
    assert all(a[0].n_inliers >= a[1].n_inliers for a in itertools.pairwise(obs))
    assert found[0][0] < 0.02 and found[0][1] < 0.001  # floor: 0.02 degree, 1 mm
    assert max(a for a, _ in found.values()) < 0.15
    assert max(d for _, d in found.values()) < 0.003


def test_rgbd_floor_in_optical_frame() -> None:
    rng = np.random.default_rng(1)
    points, _ = noisy_scan(ROOM, T_WORLD_CAMERA, depth_dirs(), rng, 0.01, max_range_m=5.0)
    obs = extract_planes(points, "kinect", 5, RGBD_SETTINGS)
    k, truth = _match(obs[0], T_WORLD_CAMERA)
    assert k == 0
    # optical frame: y down, so the floor normal (up, towards the camera) has a negative y
    assert obs[0].coeffs[1] < -0.5
    assert _angle_deg(obs[0].coeffs[:3], truth[:3]) < 0.1
    assert abs(obs[0].coeffs[3] - 0.6) < 0.002


def _nees(o: PlaneObs, truth: np.ndarray) -> float:
    e = o.coeffs - truth
    return float(e @ np.linalg.pinv(o.covariance, rcond=1e-9) @ e)


@pytest.mark.parametrize(
    ("T_world_sensor", "dirs", "settings", "max_range_m"),
    [
        (T_WORLD_LIDAR, lidar_dirs()[0], LIDAR_SETTINGS, 30.0),
        (T_WORLD_CAMERA, depth_dirs(), RGBD_SETTINGS, 5.0),
    ],
    ids=["lidar", "rgbd"],
)
def test_covariance_is_consistent_monte_carlo(T_world_sensor, dirs, settings, max_range_m) -> None:
    """Mean normalized error squared over 30 noise draws ~ chi2(3): mean 3, sd of the mean 0.45.

    Measured 2.4-4.0 for LiDAR planes and 4.5 for the camera's floor (corner points the
    intersection filter misses); the bounds catch a sigma wrong by a third or more."""
    nees: dict[int, list[float]] = {}
    for seed in range(30):
        rng = np.random.default_rng(100 + seed)
        points, _ = noisy_scan(ROOM, T_world_sensor, dirs, rng, 0.012, max_range_m=max_range_m)
        for o in extract_planes(points, "s", 0, settings):
            k, truth = _match(o, T_world_sensor)
            nees.setdefault(k, []).append(_nees(o, truth))
    assert 0 in nees
    for values in nees.values():
        assert len(values) == 30
        assert 1.8 < np.mean(values) < 5.2


def test_covariance_shape_and_null_direction() -> None:
    rng = np.random.default_rng(2)
    uv = rng.uniform(-1, 1, (500, 2))
    points = np.c_[uv, 2.0 + rng.normal(0, 0.01, 500)] @ T_from_xyz_rpy([0, 0, 0], [0.3, -0.2, 0.1])[:3, :3].T
    fit = fit_plane(points)
    cov = plane_covariance(fit)
    w = np.linalg.eigvalsh(cov)
    assert cov.shape == (4, 4) and np.allclose(cov, cov.T)
    assert w.min() > -1e-15 and np.sum(w > 1e-12 * w.max()) == 3
    n = np.r_[fit.coeffs[:3], 0.0]
    assert n @ cov @ n < 1e-12 * w.max()
    assert np.sqrt(fit.sigma2_m2) == pytest.approx(0.01, rel=0.15)


def test_thin_strip_and_sparse_clouds_give_no_plane() -> None:
    rng = np.random.default_rng(3)
    # one LiDAR ring on a wall: a line, which does not determine a plane
    x = np.linspace(-2, 2, 2000)
    ring = np.c_[x, np.full_like(x, 3.0), 0.2 + 0.002 * rng.normal(size=x.size)]
    assert extract_planes(ring, "l", 0, LIDAR_SETTINGS) == []
    few = rng.uniform(-1, 1, (50, 3)) * [1, 1, 0]
    assert extract_planes(few, "l", 0, LIDAR_SETTINGS) == []
    assert extract_planes(np.zeros((0, 3)), "l", 0, LIDAR_SETTINGS) == []


def test_max_planes_and_nan_points() -> None:
    rng = np.random.default_rng(4)
    points, _ = noisy_scan(ROOM, T_WORLD_LIDAR, lidar_dirs()[0], rng, 0.01)
    points[::7] = np.nan
    obs = extract_planes(points, "l", 0, PlaneSettings(max_planes=2))
    assert len(obs) == 2
    assert all(np.all(np.isfinite(o.coeffs)) for o in obs)


def test_extraction_is_repeatable() -> None:
    rng = np.random.default_rng(5)
    points, _ = noisy_scan(ROOM, T_WORLD_LIDAR, lidar_dirs()[0], rng, 0.012)
    runs = [extract_planes(points, "l", 0, LIDAR_SETTINGS) for _ in range(4)]
    for other in runs[1:]:
        assert len(other) == len(runs[0])
        for a, b in zip(runs[0], other, strict=True):
            assert np.allclose(a.coeffs, b.coeffs, atol=1e-9)


def test_transform_plane_keeps_points_on_it() -> None:
    rng = np.random.default_rng(6)
    T_a_b = T_from_xyz_rpy([1.0, -2.0, 0.5], [0.2, -0.4, 1.3])
    q_b = np.r_[rng.normal(size=3), 0.0]
    q_b[:3] /= np.linalg.norm(q_b[:3])
    q_b[3] = 1.7
    uv = rng.normal(size=(20, 3))
    p_b = uv - np.outer(uv @ q_b[:3] + q_b[3], q_b[:3])
    q_a = transform_plane(q_b, T_a_b)
    assert np.allclose(transform_points(T_a_b, p_b) @ q_a[:3] + q_a[3], 0.0, atol=1e-12)
    cov = np.diag([1e-4, 2e-4, 3e-4, 1e-6])
    G = transform_plane_covariance(cov, T_a_b)
    assert np.trace(G[:3, :3]) == pytest.approx(np.trace(cov[:3, :3]))


def test_deskew_undoes_motion_during_a_sweep() -> None:
    rng = np.random.default_rng(7)
    X = T_from_xyz_rpy([0.2, 0.0, 0.8], [0.0, 0.0, 0.0])
    stamps = np.array([0, 100_000_000], np.int64)
    T_world_base = np.stack(
        [planar_pose(-1.0, 0.0, 0.0), planar_pose(-0.95, 0.01, 0.08)]
    )  # 0.5 m/s, 0.8 rad/s
    dirs, phase = lidar_dirs()
    point_stamps = (phase * 99_000_000).astype(np.int64)
    T_ws = interpolate_T(stamps, T_world_base, point_stamps) @ X
    points, hit = cast_rays(ROOM, T_ws, dirs, 30.0)
    points = points * (
        1.0 + rng.normal(0, 0.002, (len(points), 1)) / np.linalg.norm(points, axis=1, keepdims=True)
    )

    def T_odom_sensor_at(q: np.ndarray) -> np.ndarray:
        return interpolate_T(stamps, T_world_base, q) @ X

    ref = 99_000_000
    fixed = deskew_points(points, point_stamps, T_odom_sensor_at, ref)
    T_ref = T_odom_sensor_at(np.array([ref]))[0]

    def residual(p_sensor: np.ndarray) -> np.ndarray:
        p_world = transform_points(T_ref, p_sensor)
        return np.abs(np.sum(p_world * ROOM[hit, :3], axis=1) + ROOM[hit, 3])

    assert np.percentile(residual(points), 90) > 0.05
    assert np.percentile(residual(fixed), 99) < 0.01
    with pytest.raises(FrontendError, match="one stamp per point"):
        deskew_points(points, point_stamps[:-1], T_odom_sensor_at, ref)


def _along_rays(P: np.ndarray, rng: np.random.Generator, noise_per_m2: float) -> np.ndarray:
    """A depth camera's noise: each point moved along its ray by sigma = noise_per_m2 * range^2."""
    r = np.linalg.norm(P, axis=1, keepdims=True)
    return P + rng.normal(0.0, 1.0, (len(P), 1)) * noise_per_m2 * r * P


def _slanted_floor(rng: np.random.Generator, noise_per_m2: float, n: int = 800) -> np.ndarray:
    """A floor 0.6 m below the sensor, seen from 0.8 to 3 m ahead (normal +z, d = 0.6)."""
    xy = rng.uniform([0.8, -1.0], [3.0, 1.0], (n, 2))
    return _along_rays(np.c_[xy, np.full(n, -0.6)], rng, noise_per_m2)


def _tilt_deg(coeffs: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(coeffs[0], coeffs[2])))


def test_a_fit_in_range_is_not_tilted_by_the_rays_noise() -> None:
    """Noise along the rays (1 cm per m^2) tilts an orthogonal fit of a slanted floor towards them
    (measured: 0.083 deg mean over 40 draws, sd 0.039); the fit in range is not (-0.010), and its
    covariance holds its scatter (mean NEES near 3)."""
    tilts: dict[bool, list[float]] = {False: [], True: []}
    nees = []
    truth = np.array([0.0, 0.0, 1.0, 0.6])
    for seed in range(40):
        P = _slanted_floor(np.random.default_rng(seed), 0.01)
        for in_range in (False, True):
            fit = fit_plane(P, in_range)
            tilts[in_range].append(_tilt_deg(fit.coeffs))
        e = fit.coeffs - truth
        nees.append(float(e @ np.linalg.pinv(plane_covariance(fit), rcond=1e-9) @ e))
    assert np.mean(tilts[False]) > 0.05
    assert abs(np.mean(tilts[True])) < 0.03
    assert 1.8 < np.mean(nees) < 4.5


def test_the_refit_band_follows_the_planes_noise() -> None:
    """A sharp floor meeting a wall: a fixed 4 cm band takes in the wall's foot and tilts the floor
    (measured -0.09 deg, -0.19 fitted in range); a band of three of its own sigmas does not (-0.008,
    -0.016). A noisy wall's band widens instead of clipping its residuals."""
    rng = np.random.default_rng(3)
    n = 1500
    floor = np.c_[rng.uniform([0.8, -1.0], [3.0, 1.0], (n, 2)), np.full(n, -0.6)]
    wall = np.c_[np.full(n, 3.0), rng.uniform([-1.0, -0.6], [1.0, 0.6], (n, 2))]
    P = _along_rays(np.r_[floor, wall], rng, 0.0003)
    start = np.array([0.0, 0.0, 1.0, 0.6])
    fixed = PlaneSettings(distance_threshold_m=0.04, min_inliers=100, band_sigmas=0.0)
    own = fixed.model_copy(update={"band_sigmas": 3.0})
    assert _tilt_deg(_refit(P, start, fixed)[1].coeffs) < -0.05
    assert abs(_tilt_deg(_refit(P, start, own)[1].coeffs)) < 0.02
    assert _tilt_deg(fit_plane(P[_refit(P, start, fixed)[0]], True).coeffs) < -0.1
    assert abs(_tilt_deg(fit_plane(P[_refit(P, start, own)[0]], True).coeffs)) < 0.03
    assert _refit(P, start, own)[2] == pytest.approx(own.min_band_m)  # 3 sigmas of about 3 mm: at the floor

    yz = np.random.default_rng(4).uniform([-1.0, -0.75], [1.0, 0.75], (3000, 2))
    noisy = _along_rays(np.c_[np.full(3000, 2.5), yz], np.random.default_rng(5), 0.004)  # 25-30 mm
    idx, _, band = _refit(noisy, np.array([-1.0, 0.0, 0.0, 2.5]), own)
    assert band > fixed.distance_threshold_m
    assert len(idx) > 0.98 * len(noisy)


def test_a_fit_in_range_that_cannot_tell_the_tilt_keeps_the_plain_fit() -> None:
    """Points on one ray (or one point repeated) leave the range residuals' normal equations
    singular: the plain fit is returned, not a numpy error."""
    for P in (np.tile([[0.3, 0.2, 2.0]], (20, 1)), np.c_[np.full((20, 2), 0.5), np.linspace(1.0, 2.0, 20)]):
        plain = fit_plane(P)
        fit = fit_plane(P, True)
        assert fit.unit_information is None
        np.testing.assert_array_equal(fit.coeffs, plain.coeffs)
