"""Lines in one 2D laser scan, each the trace of a vertical plane, as plane observations.

A horizontal scan cuts a wall (any surface standing on the floor) along a line: the line defines the
plane through it that is perpendicular to the scan plane, ``coeffs = [n_x, n_y, 0, d]`` in the scan
frame with the unit normal ``n = (n_x, n_y, 0)`` in the scan plane, signed so that ``d >= 0`` (the
:class:`~calibtool.model.PlaneObs` convention). The scan measures two of the plane's three degrees of
freedom: the normal's turn within the scan plane and the offset. The third, the plane's tilt about
the line, it does not see at all.

Covariance. With the normal perturbed as ``n' = n + u dtheta_u + e_z dtheta_z`` (``u`` the line's
unit direction, ``e_z`` the scan plane's normal) and ``d' = d + dd``, the residual of inlier ``p_i``
is ``r_i = n'. p_i + d'`` with ``p_i . e_z = 0``: its Jacobian is ``[p_i . u, 0, 1]``. The line fit
(variance ``sigma^2 = sum r_i^2 / (N - 2)``) gives the information of ``(dtheta_u, dd)``,

    H = [[lambda + N (c . u)^2, N c . u],
         [N c . u,              N      ]] / sigma^2

(``c`` the inliers' centroid, ``lambda`` their scatter along the line), and ``dtheta_z`` gets the
variance ``tilt_sigma_rad^2`` of :class:`~calibtool.frontend.settings.LineSettings`: not measured,
so a landmark seen by 3D sensors too takes its tilt from them, and one seen by the laser alone stays
vertical in the laser's frame. The (4, 4) covariance of the coefficients is ``G C3 G^T`` with
``G = [[u, e_z, 0], [0, 0, 1]]`` (rank 3), as for :mod:`calibtool.frontend.planes`.

Extraction: repeated RANSAC on the remaining points (pairs of points as hypotheses, scored by inlier
count), least-squares refits with inlier re-selection, then the inliers are split where consecutive
ones (along the line) lie more than ``max_gap_m`` apart: each run with ``min_inliers`` points, a
2-sigma half length of ``min_length_m`` and beams not grazing it (``min_incidence_rad``) is a line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibtool.errors import FrontendError
from calibtool.frontend.settings import LineSettings
from calibtool.model import PlaneObs

SCAN_UNSEEN_REASON = "a horizontal 2D scan sees no height or tilt"
"""Why a 2D laser's z, roll and pitch are held at their guess (``SCAN_UNSEEN_PARAMS``)."""
SCAN_UNSEEN_PARAMS: dict[str, str] = {
    "z": SCAN_UNSEEN_REASON,
    "roll": SCAN_UNSEEN_REASON,
    "pitch": SCAN_UNSEEN_REASON,
}
"""The pose parameters (``x y z roll pitch yaw`` names) of a 2D laser that its scans do not
determine, with the reason: held at the guess, reported 'not_estimated'."""

_RANSAC_SCORE_POINTS = 1000
_RANSAC_BATCH = 50
_RANSAC_CONFIDENCE = 0.999


@dataclass(frozen=True)
class LineFit:
    """Least-squares line of 2D points: unit ``normal_xy`` (2,) and ``d`` (``n . p + d = 0``, ``d >= 0``),
    unit ``direction_xy`` (2,), ``centroid_xy`` (2,), scatter along the line ``spread_m2`` (m^2,
    summed over points), n_points, residual variance ``sigma2_m2 = sum r^2 / (N - 2)``."""

    normal_xy: NDArray[np.float64]
    d_m: float
    direction_xy: NDArray[np.float64]
    centroid_xy: NDArray[np.float64]
    spread_m2: float
    n_points: int
    sigma2_m2: float


def fit_line(points_xy: ArrayLike) -> LineFit:
    """Total least-squares line of (N >= 3, 2) points, signed so that ``d >= 0``."""
    P = np.asarray(points_xy, float).reshape(-1, 2)
    if len(P) < 3:
        raise FrontendError(f"a line fit needs at least 3 points, got {len(P)}")
    c = P.mean(axis=0)
    Q = P - c
    w, V = np.linalg.eigh(Q.T @ Q)  # ascending: V[:, 0] the normal, V[:, 1] the direction
    n, u = V[:, 0].copy(), V[:, 1].copy()
    d = -float(n @ c)
    if d < 0:
        n, d = -n, -d
    r = Q @ n
    return LineFit(n, d, u, c, float(max(w[1], 0.0)), len(P), float(r @ r / max(len(P) - 2, 1)))


def line_plane_covariance(fit: LineFit, tilt_sigma_rad: float) -> NDArray[np.float64]:
    """(4, 4) covariance of the vertical plane ``[n_x, n_y, 0, d]`` of ``fit`` (module docstring)."""
    N = float(fit.n_points)
    cu = float(fit.centroid_xy @ fit.direction_xy)
    H = np.array([[fit.spread_m2 + N * cu * cu, N * cu], [N * cu, N]])
    cov2 = np.linalg.inv(H) * fit.sigma2_m2
    cov3 = np.zeros((3, 3))
    cov3[np.ix_([0, 2], [0, 2])] = cov2
    cov3[1, 1] = tilt_sigma_rad**2
    G = np.zeros((4, 3))
    G[:2, 0] = fit.direction_xy
    G[2, 1] = 1.0
    G[3, 2] = 1.0
    cov = G @ cov3 @ G.T
    return 0.5 * (cov + cov.T)


