"""Plane extraction from one cloud, plane algebra, and deskewing of LiDAR sweeps.

A plane is ``coeffs = [a, b, c, d]`` with unit normal ``n = (a, b, c)``: ``n . p + d = 0``. A
:class:`~calibtool.model.PlaneObs` is signed so that ``d >= 0`` (the sensor sees the side the normal
points to).

Covariance of a fitted plane. With the unit normal perturbed in its tangent plane,
``n' = n + B dtheta`` (``B`` (3, 2): the two in-plane principal axes) and ``d' = d + dd``, the
point-to-plane residual of inlier ``p_i`` is ``r_i = n'. p_i + d'``, with Jacobian
``J_i = [p_i^T B, 1]`` (1, 3). Residuals are independent with variance ``sigma^2``, estimated as
``sum r_i^2 / (N - 3)``; the Gauss-Newton information of ``(dtheta, dd)`` is ``H = J^T J / sigma^2``:

    H = [[B^T (S + N c c^T) B,  N B^T c],
         [N c^T B,              N      ]] / sigma^2

where ``c`` is the inliers' centroid and ``S`` their scatter about it (``B^T S B`` = diag of the two
in-plane eigenvalues). The (4, 4) covariance of the coefficients is ``G H^-1 G^T`` with
``G = [[B, 0], [0, 1]]``: rank 3, nothing along the normal's length. The normal's covariance then
shrinks with the in-plane spread, the offset's with N, and the two are correlated when the centroid
is off the sensor's foot point, as for any line fit. No noise floor is added here (the back end adds
its own in quadrature): a noiseless cloud gives a near-zero covariance.

Range-weighted fits. A LiDAR's and a depth camera's noise lies along each point's ray, not along
the normal. Total least squares then is biased: the noise's in-plane part enters the scatter matrix
as ``sum sigma^2 u_i u_i^T`` and tilts the normal towards the rays (a camera's floor seen at a
slant, by a tenth of a degree and more). Least squares in range is not: the residual
``rho_i = |p_i| + d / (n . u_i)`` (measured minus predicted range along the ray ``u_i``) carries the
noise whatever the plane. The fit takes Gauss-Newton steps on it from the plain fit (rays within 5
degrees of grazing left out); the information is ``J^T J / sigma_rho^2`` with ``sigma_rho^2 = sum
rho_i^2 / (N - 3)``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibtool.errors import FrontendError
from calibtool.frontend.settings import PlaneSettings
from calibtool.model import PlaneObs


@dataclass(frozen=True)
class PlaneFit:
    """Least-squares (PCA) plane of a point set.

    coeffs (4,), centroid_xyz (3,), eigenvalues (3,) of the scatter matrix in decreasing order (m^2,
    summed over points), axes (3, 3) columns = matching unit eigenvectors (the last is the normal up
    to sign), n_points, sigma2_m2 residual variance ``sum r^2 / (N - 3)``.
    unit_information: None for a plain fit; for a fit in range (``fit_plane(..., True)``) the (3, 3)
    ``J^T J`` of the range residuals in ``(dtheta, dd)``, with sigma2_m2 their variance
    ``sum rho_i^2 / (N - 3)``, and the eigenvalues the points' scatter along the axes.
    """

    coeffs: NDArray[np.float64]
    centroid_xyz: NDArray[np.float64]
    eigenvalues: NDArray[np.float64]
    axes: NDArray[np.float64]
    n_points: int
    sigma2_m2: float
    unit_information: NDArray[np.float64] | None = None
    distance_rms_m: float | None = None
    """A fit in range: the RMS point-to-plane distance of its points (sigma2_m2 is in range)."""


def fit_plane(points_xyz: ArrayLike, range_weighted: bool = False) -> PlaneFit:
    """Total least-squares plane of (N >= 4, 3) points, signed so that ``d >= 0``.

    range_weighted: the points are in the frame of the sensor that measured them, their noise along
    their rays (range noise of a LiDAR, depth noise of an RGB-D camera); fit by least squares in
    range instead (see the module docstring).
    """
    P = np.asarray(points_xyz, float).reshape(-1, 3)
    if len(P) < 4:
        raise FrontendError(f"a plane fit needs at least 4 points, got {len(P)}")
    fit = _tls(P)
    return _range_fit(P, fit) if range_weighted else fit


_RANGE_FIT_ROUNDS = 2  # Gauss-Newton steps from the plain fit
_MIN_RAY_COS = np.sin(np.radians(5.0))  # rays closer than this to grazing the plane are left out


def _tls(P: NDArray[np.float64]) -> PlaneFit:
    c = P.mean(axis=0)
    Q = P - c
    w, V = np.linalg.eigh(Q.T @ Q)  # ascending
    w, V = w[::-1].copy(), V[:, ::-1].copy()
    n = V[:, 2]
    d = -float(n @ c)
    if d < 0:
        n, d = -n, -d
        V[:, 2] = n
    r = Q @ n
    coeffs = np.array([n[0], n[1], n[2], d])
    return PlaneFit(coeffs, c, np.clip(w, 0.0, None), V, len(P), float(r @ r / max(len(P) - 3, 1)))


def _range_fit(P: NDArray[np.float64], start: PlaneFit) -> PlaneFit:
    """Least squares in range: residual ``rho_i = |p_i| + d / (n . u_i)`` (measured minus predicted
    range along the ray ``u_i``), Gauss-Newton from ``start`` in the tangent basis of its normal."""
    rng_m = np.linalg.norm(P, axis=1)
    U = P / np.maximum(rng_m, 1e-9)[:, None]
    n0, d = start.coeffs[:3], float(start.coeffs[3])
    keep = np.abs(U @ n0) >= _MIN_RAY_COS
    if keep.sum() < 4 or d <= 0.0:
        return start
    U, rng_m = U[keep], rng_m[keep]
    B = start.axes[:, :2]
    UB = U @ B
    theta = np.zeros(2)
    J = np.empty((len(U), 3))
    for _ in range(_RANGE_FIT_ROUNDS):
        n = n0 + B @ theta
        n /= np.sqrt(n @ n)
        cos = U @ n
        rho = rng_m + d / cos
        J[:, :2] = UB * (-d / (cos * cos))[:, None]
        J[:, 2] = 1.0 / cos
        try:
            step = np.linalg.solve(J.T @ J, -(J.T @ rho))
        except np.linalg.LinAlgError:  # rays that cannot tell the plane's tilt: keep the plain fit
            return start
        theta += step[:2]
        d += float(step[2])
    n = n0 + B @ theta
    n /= np.linalg.norm(n)
    b1 = B[:, 0] - (B[:, 0] @ n) * n
    b1 /= np.linalg.norm(b1)
    V = np.stack([b1, np.cross(n, b1), n], axis=1)
    cos = U @ n
    rho = rng_m + d / cos
    J[:, :2] = (U @ V[:, :2]) * (-d / (cos * cos))[:, None]
    J[:, 2] = 1.0 / cos
    sigma2 = float(rho @ rho / max(len(rho) - 3, 1))
    if not (np.isfinite(sigma2) and d > 0.0):
        return start
    Qc = P - P.mean(axis=0)
    QV = Qc @ V
    scatter = np.einsum("ij,ij->j", QV, QV)
    dist = P @ n + d
    return PlaneFit(
        np.array([n[0], n[1], n[2], d]),
        start.centroid_xyz,
        np.clip(scatter, 0.0, None),
        V,
        len(P),
        sigma2,
        J.T @ J,
        float(np.sqrt(dist @ dist / len(P))),
    )


def plane_covariance(fit: PlaneFit) -> NDArray[np.float64]:
    """(4, 4) covariance of ``fit.coeffs`` from its inliers (see the module docstring)."""
    if fit.unit_information is not None:
        G = np.zeros((4, 3))
        G[:3, :2] = fit.axes[:, :2]
        G[3, 2] = 1.0
        cov = G @ (np.linalg.inv(fit.unit_information) * fit.sigma2_m2) @ G.T
        return 0.5 * (cov + cov.T)
    return plane_covariances(
        fit.axes[None],
        fit.centroid_xyz[None],
        fit.eigenvalues[None],
        np.array([fit.n_points]),
        np.array([fit.sigma2_m2]),
    )[0]


def plane_covariances(
    axes: NDArray[np.float64],
    centroid_xyz: NDArray[np.float64],
    eigenvalues: NDArray[np.float64],
    n_points: NDArray[np.int64],
    sigma2_m2: NDArray[np.float64],
) -> NDArray[np.float64]:
    """(G, 4, 4) :func:`plane_covariance` of G fits at once: axes (G, 3, 3), centroid_xyz (G, 3),
    eigenvalues (G, 3), n_points (G,), sigma2_m2 (G,) as in :class:`PlaneFit`."""
    B = np.asarray(axes, float)[:, :, :2]
    N = np.asarray(n_points, float)
    Bc = np.einsum("gij,gi->gj", B, np.asarray(centroid_xyz, float))
    H = np.zeros((len(N), 3, 3))
    H[:, 0, 0] = eigenvalues[:, 0]
    H[:, 1, 1] = eigenvalues[:, 1]
    H[:, :2, :2] += N[:, None, None] * Bc[:, :, None] * Bc[:, None, :]
    H[:, :2, 2] = H[:, 2, :2] = N[:, None] * Bc
    H[:, 2, 2] = N
    G = np.zeros((len(N), 4, 3))
    G[:, :3, :2] = B
    G[:, 3, 2] = 1.0
    cov3 = np.linalg.inv(H) * np.asarray(sigma2_m2, float)[:, None, None]
    cov = G @ cov3 @ np.transpose(G, (0, 2, 1))
    return 0.5 * (cov + np.transpose(cov, (0, 2, 1)))


def transform_plane(coeffs: ArrayLike, T_a_b: ArrayLike) -> NDArray[np.float64]:
    """Plane (4,) given in frame b, expressed in frame a: ``n_a = R n_b``, ``d_a = d_b - n_a . t``.

    The normal keeps its orientation (no re-signing), so ``d_a`` may be negative.
    """
    q = np.asarray(coeffs, float).reshape(4)
    T = np.asarray(T_a_b, float)
    n_a = T[:3, :3] @ q[:3]
    return np.r_[n_a, q[3] - n_a @ T[:3, 3]]


def transform_plane_covariance(cov: ArrayLike, T_a_b: ArrayLike) -> NDArray[np.float64]:
    """(4, 4) covariance of :func:`transform_plane`'s output (first order, exact for a fixed T)."""
    T = np.asarray(T_a_b, float)
    G = np.zeros((4, 4))
    G[:3, :3] = T[:3, :3]
    G[3, :3] = -T[:3, 3] @ T[:3, :3]
    G[3, 3] = 1.0
    return G @ np.asarray(cov, float) @ G.T


