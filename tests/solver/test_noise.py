"""Tangent <-> x y z roll pitch yaw conversions and noise models built from named sigmas."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from calibtool.geometry import T_from_xyz_rpy, vec6_from_T, wrap_angle_rad
from calibtool.solver.noise import (
    kernel_width,
    plane_tangent_covariance,
    pose_noise,
    residual_scales,
    robust,
    widened,
)
from calibtool.solver.settings import NoiseFit, PlaneNoise, RobustKernel
from calibtool.solver.tangent import covariance_xyzrpy, information_xyzrpy, xyzrpy_from_tangent_jacobian

OPTICAL = T_from_xyz_rpy([0.2, -0.1, 0.3], [-math.pi / 2, 0.0, -math.pi / 2])


@pytest.mark.parametrize(
    "T",
    [T_from_xyz_rpy([0.1, 0.2, 0.3], [0.3, -0.4, 2.0]), OPTICAL, T_from_xyz_rpy([0, 0, 0], [2.9, 1.2, -3.0])],
)
def test_xyzrpy_jacobian_matches_numerical_derivative(T: np.ndarray) -> None:
    J = xyzrpy_from_tangent_jacobian(T)
    pose = gtsam.Pose3(T)
    h = 1e-6
    num = np.zeros((6, 6))
    for k in range(6):
        d = np.zeros(6)
        d[k] = h
        diff = vec6_from_T(pose.retract(d).matrix()) - vec6_from_T(pose.retract(-d).matrix())
        diff[3:] = wrap_angle_rad(diff[3:])
        num[:, k] = diff / (2 * h)
    np.testing.assert_allclose(J, num, atol=1e-6)


def test_covariance_and_information_conversions_are_consistent() -> None:
    rng = np.random.default_rng(1)
    A = rng.normal(size=(6, 6))
    cov_tangent = A @ A.T + np.eye(6) * 1e-3
    cov = covariance_xyzrpy(OPTICAL, cov_tangent)
    info = information_xyzrpy(OPTICAL, np.linalg.inv(cov_tangent))
    np.testing.assert_allclose(cov @ info, np.eye(6), atol=1e-9)


def test_pose_noise_puts_named_sigmas_in_gtsam_order() -> None:
    noise = pose_noise(x_m=1.0, y_m=2.0, z_m=3.0, roll_rad=0.1, pitch_rad=0.2, yaw_rad=0.3)
    np.testing.assert_allclose(noise.sigmas(), [0.1, 0.2, 0.3, 1.0, 2.0, 3.0])


def test_translation_sigma_reads_back_as_x_y_z() -> None:
    """A tangent covariance from named sigmas converts back to the same x y z sigmas at identity."""
    noise = pose_noise(x_m=0.01, y_m=0.02, z_m=0.03, roll_rad=0.001, pitch_rad=0.002, yaw_rad=0.003)
    cov = covariance_xyzrpy(np.eye(4), np.diag(noise.sigmas() ** 2))
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), [0.01, 0.02, 0.03, 0.001, 0.002, 0.003])


def test_plane_covariance_projection_matches_sampled_errors() -> None:
    """Sample planes from the (4, 4) coeff covariance; their errorVector spread is the projected (3, 3)."""
    rng = np.random.default_rng(2)
    n = np.array([0.3, -0.5, 0.8])
    n /= np.linalg.norm(n)
    coeffs = np.append(n, 1.5)
    B = gtsam.Unit3(n).basis()
    G = np.zeros((4, 3))
    G[:3, :2] = B
    G[3, 2] = 1.0
    cov4 = G @ np.diag([1e-4, 4e-4, 1e-4]) @ G.T
    floor = PlaneNoise(floor_normal_rad=1e-9, floor_distance_m=1e-9)
    C3 = plane_tangent_covariance(coeffs, cov4, floor)
    true_plane = gtsam.OrientedPlane3(coeffs)
    errs = []
    for z in rng.multivariate_normal(np.zeros(4), cov4, size=4000):
        c = coeffs + z
        c[:3] /= np.linalg.norm(c[:3])
        errs.append(gtsam.OrientedPlane3(c).errorVector(true_plane))
    np.testing.assert_allclose(np.cov(np.array(errs).T), C3, rtol=0.1, atol=1e-5)


def test_robust_width_follows_the_chi_square_quantile() -> None:
    k = RobustKernel(kind="huber", width_quantile=0.95)
    assert kernel_width(k, 3) == pytest.approx(2.7955, abs=1e-3)
    base = gtsam.noiseModel.Isotropic.Sigma(3, 0.01)
    wrapped = robust(base, k)
    assert wrapped.robust().weight(2.0) == 1.0 and wrapped.robust().weight(5.59) == pytest.approx(
        0.5, abs=1e-3
    )
    assert robust(base, RobustKernel(kind="none")) is base


def test_residual_scales_are_robust_sigma_estimates_per_component() -> None:
    rng = np.random.default_rng(3)
    w = rng.standard_normal((4000, 3)) * np.array([1.0, 3.0, 0.5])
    w[:800] *= 40.0  # a fifth gross outliers: the median hardly moves
    scales = residual_scales({"plane:a": w, "plane:few": w[:5]}, NoiseFit())
    assert set(scales) == {"plane:a"}  # fewer than min_factors rows: left out
    np.testing.assert_allclose(scales["plane:a"], [1.0, 3.0, 0.5], rtol=0.2)
    assert scales["plane:a"][1] > 2.5  # an outlier-free estimate would be 3; a mean-based one ~18


def test_widened_noise_divides_each_whitened_component() -> None:
    e = np.array([0.3, -0.2, 0.5])
    k = np.array([2.0, 1.0, 4.0])
    diag = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.1, 0.2, 0.3]))
    np.testing.assert_allclose(widened(diag, k).whiten(e), diag.whiten(e) / k)
    C = np.array([[4.0, 0.5, 0.0], [0.5, 1.0, 0.2], [0.0, 0.2, 9.0]]) * 1e-4
    full = gtsam.noiseModel.Gaussian.Covariance(C)
    np.testing.assert_allclose(widened(full, k).whiten(e), full.whiten(e) / k)


@pytest.mark.parametrize("dim", [1, 2, 3, 6])
@pytest.mark.parametrize("quantile", [0.9, 0.95, 0.99])
def test_robust_width_is_the_chi_quantile_of_scipy_stats(dim: int, quantile: float) -> None:
    from scipy.stats import chi2

    k = RobustKernel(kind="cauchy", width_quantile=quantile)
    assert kernel_width(k, dim) == float(np.sqrt(chi2.ppf(quantile, dim)))
