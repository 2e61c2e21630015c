"""Initial extrinsic of a sensor on a ground robot, and a classic hand-eye baseline.

Hand-eye on planar motion: base motions ``A_k`` (wheel odometry, rotations about z only) and sensor
motions ``B_k`` satisfy ``A_k X = X B_k`` with ``X = T_base_sensor``. Planar motion leaves z
unobservable and makes the classic solvers degenerate (DOMAIN_NOTES: OpenCV's methods are off by
metres and tens of degrees). The rotation is split as ``R_X = Rz(psi) R0`` where ``R0`` is any
rotation taking the base's up axis seen in the sensor frame, ``u = R_X^T z``, onto z:

1. ``u`` (hence roll and pitch, which ``u`` alone fixes in ``R = Rz(yaw) Ry(pitch) Rx(roll)``) and z:
   from the floor seen by the sensor (normal = ``u``, offset = the sensor's height above the
   floor); without a floor, ``u`` from the rotation axes: ``rotvec(B_k) = theta_k u`` with
   ``theta_k`` the base's signed turn, so ``u`` is the normalized ``sum theta_k rotvec(B_k)``.
2. psi (= a yaw shift) and x, y from the planar translation coupling (CamOdoCal's planar
   hand-eye): with ``b_k`` the xy part of ``R0 t_Bk`` and ``a_k`` that of ``t_Ak``,
   ``(R_Ak - I) t_xy - Rz(psi) b_k + a_k = 0``, linear in ``(t_x, t_y, cos psi, sin psi)``. Solved by
   RANSAC over pairs of pairs, then robust (Huber) least squares on the inliers with a weak prior
   towards the nominal extrinsic, which fixes only the directions the data leave free.

Each parameter gets a data-only sigma and a status: straight driving fixes yaw (the direction of
travel) but not x, y; spinning in place fixes the lever arm's length but ties its azimuth to yaw.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from calibtool.errors import FrontendError
from calibtool.frontend.floor import SensorFloor
from calibtool.frontend.motion import MotionPairs, rotvecs
from calibtool.frontend.settings import HandEyeSettings
from calibtool.geometry import PARAM_NAMES_6DOF, make_T, wrap_angle_rad, xyz_rpy_from_T


class ParamStatus(str, enum.Enum):
    """How well the data alone determine a parameter (same words as ``result.json``)."""

    OBSERVABLE = "observable"
    WEAK = "weak"
    UNOBSERVABLE = "unobservable"


@dataclass(frozen=True)
class HandEyeInit:
    """An initial ``T_base_sensor`` (4, 4) and what the data determined of it.

    status, sigma (data-only, m or rad; inf when free) and source (``floor``, ``rotation_axis``,
    ``planar_coupling``, ``nominal``) are keyed by ``x y z roll pitch yaw``. n_pairs: pairs given;
    n_inliers: pairs the planar coupling kept. axis_floor_angle_rad: angle between the up axis from
    rotations and the floor normal when both exist (a check of the floor pick), else NaN.
    """

    T_base_sensor: NDArray[np.float64]
    status: dict[str, ParamStatus]
    sigma: dict[str, float]
    source: dict[str, str]
    n_pairs: int
    n_inliers: int
    axis_floor_angle_rad: float


def _rz2(psi: float) -> NDArray[np.float64]:
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s], [s, c]])


def _planar(pairs: MotionPairs) -> tuple[NDArray, NDArray]:
    """Signed base turns theta (K,) and base planar translations a (K, 2) of the pairs."""
    A = pairs.T_base_pairs
    return np.arctan2(A[:, 1, 0], A[:, 0, 0]), A[:, :2, 3]


def consistent_pairs(pairs: MotionPairs, settings: HandEyeSettings) -> NDArray[np.bool_]:
    """(K,) pairs whose sensor rotation angle matches the base turn (the sensor odometry worked)."""
    theta, _ = _planar(pairs)
    ang_b = np.linalg.norm(rotvecs(pairs.T_sensor_pairs[:, :3, :3]), axis=1)
    return (np.abs(ang_b - np.abs(theta)) <= settings.max_rotation_disagreement_rad) & (
        np.abs(theta) <= settings.max_pair_rotation_rad
    )


def up_from_rotations(pairs: MotionPairs, settings: HandEyeSettings) -> tuple[NDArray, float] | None:
    """The base's up axis in the sensor frame (3,) from turning pairs, and its sigma (rad).

    None with fewer than 3 pairs turning at least ``min_turn_rad``. Outlying pairs are gated out
    in three rounds at 3 robust sigmas.
    """
    theta, _ = _planar(pairs)
    use = consistent_pairs(pairs, settings) & (np.abs(theta) >= settings.min_turn_rad)
    if use.sum() < 3:
        return None
    th, r = theta[use], rotvecs(pairs.T_sensor_pairs[use, :3, :3])
    keep = np.ones(len(th), bool)
    for _ in range(3):
        u = th[keep] @ r[keep]
        u /= np.linalg.norm(u)
        res = np.linalg.norm(r - th[:, None] * u, axis=1)
        sigma = max(1.4826 * float(np.median(res[keep])) / np.sqrt(2.0), settings.noise_floor_rad)
        keep = res <= 3.0 * np.sqrt(2.0) * sigma
        if keep.sum() < 3:
            return None
    u = th[keep] @ r[keep]
    return u / np.linalg.norm(u), sigma / float(np.sqrt(th[keep] @ th[keep]))


def leveling_rotation(up_sensor: ArrayLike) -> NDArray[np.float64]:
    """(3, 3) the smallest rotation ``R0`` with ``R0 @ up_sensor = z``."""
    u = np.asarray(up_sensor, float) / np.linalg.norm(up_sensor)
    z = np.array([0.0, 0.0, 1.0])
    v, c = np.cross(u, z), float(u @ z)
    if c < -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1.0 + c)


def _coupling_rows(theta: NDArray, b: NDArray) -> NDArray:
    """(K, 2, 4) rows of the linear planar hand-eye in (t_x, t_y, cos psi, sin psi)."""
    c, s = np.cos(theta), np.sin(theta)
    rows = np.zeros((len(theta), 2, 4))
    rows[:, 0, 0], rows[:, 0, 1], rows[:, 1, 0], rows[:, 1, 1] = c - 1, -s, s, c - 1
    rows[:, 0, 2], rows[:, 0, 3], rows[:, 1, 2], rows[:, 1, 3] = -b[:, 0], b[:, 1], -b[:, 1], -b[:, 0]
    return rows


def _coupling_residuals(p: NDArray, theta: NDArray, a: NDArray, b: NDArray) -> NDArray:
    """(K, 2) ``(R_A - I) t - Rz(psi) b + a`` at p = (t_x, t_y, psi)."""
    c, s = np.cos(theta), np.sin(theta)
    t = p[:2]
    rot_t = np.stack([(c - 1) * t[0] - s * t[1], s * t[0] + (c - 1) * t[1]], axis=1)
    return rot_t - b @ _rz2(p[2]).T + a


def _ransac_coupling(
    theta: NDArray, a: NDArray, b: NDArray, settings: HandEyeSettings
) -> tuple[NDArray, NDArray]:
    """Best (t_x, t_y, psi) hypothesis from pairs of pairs, and its (K,) inlier mask."""
    K = len(theta)
    rng = np.random.default_rng(settings.seed)
    rows = _coupling_rows(theta, b)
    picks = np.sort(rng.random((settings.ransac_iterations, K)).argsort(axis=1)[:, :2], axis=1)
    Ms = rows[picks].reshape(-1, 4, 4)
    rhs = -a[picks].reshape(-1, 4)
    v = np.einsum("hij,hj->hi", np.linalg.pinv(Ms), rhs)
    best, best_p, best_count = np.ones(K, bool), np.zeros(3), -1
    for h in range(len(v)):
        if not 0.5 < np.hypot(v[h, 2], v[h, 3]) < 2.0:
            continue
        p = np.r_[v[h, :2], np.arctan2(v[h, 3], v[h, 2])]
        inl = np.linalg.norm(_coupling_residuals(p, theta, a, b), axis=1) <= settings.ransac_threshold_m
        if inl.sum() > best_count:
            best, best_p, best_count = inl, p, int(inl.sum())
    return best_p, best


def _refine_coupling(
    p0: NDArray, theta: NDArray, a: NDArray, b: NDArray, prior: NDArray, sigma_m: float, s: HandEyeSettings
) -> NDArray:
    """Huber least squares of the coupling (whitened by sigma_m) plus the weak prior on p."""

    def fun(p: NDArray) -> NDArray:
        dp = p - prior
        dp[2] = wrap_angle_rad(dp[2])
        w = np.r_[s.prior_sigma_m, s.prior_sigma_m, s.prior_sigma_rad]
        return np.r_[_coupling_residuals(p, theta, a, b).ravel() / sigma_m, dp / w]

    return least_squares(fun, p0, loss="huber", f_scale=2.0, method="trf").x


def _predicted_b(p: NDArray, theta: NDArray, a: NDArray) -> NDArray:
    """(K, 2) sensor translations the model predicts at p: ``Rz(-psi) ((R_A - I) t + a)``."""
    return (_coupling_residuals(p, theta, a, np.zeros_like(a))) @ _rz2(p[2])


def _coupling_jacobian(p: NDArray, theta: NDArray, b: NDArray) -> NDArray:
    """(2K, 3) Jacobian of the coupling residuals w.r.t. (t_x, t_y, psi).

    Evaluated at the predicted ``b`` (:func:`_predicted_b`), it gives the expected information,
    which keeps exact null directions exact (spinning in place: lever-arm azimuth with yaw) instead
    of letting measurement noise fake information along them.
    """
    c, s = np.cos(theta), np.sin(theta)
    J = np.zeros((len(theta), 2, 3))
    J[:, 0, 0], J[:, 0, 1], J[:, 1, 0], J[:, 1, 1] = c - 1, -s, s, c - 1
    dR = np.array([[-np.sin(p[2]), -np.cos(p[2])], [np.cos(p[2]), -np.sin(p[2])]])
    J[:, :, 2] = -b @ dR.T
    return J.reshape(-1, 3)


def _sigmas(J: NDArray, sigma: float) -> NDArray:
    """Marginal sigmas (n,) of ``sigma^2 (J^T J)^-1``; inf for parameters in a null direction."""
    H = J.T @ J
    w, V = np.linalg.eigh(H)
    null = w <= 1e-12 * max(float(w.max()), 1e-300)
    var = (V[:, ~null] ** 2) @ (1.0 / w[~null]) * sigma**2
    free = np.any(np.abs(V[:, null]) > 1e-6, axis=1) if null.any() else np.zeros(len(w), bool)
    return np.where(free, np.inf, np.sqrt(var))


@dataclass(frozen=True)
class _Coupling:
    """Planar coupling solution: p = (t_x, t_y, psi), sigmas (3,), inlier mask (K,)."""

    p: NDArray[np.float64]
    sigma: NDArray[np.float64]
    inliers: NDArray[np.bool_]


def solve_planar_coupling(
    pairs: MotionPairs, R0: NDArray, prior: NDArray, settings: HandEyeSettings
) -> _Coupling:
    """(t_x, t_y, psi) of ``X = [Rz(psi) R0 | t]`` from the pairs' translations (module docstring).

    prior: (3,) nominal (t_x, t_y, psi), used as the weak prior and returned (with infinite sigmas)
    when fewer than 2 pairs, or fewer than ``min_inlier_fraction`` of the consistent ones, agree.
    """
    ok = consistent_pairs(pairs, settings)
    theta, a = _planar(pairs)
    b = (pairs.T_sensor_pairs[:, :3, 3] @ R0.T)[:, :2]
    if ok.sum() < 2:
        return _Coupling(prior.copy(), np.full(3, np.inf), np.zeros(len(pairs), bool))
    idx = np.flatnonzero(ok)
    p, mask_ransac = _ransac_coupling(theta[idx], a[idx], b[idx], settings)
    inl = idx[mask_ransac]
    for _ in range(3):
        sigma = _robust_sigma(_coupling_residuals(p, theta[inl], a[inl], b[inl]), settings.noise_floor_m)
        p = _refine_coupling(p, theta[inl], a[inl], b[inl], prior, sigma, settings)
        res = np.linalg.norm(_coupling_residuals(p, theta[idx], a[idx], b[idx]), axis=1)
        inl = idx[res <= max(settings.ransac_threshold_m, 3.0 * np.sqrt(2.0) * sigma)]
    if len(inl) < max(2.0, settings.min_inlier_fraction * len(idx)):
        return _Coupling(prior.copy(), np.full(3, np.inf), np.zeros(len(pairs), bool))
    sigma = _robust_sigma(_coupling_residuals(p, theta[inl], a[inl], b[inl]), settings.noise_floor_m)
    mask = np.zeros(len(pairs), bool)
    mask[inl] = True
    return _Coupling(
        p, _sigmas(_coupling_jacobian(p, theta[inl], _predicted_b(p, theta[inl], a[inl])), sigma), mask
    )


def _robust_sigma(res: NDArray, floor: float) -> float:
    """Per-component sigma of residuals (K, 2) from their median absolute value, at least ``floor``."""
    if res.size == 0:
        return floor
    return max(1.4826 * float(np.median(np.abs(res))), floor)


def _status(sigma: float, observable: float, weak: float) -> ParamStatus:
    if sigma <= observable:
        return ParamStatus.OBSERVABLE
    return ParamStatus.WEAK if sigma <= weak else ParamStatus.UNOBSERVABLE


def _psi_of(R: NDArray, R0: NDArray) -> float:
    """Yaw shift psi with ``Rz(psi) R0`` closest to R."""
    M = R @ R0.T
    return float(np.arctan2(M[1, 0] - M[0, 1], M[0, 0] + M[1, 1]))


def _up_vector(
    pairs: MotionPairs, settings: HandEyeSettings, floor: SensorFloor | None, R_nom: NDArray
) -> tuple[NDArray, float, str, float]:
    """(up axis in the sensor frame, its sigma rad, source, axis-floor angle rad or NaN)."""
    axis = up_from_rotations(pairs, settings)
    check = float("nan")
    if floor is not None:
        u = floor.coeffs_sensor[:3]
        if axis is not None:
            check = float(np.arccos(np.clip(axis[0] @ u, -1.0, 1.0)))
        sig = max(1.4826 * floor.spread_rad / np.sqrt(floor.n_frames), settings.noise_floor_rad / 10)
        return u, sig, "floor", check
    if axis is not None:
        return axis[0], axis[1], "rotation_axis", check
    return R_nom.T @ np.array([0.0, 0.0, 1.0]), float("inf"), "nominal", check


def init_extrinsic(
    pairs: MotionPairs,
    settings: HandEyeSettings,
    floor: SensorFloor | None = None,
    floor_z_base_m: float = 0.0,
    T_base_sensor_nominal: ArrayLike | None = None,
) -> HandEyeInit:
    """Initial ``T_base_sensor`` from motion pairs (and the floor, when the sensor sees it).

    pairs: see :func:`calibtool.frontend.motion.make_motion_pairs` (baselines of 1-2 s).
    floor: :func:`calibtool.frontend.floor.find_floor_in_sensor`; gives roll, pitch and
    ``z = floor_z_base_m + height``. T_base_sensor_nominal: (4, 4) the log's guess, used only where
    the data leave a parameter free (identity when None).
    """
    X_nom = np.eye(4) if T_base_sensor_nominal is None else np.asarray(T_base_sensor_nominal, float)
    u, sig_u, src_u, check = _up_vector(pairs, settings, floor, X_nom[:3, :3])
    R0 = leveling_rotation(u)
    prior = np.r_[X_nom[:2, 3], _psi_of(X_nom[:3, :3], R0)]
    cp = solve_planar_coupling(pairs, R0, prior, settings)
    z = floor_z_base_m + float(floor.coeffs_sensor[3]) if floor is not None else float(X_nom[2, 3])
    X = make_T(_rz2_3(cp.p[2]) @ R0, [cp.p[0], cp.p[1], z])
    sig_z = max(1.4826 * floor.spread_m / np.sqrt(floor.n_frames), 1e-4) if floor else np.inf
    sigma = dict(
        zip(PARAM_NAMES_6DOF, [cp.sigma[0], cp.sigma[1], sig_z, sig_u, sig_u, cp.sigma[2]], strict=True)
    )
    status = {
        k: _status(v, settings.observable_sigma_m, settings.weak_sigma_m)
        if k in ("x", "y", "z")
        else _status(v, settings.observable_sigma_rad, settings.weak_sigma_rad)
        for k, v in sigma.items()
    }
    source = {k: "planar_coupling" for k in ("x", "y", "yaw")} | {"z": "floor" if floor else "nominal"}
    source |= {"roll": src_u, "pitch": src_u}
    source = {
        k: ("nominal" if status[k] is ParamStatus.UNOBSERVABLE else source[k]) for k in PARAM_NAMES_6DOF
    }
    return HandEyeInit(X, status, sigma, source, len(pairs), int(cp.inliers.sum()), check)


def _rz2_3(psi: float) -> NDArray[np.float64]:
    """(3, 3) rotation about z by psi."""
    R = np.eye(3)
    R[:2, :2] = _rz2(psi)
    return R


_OPENCV_METHODS = ("tsai", "park", "horaud", "andreff", "daniilidis")


@dataclass(frozen=True)
class OpenCVHandEye:
    """``cv2.calibrateHandEye`` result: T_base_sensor (4, 4), all NaN when OpenCV failed (failure
    then holds its message)."""

    T_base_sensor: NDArray[np.float64]
    failure: str | None


def opencv_hand_eye(
    T_base_pairs: ArrayLike, T_sensor_pairs: ArrayLike, method: str = "park"
) -> OpenCVHandEye:
    """Classic hand-eye (for the benchmark table): ``A_k X = X B_k`` by OpenCV.

    T_base_pairs (K, 4, 4) base motions, T_sensor_pairs (K, 4, 4) sensor motions. OpenCV wants
    absolute poses; the pairs are stacked from one virtual start (gripper = base, camera = sensor,
    target = the sensor's pose at that start): ``T_gripper2base = A_k``, ``T_target2cam = B_k^-1``,
    plus the identity. Any two of these differ by a motion that also satisfies ``A X = X B``.
    method: one of tsai, park, horaud, andreff, daniilidis. OpenCV errors (it raises on planar
    data with some methods) are returned as ``failure`` with a NaN transform, as are NaN outputs.
    Raises FrontendError when OpenCV (the optional extra ``baseline``) is not installed.
    """
    try:
        import cv2
    except ModuleNotFoundError as err:
        if err.name != "cv2":  # cv2 is there but something it imports is not: say that, unchanged
            raise
        raise FrontendError(
            "the OpenCV hand-eye baseline needs the cv2 module, which is not installed; install "
            "the extra with: pip install 'calibtool[baseline]'"
        ) from err

    if method not in _OPENCV_METHODS:
        raise ValueError(f"method must be one of {', '.join(_OPENCV_METHODS)}, got {method!r}")
    A = np.concatenate([np.eye(4)[None], np.asarray(T_base_pairs, float).reshape(-1, 4, 4)])
    B_inv = np.linalg.inv(
        np.concatenate([np.eye(4)[None], np.asarray(T_sensor_pairs, float).reshape(-1, 4, 4)])
    )
    flag = getattr(cv2, f"CALIB_HAND_EYE_{method.upper()}")
    try:
        R, t = cv2.calibrateHandEye(
            list(A[:, :3, :3]),
            list(A[:, :3, 3:]),
            list(B_inv[:, :3, :3]),
            list(B_inv[:, :3, 3:]),
            method=flag,
        )
    except cv2.error as err:
        return OpenCVHandEye(np.full((4, 4), np.nan), f"OpenCV {method}: {' '.join(str(err).split())}")
    X = make_T(np.asarray(R, float), np.asarray(t, float).reshape(3))
    if not np.all(np.isfinite(X)):
        return OpenCVHandEye(np.full((4, 4), np.nan), f"OpenCV {method} returned non-finite values")
    return OpenCVHandEye(X, None)


def rpy_summary(T_base_sensor: ArrayLike) -> dict[str, float]:
    """``x y z roll pitch yaw`` of a transform as a dict (m, rad), for reports and tests."""
    t, rpy = xyz_rpy_from_T(T_base_sensor)
    return dict(zip(PARAM_NAMES_6DOF, [*t.tolist(), *rpy.tolist()], strict=True))