def _voxel_down(points_xyz: NDArray, voxel_size_m: float) -> NDArray[np.float64]:
    """Voxel-grid average of (N, 3) points, float64, one point per occupied voxel, in the order of
    the voxels' (x, y, z) indices.

    The grid of open3d's ``voxel_down_sample`` (voxel index ``floor((p - min + v / 2) / v)``),
    in numpy: importing open3d costs a solve about 1.5 s, and its output order is that of a hash
    map rather than a defined one.
    """
    P = np.asarray(points_xyz, float).reshape(-1, 3)
    if not len(P):
        return np.zeros((0, 3))
    ijk = np.floor((P - (P.min(axis=0) - 0.5 * voxel_size_m)) / voxel_size_m).astype(np.int64)
    dims = ijk.max(axis=0) + 1
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]  # row-major: (x, y, z) order
    order = np.argsort(key, kind="stable")
    k = key[order]
    starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
    counts = np.diff(np.r_[starts, len(k)])
    sums = np.add.reduceat(P[order], starts, axis=0)
    return sums / counts[:, None]


_RANSAC_SCORE_POINTS = 1000  # hypotheses are scored on at most this many points (the refit uses all)
_RANSAC_BATCH = 50
_RANSAC_CONFIDENCE = 0.999


def _ransac_plane(points_xyz: NDArray, settings: PlaneSettings) -> NDArray[np.float64]:
    """RANSAC model (4,) of the largest plane in (N, 3) points; deterministic for ``settings.seed``.

    Vectorized numpy: all ``ransac_iterations`` hypotheses are drawn at once, then scored in
    batches by inlier count (ties: the first) on a fixed subsample, stopping once the best inlier
    fraction w makes the hypotheses scored so far enough for 99.9 % confidence
    (log(0.001) / log(1 - w^3)). open3d's ``segment_plane`` runs its hypotheses on several threads
    and returns run-to-run different planes even with a fixed seed, which breaks "same inputs,
    same results".
    """
    P = np.asarray(points_xyz, float)
    rng = np.random.default_rng(settings.seed)
    S = P[rng.choice(len(P), _RANSAC_SCORE_POINTS, replace=False)] if len(P) > _RANSAC_SCORE_POINTS else P
    idx = rng.integers(0, len(P), size=(settings.ransac_iterations, 3))
    a, u, v = P[idx[:, 0]], P[idx[:, 1]] - P[idx[:, 0]], P[idx[:, 2]] - P[idx[:, 0]]
    n = np.stack(
        [
            u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1],
            u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2],
            u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0],
        ],
        axis=1,
    )
    norm = np.sqrt(np.einsum("ij,ij->i", n, n))
    ok = norm > 1e-12
    drawn = np.arange(1, len(n) + 1)[ok]  # hypotheses drawn up to each usable one
    n, a = n[ok] / norm[ok, None], a[ok]
    d = -np.einsum("ij,ij->i", n, a)
    # scoring in float32 (half the memory traffic); the point-to-plane distances of indoor
    # clouds (< 100 m) keep ~1e-5 m precision there, far below any inlier threshold
    S32, n32, d32 = S.astype(np.float32), n.astype(np.float32), d.astype(np.float32)
    threshold = np.float32(settings.distance_threshold_m)
    best_count, best = -1, np.array([0.0, 0.0, 1.0, 0.0])
    needed_log = np.log(1.0 - _RANSAC_CONFIDENCE)
    for lo in range(0, len(n), _RANSAC_BATCH):
        hi = min(lo + _RANSAC_BATCH, len(n))
        counts = np.count_nonzero(np.abs(S32 @ n32[lo:hi].T + d32[lo:hi]) < threshold, axis=0)
        j = int(np.argmax(counts))
        if counts[j] > best_count:
            best_count, best = int(counts[j]), np.r_[n[lo + j], d[lo + j]]
        w = best_count / len(S)
        if w >= 1.0 or drawn[hi - 1] >= needed_log / np.log(max(1.0 - w**3, 1e-12)):
            break
    return best


