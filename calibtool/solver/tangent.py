"""Conversions between GTSAM's Pose3 tangent and the user-facing ``x y z roll pitch yaw`` (numpy only).

GTSAM perturbs a pose on the right, ``T' = T Exp([omega, v])``, with the tangent ordered
``[omega (3, rad, body axes), v (3, m, body axes)]``. Users read ``[x, y, z]`` (metres, parent
frame) and URDF ``[roll, pitch, yaw]`` (``R = Rz(yaw) Ry(pitch) Rx(roll)``). To first order
``dt = R v`` and ``omega = E(rpy) d_rpy`` with ``E`` the body-rate matrix of the z-y-x angles.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

_MIN_COS_PITCH = 1e-9
ROT = slice(0, 3)
TRANS = slice(3, 6)
POSE_TANGENT_NAMES = ("roll", "pitch", "yaw", "x", "y", "z")
"""The Pose3 tangent's components by name: rotation about, then translation along the body x, y, z
(for small angles the roll, pitch and yaw)."""


def rpy_from_body_rate_matrix(rpy_rad: NDArray[np.float64]) -> NDArray[np.float64]:
    """(3, 3) ``d[roll, pitch, yaw] / d omega_body`` at ``rpy_rad`` (inverse of the body-rate matrix).

    Singular at pitch = +-90 degrees (gimbal lock); cos(pitch) is floored there.
    """
    r, p, _ = rpy_rad
    cr, sr = np.cos(r), np.sin(r)
    cp = np.cos(p)
    cp = np.copysign(max(abs(cp), _MIN_COS_PITCH), cp)
    tp = np.sin(p) / cp
    return np.array([[1.0, sr * tp, cr * tp], [0.0, cr, -sr], [0.0, sr / cp, cr / cp]])


def xyzrpy_from_tangent_jacobian(T: NDArray[np.float64]) -> NDArray[np.float64]:
    """(6, 6) ``d[x, y, z, roll, pitch, yaw] / d[omega, v]`` at pose T (4, 4)."""
    R = np.asarray(T, float)[:3, :3]
    rpy = Rotation.from_matrix(R).as_euler("xyz")
    J = np.zeros((6, 6))
    J[0:3, TRANS] = R
    J[3:6, ROT] = rpy_from_body_rate_matrix(rpy)
    return J


def covariance_xyzrpy(T: NDArray[np.float64], cov_tangent: NDArray[np.float64]) -> NDArray[np.float64]:
    """(6, 6) covariance in ``x y z roll pitch yaw`` from a GTSAM tangent covariance at pose T."""
    J = xyzrpy_from_tangent_jacobian(T)
    return J @ cov_tangent @ J.T


def information_xyzrpy(T: NDArray[np.float64], info_tangent: NDArray[np.float64]) -> NDArray[np.float64]:
    """(6, 6) information in ``x y z roll pitch yaw`` from a GTSAM tangent information at pose T."""
    Jinv = np.linalg.inv(xyzrpy_from_tangent_jacobian(T))
    return Jinv.T @ info_tangent @ Jinv


def isotropic_tangent_sigmas(*, translation_m: float, rotation_rad: float) -> NDArray[np.float64]:
    """(6,) :func:`tangent_sigmas` with one sigma for the three translations and one for the rotations."""
    t, r = translation_m, rotation_rad
    return tangent_sigmas(x_m=t, y_m=t, z_m=t, roll_rad=r, pitch_rad=r, yaw_rad=r)


def tangent_sigmas(
    *, x_m: float, y_m: float, z_m: float, roll_rad: float, pitch_rad: float, yaw_rad: float
) -> NDArray[np.float64]:
    """(6,) sigmas in GTSAM's ``[rot, trans]`` order from named per-axis sigmas.

    The tangent's axes are the pose's own (body) axes: roll/pitch/yaw here mean rotations about
    body x/y/z, x/y/z translations along body axes. For the small motions and relative poses these
    noise models describe (and for isotropic sigmas) that is the same as the URDF angles.
    """
    return np.array([roll_rad, pitch_rad, yaw_rad, x_m, y_m, z_m], dtype=float)
