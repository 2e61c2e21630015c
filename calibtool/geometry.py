"""Rigid-body helpers on 4x4 homogeneous matrices (numpy + scipy only; scipy imported where used).

Conventions (REP-103): ``T_a_b`` maps coordinates in frame ``b`` into frame ``a``
(``p_a = T_a_b @ p_b``). Quaternions are ``quat_xyzw`` (ROS order). Roll, pitch, yaw are the
URDF/ROS fixed-axis angles: ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``. User-facing 6-vectors are
always ordered ``x y z roll pitch yaw``.
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation

PARAM_NAMES_6DOF: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw")


def make_T(rotation: NDArray[np.float64] | Rotation, translation_m: ArrayLike) -> NDArray[np.float64]:
    """4x4 transform from a (3, 3) rotation matrix (or scipy Rotation) and a translation (3,)."""
    T = np.eye(4)
    # a Rotation exists only once scipy's rotations are imported: no import just to ask
    scipy_rotations = sys.modules.get("scipy.spatial.transform")
    is_rotation = scipy_rotations is not None and isinstance(rotation, scipy_rotations.Rotation)
    T[:3, :3] = rotation.as_matrix() if is_rotation else np.asarray(rotation, float)  # type: ignore[union-attr]
    T[:3, 3] = np.asarray(translation_m, float).reshape(3)
    return T


def T_from_xyz_quat(translation_m: ArrayLike, quat_xyzw: ArrayLike) -> NDArray[np.float64]:
    """4x4 transform from a translation (3,) and a quaternion (4,) in xyzw order (normalized here)."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(quat_xyzw, float).reshape(4)
    n = np.linalg.norm(q)
    if not np.isfinite(n) or n < 1e-9:
        raise ValueError(f"quaternion must be finite and non-zero, got {q.tolist()}")
    return make_T(Rotation.from_quat(q / n), translation_m)


def Ts_from_xyz_quat(translations_m: ArrayLike, quats_xyzw: ArrayLike) -> NDArray[np.float64]:
    """(N, 4, 4) transforms from (N, 3) translations and (N, 4) xyzw quaternions (normalized here)."""
    from scipy.spatial.transform import Rotation

    t = np.asarray(translations_m, float).reshape(-1, 3)
    q = np.asarray(quats_xyzw, float).reshape(-1, 4)
    n = np.linalg.norm(q, axis=1)
    bad = ~np.isfinite(n) | (n < 1e-9)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(f"quaternion {k} must be finite and non-zero, got {q[k].tolist()}")
    T = np.zeros((len(q), 4, 4))
    T[:, :3, :3] = Rotation.from_quat(q / n[:, None]).as_matrix()
    T[:, :3, 3] = t
    T[:, 3, 3] = 1.0
    return T


def T_from_xyz_rpy(translation_m: ArrayLike, rpy_rad: ArrayLike) -> NDArray[np.float64]:
    """4x4 transform from a translation (3,) and ROS roll-pitch-yaw (3,) in radians."""
    from scipy.spatial.transform import Rotation

    return make_T(Rotation.from_euler("xyz", np.asarray(rpy_rad, float).reshape(3)), translation_m)