def _refit(
    points_xyz: NDArray, model: NDArray, settings: PlaneSettings
) -> tuple[NDArray, PlaneFit | None, float]:
    """Alternate inlier selection (|distance| < band) and refits, from a RANSAC model.

    Returns (inlier indices into points_xyz, fit, the last band in metres) or (empty, None, band)
    when too few inliers remain. The alternation makes the result independent of which near-equal
    RANSAC sample won.

    The first band is ``distance_threshold_m``; from then on it is ``band_sigmas`` robust sigmas
    (1.4826 x the median absolute residual) of the plane's own inliers, within ``[min_band_m,
    max_band_m]``. A fixed band clips a noisy plane's residuals (a depth camera at 3 m has a 25 mm
    sigma against a 40 mm band), so the inlier set, and the fit, follow the RANSAC hypothesis; and it
    takes in the foot of the adjacent surfaces of a sharp one, which tilts its fit.
    """
    n, d = model[:3] / np.linalg.norm(model[:3]), model[3] / np.linalg.norm(model[:3])
    idx = np.zeros(0, np.intp)
    fit = None
    band = settings.distance_threshold_m
    for _ in range(settings.refit_iterations):
        new = np.flatnonzero(np.abs(points_xyz @ n + d) < band)
        if len(new) < max(settings.min_inliers, 4):
            return (np.zeros(0, np.intp), None, band) if fit is None else (idx, fit, band)
        if np.array_equal(new, idx):
            break
        idx = new
        fit = fit_plane(points_xyz[idx])
        n, d = fit.coeffs[:3], fit.coeffs[3]
        if settings.band_sigmas > 0:
            sigma = 1.4826 * float(np.median(np.abs(points_xyz[idx] @ n + d)))
            band = float(np.clip(settings.band_sigmas * sigma, settings.min_band_m, settings.max_band_m))
    return idx, fit, band