def _ransac_line(
    P: NDArray[np.float64], settings: LineSettings, rng: np.random.Generator
) -> NDArray[np.float64]:
    """RANSAC model ``[n_x, n_y, d]`` of the line with most inliers among (N, 2) points."""
    S = P[rng.choice(len(P), _RANSAC_SCORE_POINTS, replace=False)] if len(P) > _RANSAC_SCORE_POINTS else P
    idx = rng.integers(0, len(P), size=(settings.ransac_iterations, 2))
    a, v = P[idx[:, 0]], P[idx[:, 1]] - P[idx[:, 0]]
    norm = np.linalg.norm(v, axis=1)
    ok = norm > 1e-9
    drawn = np.arange(1, len(v) + 1)[ok]
    n = np.stack([-v[ok, 1], v[ok, 0]], axis=1) / norm[ok, None]
    d = -np.einsum("ij,ij->i", n, a[ok])
    best_count, best = -1, np.array([1.0, 0.0, 0.0])
    needed_log = np.log(1.0 - _RANSAC_CONFIDENCE)
    for lo in range(0, len(n), _RANSAC_BATCH):
        hi = min(lo + _RANSAC_BATCH, len(n))
        counts = np.count_nonzero(np.abs(S @ n[lo:hi].T + d[lo:hi]) < settings.distance_threshold_m, axis=0)
        j = int(np.argmax(counts))
        if counts[j] > best_count:
            best_count, best = int(counts[j]), np.r_[n[lo + j], d[lo + j]]
        w = best_count / len(S)
        if w >= 1.0 or drawn[hi - 1] >= needed_log / np.log(max(1.0 - w**2, 1e-12)):
            break
    return best


def _refit(P: NDArray[np.float64], model: NDArray[np.float64], settings: LineSettings) -> NDArray[np.intp]:
    """Inlier indices into P after alternating inlier selection and least-squares refits."""
    n, d = model[:2], model[2]
    idx = np.zeros(0, np.intp)
    for _ in range(settings.refit_iterations):
        new = np.flatnonzero(np.abs(P @ n + d) < settings.distance_threshold_m)
        if len(new) < 3 or np.array_equal(new, idx):
            return new if len(new) >= 3 else np.zeros(0, np.intp)
        idx = new
        fit = fit_line(P[idx])
        n, d = fit.normal_xy, fit.d_m
    return idx


def _runs(P: NDArray[np.float64], idx: NDArray[np.intp], max_gap_m: float) -> list[NDArray[np.intp]]:
    """``idx`` split where consecutive inliers along their line are more than ``max_gap_m`` apart."""
    fit = fit_line(P[idx])
    s = (P[idx] - fit.centroid_xy) @ fit.direction_xy
    order = np.argsort(s, kind="stable")
    cuts = np.flatnonzero(np.diff(s[order]) > max_gap_m) + 1
    return [idx[part] for part in np.split(order, cuts)]


def _line_obs(fit: LineFit, z_m: float, sensor: str, stamp_ns: int, settings: LineSettings) -> PlaneObs:
    N = fit.n_points
    return PlaneObs(
        sensor=sensor,
        stamp_ns=int(stamp_ns),
        coeffs=np.array([fit.normal_xy[0], fit.normal_xy[1], 0.0, fit.d_m]),
        covariance=line_plane_covariance(fit, settings.tilt_sigma_rad),
        centroid_xyz=np.array([fit.centroid_xy[0], fit.centroid_xy[1], z_m]),
        extent_m=np.array([2.0 * np.sqrt(fit.spread_m2 / N), 0.0]),
        n_inliers=N,
        rms_m=float(np.sqrt(fit.sigma2_m2 * max(N - 2, 1) / N)),
    )


def _acceptable(fit: LineFit, P: NDArray[np.float64], settings: LineSettings) -> bool:
    half_length = 2.0 * np.sqrt(fit.spread_m2 / fit.n_points)
    sin_incidence = float(np.median(fit.d_m / np.maximum(np.linalg.norm(P, axis=1), 1e-9)))
    return bool(
        fit.n_points >= settings.min_inliers
        and half_length >= settings.min_length_m
        and sin_incidence >= np.sin(settings.min_incidence_rad)
    )


def extract_lines(
    points_xyz: ArrayLike, sensor: str, stamp_ns: int, settings: LineSettings
) -> list[PlaneObs]:
    """Vertical planes of the lines in one scan, most inliers first (see the module docstring).

    points_xyz: (N, 3) metres in the scan frame (z = 0 up to deskewing), deskewed. The search stops
    after ``2 * max_lines`` RANSAC lines or when the best remaining one has fewer than
    ``min_inliers`` points; the ``max_lines`` largest kept lines are returned.
    """
    P3 = np.asarray(points_xyz, float).reshape(-1, 3)
    P3 = P3[np.all(np.isfinite(P3), axis=1)]
    P = P3[:, :2]
    rng = np.random.default_rng(settings.seed)
    remaining = np.arange(len(P))
    out: list[PlaneObs] = []
    for _ in range(2 * settings.max_lines):
        if len(remaining) < settings.min_inliers:
            break
        pts = P[remaining]
        idx = _refit(pts, _ransac_line(pts, settings, rng), settings)
        if len(idx) < settings.min_inliers:
            break
        for run in _runs(pts, idx, settings.max_gap_m):
            if len(run) < max(settings.min_inliers, 3):
                continue
            fit = fit_line(pts[run])
            if _acceptable(fit, pts[run], settings):
                z = float(P3[remaining[run], 2].mean())
                out.append(_line_obs(fit, z, sensor, stamp_ns, settings))
        remaining = np.delete(remaining, idx)
    return sorted(out, key=lambda o: -o.n_inliers)[: settings.max_lines]