def xyz_quat_from_T(T: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(translation (3,), quat_xyzw (4,)) of a 4x4 transform; the quaternion has w >= 0."""
    from scipy.spatial.transform import Rotation

    T = np.asarray(T, float)
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    if q[3] < 0:
        q = -q
    return T[:3, 3].copy(), q


def xyz_rpy_from_T(T: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(translation (3,), rpy (3,) radians) of a 4x4 transform."""
    from scipy.spatial.transform import Rotation

    T = np.asarray(T, float)
    return T[:3, 3].copy(), Rotation.from_matrix(T[:3, :3]).as_euler("xyz")


def vec6_from_T(T: ArrayLike) -> NDArray[np.float64]:
    """(6,) ``x y z roll pitch yaw`` of a 4x4 transform."""
    t, rpy = xyz_rpy_from_T(T)
    return np.concatenate([t, rpy])


def T_from_vec6(v: ArrayLike) -> NDArray[np.float64]:
    """4x4 transform from ``x y z roll pitch yaw`` (6,)."""
    v = np.asarray(v, float).reshape(6)
    return T_from_xyz_rpy(v[:3], v[3:])


def inv_T(T: ArrayLike) -> NDArray[np.float64]:
    """Inverse of a rigid transform."""
    T = np.asarray(T, float)
    out = np.eye(4)
    R = T[:3, :3]
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def inv_Ts(Ts: ArrayLike) -> NDArray[np.float64]:
    """Inverses of (K, 4, 4) rigid transforms."""
    Ts = np.asarray(Ts, float)
    out = np.zeros_like(Ts)
    Rt = np.transpose(Ts[:, :3, :3], (0, 2, 1))
    out[:, :3, :3] = Rt
    out[:, :3, 3] = -np.einsum("kij,kj->ki", Rt, Ts[:, :3, 3])
    out[:, 3, 3] = 1.0
    return out


def transform_points(T_a_b: ArrayLike, points_b: ArrayLike) -> NDArray[np.float64]:
    """Apply ``T_a_b`` to (N, 3) points in frame b; returns (N, 3) float64 points in frame a."""
    T = np.asarray(T_a_b, float)
    p = np.asarray(points_b, float).reshape(-1, 3)
    return p @ T[:3, :3].T + T[:3, 3]


@overload
def wrap_angle_rad(angle_rad: float, center_rad: float = 0.0) -> float: ...
@overload
def wrap_angle_rad(angle_rad: NDArray[np.float64], center_rad: float = 0.0) -> NDArray[np.float64]: ...


def wrap_angle_rad(
    angle_rad: float | NDArray[np.float64], center_rad: float = 0.0
) -> float | NDArray[np.float64]:
    """Angles (rad) moved by whole turns into ``[center_rad - pi, center_rad + pi)``.

    A float for a float, an array of the same shape for an array.
    """
    wrapped = center_rad + np.mod(np.asarray(angle_rad, float) - center_rad + np.pi, 2.0 * np.pi) - np.pi
    return float(wrapped) if np.ndim(wrapped) == 0 else wrapped


def rotation_angle_rad(R: ArrayLike) -> float:
    """Angle of a (3, 3) rotation matrix, in radians, in [0, pi]."""
    R = np.asarray(R, float)
    c = (np.trace(R) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def pose_error(T_est: ArrayLike, T_ref: ArrayLike) -> tuple[float, float]:
    """(translation error m, rotation error rad) between two transforms."""
    E = inv_T(T_ref) @ np.asarray(T_est, float)
    return float(np.linalg.norm(E[:3, 3])), rotation_angle_rad(E[:3, :3])


def quats_wxyz_from_Ts(Ts: ArrayLike) -> NDArray[np.float64]:
    """(M, 4) unit quaternions, **wxyz** order, of (M, 4, 4) transforms (input of :func:`interpolate_T`)."""
    from scipy.spatial.transform import Rotation

    q_xyzw = Rotation.from_matrix(np.asarray(Ts, float).reshape(-1, 4, 4)[:, :3, :3]).as_quat()
    return q_xyzw[:, [3, 0, 1, 2]]


def _matrices_from_quats_wxyz(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """(K, 3, 3) rotation matrices of (K, 4) unit quaternions in wxyz order."""
    w, x, y, z = q.T
    R = np.empty((len(q), 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - w * z)
    R[:, 0, 2] = 2 * (x * z + w * y)
    R[:, 1, 0] = 2 * (x * y + w * z)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - w * x)
    R[:, 2, 0] = 2 * (x * z - w * y)
    R[:, 2, 1] = 2 * (y * z + w * x)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def interpolate_T(
    stamps_ns: NDArray[np.int64],
    Ts: NDArray[np.float64],
    query_ns: ArrayLike,
    quats_wxyz: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Interpolate (M, 4, 4) poses at sorted ``stamps_ns`` (M,) to ``query_ns`` (K,).

    Translation is linear, rotation is slerp (shortest arc) between the two bracketing poses.
    Queries outside the stamps' span take the end pose (the caller checks the span and reports);
    returns (K, 4, 4). Cost is O(K log M): only the bracketing poses of each query are touched.
    quats_wxyz: the poses' rotations from :func:`quats_wxyz_from_Ts`, for callers that query the
    same poses many times (computed here otherwise).
    """
    stamps_ns = np.asarray(stamps_ns, np.int64)
    q = np.atleast_1d(np.asarray(query_ns, np.int64))
    Ts = np.asarray(Ts, float)
    if len(stamps_ns) == 1:
        return np.repeat(Ts[:1], len(q), axis=0)
    hi = np.clip(np.searchsorted(stamps_ns, q, side="right"), 1, len(stamps_ns) - 1)
    lo = hi - 1
    span = (stamps_ns[hi] - stamps_ns[lo]).astype(float)
    alpha = np.clip((q - stamps_ns[lo]).astype(float) / np.where(span > 0, span, 1.0), 0.0, 1.0)
    if quats_wxyz is None:
        ends = np.unique(np.concatenate([lo, hi]))
        Q = np.zeros((len(Ts), 4))
        Q[ends] = quats_wxyz_from_Ts(Ts[ends])
    else:
        Q = np.asarray(quats_wxyz, float)
    q0, q1 = Q[lo], Q[hi]
    dot = np.einsum("ij,ij->i", q0, q1)
    q1 = np.where(dot[:, None] < 0.0, -q1, q1)
    theta = np.arccos(np.clip(np.abs(dot), 0.0, 1.0))
    sin_theta = np.sin(theta)
    small = sin_theta < 1e-9
    safe = np.where(small, 1.0, sin_theta)
    w0 = np.where(small, 1.0 - alpha, np.sin((1.0 - alpha) * theta) / safe)
    w1 = np.where(small, alpha, np.sin(alpha * theta) / safe)
    qi = w0[:, None] * q0 + w1[:, None] * q1
    qi /= np.linalg.norm(qi, axis=1, keepdims=True)
    out = np.zeros((len(q), 4, 4))
    out[:, 3, 3] = 1.0
    out[:, :3, :3] = _matrices_from_quats_wxyz(qi)
    out[:, :3, 3] = Ts[lo, :3, 3] + alpha[:, None] * (Ts[hi, :3, 3] - Ts[lo, :3, 3])
    return out