def _plane_obs(fit: PlaneFit, sensor: str, stamp_ns: int) -> PlaneObs:
    """PlaneObs record of a fit; extents are 2-sigma half widths along the in-plane axes."""
    if fit.distance_rms_m is not None:  # a fit in range: its sigma2_m2 is along the rays
        r2 = fit.distance_rms_m**2
    else:
        r2 = fit.sigma2_m2 * max(fit.n_points - 3, 1) / fit.n_points
    return PlaneObs(
        sensor=sensor,
        stamp_ns=int(stamp_ns),
        coeffs=fit.coeffs,
        covariance=plane_covariance(fit),
        centroid_xyz=fit.centroid_xyz,
        extent_m=2.0 * np.sqrt(fit.eigenvalues[:2] / fit.n_points),
        n_inliers=fit.n_points,
        rms_m=float(np.sqrt(r2)),
    )


@dataclass(frozen=True)
class _Segment:
    """One RANSAC plane of a cloud: its fit, inlier points (K, 3), in-plane bounds, kept or not."""

    fit: PlaneFit
    points_xyz: NDArray[np.float64]
    lo: NDArray[np.float64]
    hi: NDArray[np.float64]
    kept: bool


def _acceptable(fit: PlaneFit, points_xyz: NDArray, settings: PlaneSettings) -> bool:
    """Wide enough along both in-plane axes, and not seen only at grazing incidence."""
    extent_m = 2.0 * np.sqrt(fit.eigenvalues[:2] / fit.n_points)
    ranges = np.linalg.norm(points_xyz, axis=1)
    sin_incidence = float(np.median(fit.coeffs[3] / np.maximum(ranges, 1e-9)))
    return bool(extent_m[1] >= settings.min_extent_m and sin_incidence >= np.sin(settings.min_incidence_rad))


