"""GTSAM noise models built from named sigmas, measured covariances and the robust-kernel setting."""

from __future__ import annotations

from functools import lru_cache

import gtsam
import numpy as np
from numpy.typing import NDArray
from scipy.special import gammaincinv

from calibtool.solver.settings import PlaneNoise, RobustKernel
from calibtool.solver.tangent import tangent_sigmas


def pose_noise(
    *, x_m: float, y_m: float, z_m: float, roll_rad: float, pitch_rad: float, yaw_rad: float
) -> gtsam.noiseModel.Diagonal:
    """Diagonal Pose3 noise from named sigmas (see :func:`tangent_sigmas` for the axes)."""
    sig = tangent_sigmas(x_m=x_m, y_m=y_m, z_m=z_m, roll_rad=roll_rad, pitch_rad=pitch_rad, yaw_rad=yaw_rad)
    return gtsam.noiseModel.Diagonal.Sigmas(sig)


def isotropic_pose_noise(*, translation_m: float, rotation_rad: float) -> gtsam.noiseModel.Diagonal:
    """Pose3 noise with one sigma for the three translations and one for the three rotations."""
    t, r = translation_m, rotation_rad
    return pose_noise(x_m=t, y_m=t, z_m=t, roll_rad=r, pitch_rad=r, yaw_rad=r)


def kernel_width(kernel: RobustKernel, dim: int) -> float:
    """Width k (whitened norm) of the kernel for a factor of dimension ``dim``."""
    return _chi_quantile(kernel.width_quantile, dim)


@lru_cache(maxsize=64)
def _chi_quantile(quantile: float, dim: int) -> float:
    # chi2.ppf(q, k) is 2 gammaincinv(k / 2, q) (scipy.stats computes it so); scipy.stats itself
    # would take half a second to import
    return float(np.sqrt(2.0 * gammaincinv(dim / 2, quantile)))


def robust(base: gtsam.noiseModel.Base, kernel: RobustKernel) -> gtsam.noiseModel.Base:
    """Wrap ``base`` in the configured M-estimator (see ``RobustKernel``); 'none' returns base."""
    if kernel.kind == "none":
        return base
    k = kernel_width(kernel, base.dim())
    m: gtsam.noiseModel.mEstimator.Base
    if kernel.kind == "huber":
        m = gtsam.noiseModel.mEstimator.Huber.Create(k)
    else:
        m = gtsam.noiseModel.mEstimator.Cauchy.Create(k)
    return gtsam.noiseModel.Robust.Create(m, base)


def plane_tangent_covariance(
    coeffs: NDArray[np.float64], cov_coeffs: NDArray[np.float64], floor: PlaneNoise
) -> NDArray[np.float64]:
    """(3, 3) covariance of a measured plane in its OrientedPlane3 local coordinates.

    The (4, 4) covariance of ``[n, d]`` is projected on the Unit3 tangent basis ``B`` (3, 2) of the
    measured normal and the distance: ``G = [[B^T, 0], [0, 1]]``, ``C3 = G C4 G^T``; the noise floor
    is added in quadrature on the diagonal.
    """
    n = np.asarray(coeffs, float)[:3]
    B = gtsam.Unit3(n).basis()
    G = np.zeros((3, 4))
    G[:2, :3] = B.T
    G[2, 3] = 1.0
    C = G @ np.asarray(cov_coeffs, float) @ G.T
    C = 0.5 * (C + C.T)
    C[np.diag_indices(3)] += [floor.floor_normal_rad**2, floor.floor_normal_rad**2, floor.floor_distance_m**2]
    return C


def plane_noise(
    coeffs: NDArray[np.float64], cov_coeffs: NDArray[np.float64], floor: PlaneNoise
) -> gtsam.noiseModel.Gaussian:
    """Gaussian noise of a plane measurement error (see :func:`plane_tangent_covariance`)."""
    return gtsam.noiseModel.Gaussian.Covariance(plane_tangent_covariance(coeffs, cov_coeffs, floor))
