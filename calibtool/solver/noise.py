"""GTSAM noise models built from named sigmas, measured covariances and the robust-kernel setting."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import lru_cache
from typing import Literal, cast

import gtsam
import numpy as np
from numpy.typing import NDArray
from scipy.special import gammaincinv

from calibtool.solver.settings import NoiseFit, PlaneNoise, RobustKernel
from calibtool.solver.tangent import POSE_TANGENT_NAMES, isotropic_tangent_sigmas, tangent_sigmas


def pose_noise(
    *, x_m: float, y_m: float, z_m: float, roll_rad: float, pitch_rad: float, yaw_rad: float
) -> gtsam.noiseModel.Diagonal:
    """Diagonal Pose3 noise from named sigmas (see :func:`tangent_sigmas` for the axes)."""
    sig = tangent_sigmas(x_m=x_m, y_m=y_m, z_m=z_m, roll_rad=roll_rad, pitch_rad=pitch_rad, yaw_rad=yaw_rad)
    return gtsam.noiseModel.Diagonal.Sigmas(sig)


def isotropic_pose_noise(*, translation_m: float, rotation_rad: float) -> gtsam.noiseModel.Diagonal:
    """Pose3 noise with one sigma for the three translations and one for the three rotations."""
    return gtsam.noiseModel.Diagonal.Sigmas(
        isotropic_tangent_sigmas(translation_m=translation_m, rotation_rad=rotation_rad)
    )


def kernel_width(kernel: RobustKernel, dim: int) -> float:
    """Width k (whitened norm) of the kernel for a factor of dimension ``dim``."""
    return _chi_quantile(kernel.width_quantile, dim)


@lru_cache(maxsize=64)
def _chi_quantile(quantile: float, dim: int) -> float:
    # chi2.ppf(q, k) is 2 gammaincinv(k / 2, q) (scipy.stats computes it so); scipy.stats itself
    # would take half a second to import
    return float(np.sqrt(2.0 * gammaincinv(dim / 2, quantile)))


KernelKind = Literal["none", "huber", "cauchy"]


def kernel_weights(kind: KernelKind, width: float, r: NDArray[np.float64]) -> NDArray[np.float64]:
    """M-estimator weights ``w(r)`` of whitened norms ``r`` (K,): GTSAM's ``Huber::Weight``
    (1 within ``width``, ``width / r`` beyond) and ``Cauchy::Weight`` (``k^2 / (k^2 + r^2)``)."""
    r = np.abs(np.asarray(r, float))
    if kind == "huber":
        return np.where(r <= width, 1.0, width / np.where(r > 0, r, 1.0))
    if kind == "cauchy":
        k2 = width * width
        return k2 / (k2 + r * r)
    return np.ones_like(r)


def kernel_losses(kind: KernelKind, width: float, r: NDArray[np.float64]) -> NDArray[np.float64]:
    """Costs ``rho(r)`` of whitened norms ``r`` (K,): GTSAM's ``Huber::Loss`` (``r^2 / 2`` within
    ``width``, ``k (r - k / 2)`` beyond), ``Cauchy::Loss`` (``k^2 / 2 log1p(r^2 / k^2)``); the
    Gaussian ``r^2 / 2`` without a kernel."""
    r = np.abs(np.asarray(r, float))
    if kind == "huber":
        return np.where(r <= width, 0.5 * r * r, width * (r - 0.5 * width))
    if kind == "cauchy":
        k2 = width * width
        return 0.5 * k2 * np.log1p(r * r / k2)
    return 0.5 * r * r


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


def widened(
    base: gtsam.noiseModel.Base, scale: Sequence[float] | NDArray[np.float64]
) -> gtsam.noiseModel.Base:
    """``base`` with its whitened component i widened ``scale[i]`` times (``NoiseFit``).

    A diagonal model's sigmas are multiplied; a full one's square-root information ``R`` becomes
    ``diag(1 / scale) R``, so a residual that whitened to ``w`` whitens to ``w / scale``.
    """
    k = np.asarray(scale, float)
    if isinstance(base, gtsam.noiseModel.Diagonal):
        return gtsam.noiseModel.Diagonal.Sigmas(np.asarray(base.sigmas(), float) * k)
    R = np.asarray(cast(gtsam.noiseModel.Gaussian, base).R(), float)
    return gtsam.noiseModel.Gaussian.SqrtInformation(R / k[:, None])


_WHITENED_COMPONENTS = {
    "odometry": POSE_TANGENT_NAMES,
    "motion": POSE_TANGENT_NAMES,
    "plane": ("normal", "normal", "distance"),  # OrientedPlane3: normal tangent (2), distance
}


def widened_components(group: str, scale: Sequence[float]) -> dict[str, float]:
    """The components of measurement group ``group`` (``odometry``, ``motion:<sensor>``,
    ``plane:<sensor>``) that ``scale`` widens, by name, with the largest factor of each name."""
    names = _WHITENED_COMPONENTS.get(group.split(":")[0], ())
    out: dict[str, float] = {}
    for c, v in enumerate(scale):
        if v > 1.0:
            name = names[c] if c < len(names) else str(c)
            out[name] = max(out.get(name, 0.0), float(v))
    return out


# median |z| of a standard normal: the robust sigma estimate of NoiseFit divides by it
_MEDIAN_ABS_NORMAL = 0.6744897501960817


def residual_scales(
    whitened: Mapping[str, NDArray[np.float64]], settings: NoiseFit
) -> dict[str, NDArray[np.float64]]:
    """Per group, the robust scale ``(d,)`` of each component of its whitened residuals ``(n, d)``.

    1.0 means the residuals are as wide as the noise model says (see ``NoiseFit``); groups with
    fewer than ``settings.min_factors`` rows are left out.
    """
    out: dict[str, NDArray[np.float64]] = {}
    for group, w in whitened.items():
        w = np.asarray(w, float)
        if w.ndim != 2 or len(w) < settings.min_factors:
            continue
        out[group] = np.array([_clipped_sigma(w[:, c]) for c in range(w.shape[1])])
    return out


# E[z^2 | |z| < 3] of a standard normal: a 3-sigma clipped spread is this much narrower than sigma
_CLIPPED_VARIANCE_3 = 0.9733369246625415


def _clipped_sigma(x: NDArray[np.float64], rounds: int = 5) -> float:
    """Sigma of the bulk of ``x``: from the median absolute value, then the RMS of the values within
    three sigmas, corrected for the clipping (a fifth gross outliers moves it by a few percent)."""
    s = float(np.median(np.abs(x))) / _MEDIAN_ABS_NORMAL
    for _ in range(rounds):
        if s <= 0.0:
            break
        inner = x[np.abs(x) < 3.0 * s]
        s = float(np.sqrt(np.mean(inner**2) / _CLIPPED_VARIANCE_3)) if len(inner) else s
    return s