def _segment(fit: PlaneFit, points_xyz: NDArray, settings: PlaneSettings) -> _Segment:
    uv = (points_xyz - fit.centroid_xyz) @ fit.axes[:, :2]
    return _Segment(fit, points_xyz, uv.min(axis=0), uv.max(axis=0), _acceptable(fit, points_xyz, settings))


def _near_segment(points_xyz: NDArray, seg: _Segment, band_m: float) -> NDArray[np.bool_]:
    """(K,) points within ``band_m`` of a segment's plane and inside its in-plane bounds (+ band)."""
    n, d = seg.fit.coeffs[:3], seg.fit.coeffs[3]
    uv = (points_xyz - seg.fit.centroid_xyz) @ seg.fit.axes[:, :2]
    inside = np.all((uv >= seg.lo - band_m) & (uv <= seg.hi + band_m), axis=1)
    return (np.abs(points_xyz @ n + d) < band_m) & inside


def _without_intersections(
    seg: _Segment, others: list[_Segment], settings: PlaneSettings
) -> tuple[PlaneFit, NDArray[np.float64]]:
    """Refit of ``seg`` without the points it shares with another, non-parallel segment.

    Inliers within the band of another surface near their intersection (the foot of a wall seen in
    the floor's band, the floor's edge in a wall's band) lie on one side of the plane and bias it;
    they are dropped when enough inliers remain. Returns the fit and the points it was fitted to.
    """
    keep = np.ones(len(seg.points_xyz), bool)
    for other in others:
        if abs(float(other.fit.coeffs[:3] @ seg.fit.coeffs[:3])) < np.cos(np.radians(20.0)):
            keep &= ~_near_segment(seg.points_xyz, other, settings.distance_threshold_m)
    if keep.all() or keep.sum() < max(settings.min_inliers, 4):
        return seg.fit, seg.points_xyz
    return fit_plane(seg.points_xyz[keep]), seg.points_xyz[keep]


def _segments(down: NDArray, settings: PlaneSettings) -> list[_Segment]:
    """Repeated RANSAC + refit on the remaining points; every found plane, kept or not.

    The search goes on past ``max_planes`` kept planes (up to twice as many segments) so that the
    smaller surfaces found are known for :func:`_without_intersections`.
    """
    remaining = np.arange(len(down))
    segments: list[_Segment] = []
    for _ in range(2 * settings.max_planes):
        if len(remaining) < max(settings.min_inliers, 4):
            break
        pts = down[remaining]
        idx, fit, band = _refit(pts, _ransac_plane(pts, settings), settings)
        if fit is None:
            break
        segments.append(_segment(fit, pts[idx], settings))
        # the surface's points go with it, also those a narrowed band left out (its noise tails)
        near = np.abs(pts @ fit.coeffs[:3] + fit.coeffs[3]) < max(band, settings.distance_threshold_m)
        remaining = remaining[~near]
    return segments


def extract_planes(
    points_xyz: ArrayLike, sensor: str, stamp_ns: int, settings: PlaneSettings
) -> list[PlaneObs]:
    """Planes in one cloud, largest first.

    points_xyz: (N, 3) metres, sensor frame (deskewed for LiDAR sweeps, see :func:`deskew_points`).
    Steps: voxel-grid averaging; RANSAC for the largest plane among the remaining points;
    least-squares refit with inlier re-selection; the plane is kept when it has ``min_inliers``
    (voxelized) points, its narrower 2-sigma half width reaches ``min_extent_m`` (rejecting thin
    strips such as one LiDAR ring on a wall, which do not determine a plane) and its inliers are not
    seen at grazing incidence (``min_incidence_rad``); its inliers are removed either way. The search
    stops after ``2 * max_planes`` planes or when the largest remaining plane is too small. Each kept
    plane is then refitted without the inliers it shares with another found surface near their
    intersection, in range (``range_weighted``, see the module docstring), and the ``max_planes``
    largest are returned.
    """
    P = np.asarray(points_xyz, float).reshape(-1, 3)
    P = P[np.all(np.isfinite(P), axis=1)]
    down = _voxel_down(P, settings.voxel_size_m) if len(P) else np.zeros((0, 3))
    segments = _segments(down, settings)
    out: list[PlaneObs] = []
    for i, seg in enumerate(segments):
        if seg.kept:
            fit, points = _without_intersections(seg, segments[:i] + segments[i + 1 :], settings)
            if fit is seg.fit or _acceptable(fit, seg.points_xyz, settings):
                if settings.range_weighted:
                    fit = fit_plane(points, True)
                out.append(_plane_obs(fit, sensor, stamp_ns))
    return sorted(out, key=lambda o: -o.n_inliers)[: settings.max_planes]


def deskew_points(
    points_xyz: ArrayLike,
    point_stamps_ns: ArrayLike,
    T_odom_sensor_at: Callable[[NDArray[np.int64]], NDArray[np.float64]],
    ref_stamp_ns: int,
) -> NDArray[np.float64]:
    """Undo the motion during a sweep: every point moved into the sensor frame at ``ref_stamp_ns``.

    points_xyz: (N, 3) sensor frame at each point's own time; point_stamps_ns: (N,) int64.
    T_odom_sensor_at: maps (K,) int64 stamps to (K, 4, 4) sensor poses in any fixed frame. Prefer
    the sensor's own odometry (:meth:`calibtool.frontend.kiss.SensorTrajectory.pose_function`): it
    does not depend on the extrinsic. Wheel odometry through a wrong extrinsic turns the sweep about
    a tilted axis (a 7 degree error tilted the floor by 0.1 degree while turning at 0.8 rad/s).
    Returns (N, 3) float64 ``inv(T(ref)) @ T(t_i) @ p_i``. Poses are evaluated once per distinct stamp.
    """
    P = np.asarray(points_xyz, float).reshape(-1, 3)
    t = np.asarray(point_stamps_ns, np.int64).reshape(-1)
    if len(t) != len(P):
        raise FrontendError(f"deskew needs one stamp per point, got {len(t)} stamps for {len(P)} points")
    uniq, inverse = np.unique(t, return_inverse=True)
    T_ref = np.asarray(T_odom_sensor_at(np.array([ref_stamp_ns], np.int64)), float)[0]
    M = np.linalg.inv(T_ref)[None] @ np.asarray(T_odom_sensor_at(uniq), float)
    return np.einsum("nab,nb->na", M[inverse, :3, :3], P) + M[inverse, :3, 3]
