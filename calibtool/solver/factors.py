"""Custom factors of the SCLAM graph: module-level error functions bound with ``functools.partial``.

Each error function has GTSAM's ``CustomFactor`` signature ``(this, values, H) -> error`` and fills
``H`` (one Jacobian per key, w.r.t. GTSAM's right-perturbation tangent) from GTSAM's own chain
rules (``compose``/``between``/``transform``/``errorVector``/``localCoordinates`` with H arguments).
Frames: ``x`` = T_odom_base (Pose3), ``phi`` = T_base_sensor (Pose3), ``l`` = plane in odom
(OrientedPlane3, ``n . p + d = 0``), ``omega`` = odometry bias vector.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial

import gtsam
import numpy as np
from numpy.typing import NDArray

from calibtool.solver.odometry import OdometryIntegrator
from calibtool.solver.problem import TimeShiftTable

JacobianList = list[NDArray[np.float64]] | None
ErrorFn = Callable[[gtsam.CustomFactor, gtsam.Values, JacobianList], NDArray[np.float64]]


def _zeros(rows: int, cols: int) -> NDArray[np.float64]:
    return np.zeros((rows, cols), order="F")


def plane_error(
    measured: gtsam.OrientedPlane3, this: gtsam.CustomFactor, values: gtsam.Values, H: JacobianList
) -> NDArray[np.float64]:
    """Keys (x, phi, l). Error (3,) = ``measured.errorVector(l.transform(x * phi))``.

    The landmark is brought into the sensor frame through T_odom_sensor = x * phi and compared to
    the measured sensor-frame plane in the measured normal's Unit3 tangent basis (2 components,
    rad) and distance (``d_measured - d_predicted``, m).
    """
    kx, ke, kl = this.keys()
    x, phi, lm = values.atPose3(kx), values.atPose3(ke), values.atOrientedPlane3(kl)
    if H is None:
        return measured.errorVector(lm.transform(x.compose(phi)))
    Hc_x, Hc_e = _zeros(6, 6), _zeros(6, 6)
    T_odom_sensor = x.compose(phi, Hc_x, Hc_e)
    return _plane_error_seen_from(measured, lm, T_odom_sensor, H, [(0, Hc_x), (1, Hc_e)], 2)


def _plane_error_seen_from(
    measured: gtsam.OrientedPlane3,
    lm: gtsam.OrientedPlane3,
    T_odom_sensor: gtsam.Pose3,
    H: list[NDArray[np.float64]],
    pose_jacobians: list[tuple[int, NDArray[np.float64]]],
    landmark_slot: int,
) -> NDArray[np.float64]:
    """The plane error of ``lm`` seen from ``T_odom_sensor``; fills ``H[slot] = dE/dT @ J`` for
    each ``(slot, J = dT/dkey)`` and the landmark's Jacobian at ``landmark_slot``."""
    Ht_l, Ht_T = _zeros(3, 3), _zeros(3, 6)
    predicted = lm.transform(T_odom_sensor, Ht_l, Ht_T)
    He_m, He_p = _zeros(3, 3), _zeros(3, 3)
    err = measured.errorVector(predicted, He_m, He_p)
    A = He_p @ Ht_T
    for slot, J in pose_jacobians:
        H[slot] = A @ J
    H[landmark_slot] = He_p @ Ht_l
    return err


_EYE6 = np.eye(6)


def _shift(
    table: TimeShiftTable, i: int, tau_s: float, with_derivative: bool = True
) -> tuple[gtsam.Pose3, NDArray[np.float64] | None]:
    """``Delta_i(tau)`` as a Pose3 and its right-tangent derivative (6, 1) ``[rot, trans]`` per
    second (None unless ``with_derivative``)."""
    (dx, dy, th), (vx, vy, w) = table.at(i, tau_s)
    delta = gtsam.Pose3(gtsam.Rot3.Rz(th), np.array([dx, dy, 0.0]))
    if not with_derivative:
        return delta, None
    c, s = math.cos(th), math.sin(th)
    return delta, np.array([0.0, 0.0, w, c * vx + s * vy, -s * vx + c * vy, 0.0]).reshape(6, 1)


def _sensor_pose(
    x: gtsam.Pose3, phi: gtsam.Pose3, table: TimeShiftTable, i: int, tau_s: float, H: bool
) -> tuple[gtsam.Pose3, list[NDArray[np.float64]]]:
    """T_odom_sensor = x * Delta_i(tau) * phi, with its Jacobians (x: 6x6, phi: 6x6, tau: 6x1)."""
    delta, xi = _shift(table, i, tau_s, H)
    d_phi = delta.compose(phi)
    T = x.compose(d_phi)
    if not H or xi is None:
        return T, []
    # right tangents: T(x Exp(e)) = T Exp(Ad(d_phi^-1) e); T(phi Exp(e)) = T Exp(e);
    # T(tau + e) = x Delta Exp(xi e) phi = T Exp(Ad(phi^-1) xi e)
    return T, [d_phi.inverse().AdjointMap(), _EYE6, phi.inverse().AdjointMap() @ xi]


def shifted_plane_error(
    measured: gtsam.OrientedPlane3,
    table: TimeShiftTable,
    i: int,
    this: gtsam.CustomFactor,
    values: gtsam.Values,
    H: JacobianList,
) -> NDArray[np.float64]:
    """Keys (x, phi, l, tau). As :func:`plane_error` with the sensor at odometry time ``t_i + tau``:
    T_odom_sensor = x * Delta_i(tau) * phi (``TimeShiftTable``); tau (1,) in seconds."""
    kx, ke, kl, kt = this.keys()
    x, phi, lm = values.atPose3(kx), values.atPose3(ke), values.atOrientedPlane3(kl)
    tau = float(values.atVector(kt)[0])
    T, J = _sensor_pose(x, phi, table, i, tau, H is not None)
    if H is None:
        return measured.errorVector(lm.transform(T))
    return _plane_error_seen_from(measured, lm, T, H, [(0, J[0]), (1, J[1]), (3, J[2])], 2)


def shifted_motion_error(
    measured: gtsam.Pose3,
    table: TimeShiftTable,
    i: int,
    j: int,
    this: gtsam.CustomFactor,
    values: gtsam.Values,
    H: JacobianList,
) -> NDArray[np.float64]:
    """Keys (x_i, x_j, phi, tau). Error (6,) = Logmap(measured^-1 S_i^-1 S_j) with the sensor poses
    ``S_k = x_k * Delta_k(tau) * phi`` (see :func:`shifted_plane_error`)."""
    ki, kj, ke, kt = this.keys()
    xi, xj, phi = values.atPose3(ki), values.atPose3(kj), values.atPose3(ke)
    tau = float(values.atVector(kt)[0])
    Si, Ji = _sensor_pose(xi, phi, table, i, tau, H is not None)
    Sj, Jj = _sensor_pose(xj, phi, table, j, tau, H is not None)
    if H is None:
        return measured.localCoordinates(Si.between(Sj))
    Hb_i, Hb_j = _zeros(6, 6), _zeros(6, 6)
    D = Si.between(Sj, Hb_i, Hb_j)
    Hl_m, Hl_d = _zeros(6, 6), _zeros(6, 6)
    err = measured.localCoordinates(D, Hl_m, Hl_d)
    Gi, Gj = Hl_d @ Hb_i, Hl_d @ Hb_j
    H[0] = Gi @ Ji[0]
    H[1] = Gj @ Jj[0]
    H[2] = Gi @ Ji[1] + Gj @ Jj[1]
    H[3] = Gi @ Ji[2] + Gj @ Jj[2]
    return err


def sensor_motion_error(
    measured: gtsam.Pose3, this: gtsam.CustomFactor, values: gtsam.Values, H: JacobianList
) -> NDArray[np.float64]:
    """Keys (x_i, x_j, phi). Error (6,) ``[rot, trans]`` = Logmap(measured^-1 phi^-1 x_i^-1 x_j phi)."""
    ki, kj, ke = this.keys()
    xi, xj, phi = values.atPose3(ki), values.atPose3(kj), values.atPose3(ke)
    if H is None:
        return measured.localCoordinates(phi.between(xi.between(xj).compose(phi)))
    Ha_i, Ha_j = _zeros(6, 6), _zeros(6, 6)
    A = xi.between(xj, Ha_i, Ha_j)
    Hc_a, Hc_e = _zeros(6, 6), _zeros(6, 6)
    C = A.compose(phi, Hc_a, Hc_e)
    Hd_e, Hd_c = _zeros(6, 6), _zeros(6, 6)
    D = phi.between(C, Hd_e, Hd_c)
    Hl_m, Hl_d = _zeros(6, 6), _zeros(6, 6)
    err = measured.localCoordinates(D, Hl_m, Hl_d)
    G = Hl_d @ Hd_c @ Hc_a
    H[0] = G @ Ha_i
    H[1] = G @ Ha_j
    H[2] = Hl_d @ (Hd_e + Hd_c @ Hc_e)
    return err


def odometry_error(
    integrator: OdometryIntegrator,
    interval: int,
    this: gtsam.CustomFactor,
    values: gtsam.Values,
    H: JacobianList,
) -> NDArray[np.float64]:
    """Keys (x_a, x_b, omega). Error (6,) ``[rot, trans]`` = Logmap(Delta(omega)^-1 x_a^-1 x_b).

    Delta is the bias-corrected odometry motion of the interval (planar, lifted to SE(3)); its
    derivative w.r.t. omega is analytic (``OdometryIntegrator``): right tangent
    ``[0, 0, dtheta, Rot(theta)^T dt, 0]``.
    """
    ka, kb, ko = this.keys()
    xa, xb = values.atPose3(ka), values.atPose3(kb)
    omega = values.atVector(ko)
    pm = integrator.integrate(omega)
    theta = float(pm.theta[interval])
    t = pm.t[interval]
    delta = gtsam.Pose3(gtsam.Rot3.Rz(theta), np.array([t[0], t[1], 0.0]))
    if H is None:
        return delta.localCoordinates(xa.between(xb))
    Hb_a, Hb_b = _zeros(6, 6), _zeros(6, 6)
    B = xa.between(xb, Hb_a, Hb_b)
    Hl_d, Hl_b = _zeros(6, 6), _zeros(6, 6)
    err = delta.localCoordinates(B, Hl_d, Hl_b)
    c, s = np.cos(theta), np.sin(theta)
    d_tangent = np.zeros((6, len(omega)))
    d_tangent[2] = pm.dtheta[interval]
    d_tangent[3:5] = np.array([[c, s], [-s, c]]) @ pm.dt[interval]
    H[0] = Hl_b @ Hb_a
    H[1] = Hl_b @ Hb_b
    H[2] = Hl_d @ d_tangent
    return err


def flat_floor_error(
    z0_m: float, this: gtsam.CustomFactor, values: gtsam.Values, H: JacobianList
) -> NDArray[np.float64]:
    """Key (x). Error (3,) ``[z - z0 (m), g_y, -g_x]`` with g = R^T e_z, the odom z axis in base.

    For small tilts ``g_y ~ roll`` and ``-g_x ~ pitch`` regardless of yaw (no Euler singularity).
    With ``R' = R Exp(w)``: ``dg = [g]_x w``; with ``t' = t + R v``: ``dz = g . v``.
    """
    (k,) = this.keys()
    x = values.atPose3(k)
    g = x.rotation().matrix()[2, :]
    err = np.array([x.translation()[2] - z0_m, g[1], -g[0]])
    if H is not None:
        J = np.zeros((3, 6))
        J[0, 3:6] = g
        J[1, 0:3] = [g[2], 0.0, -g[0]]
        J[2, 0:3] = [0.0, g[2], -g[1]]
        H[0] = J
    return err


def plane_prior_error(
    prior: gtsam.OrientedPlane3, this: gtsam.CustomFactor, values: gtsam.Values, H: JacobianList
) -> NDArray[np.float64]:
    """Key (l). Error (3,) = ``prior.errorVector(l)`` (normal tangent rad, distance m)."""
    (k,) = this.keys()
    lm = values.atOrientedPlane3(k)
    if H is None:
        return prior.errorVector(lm)
    H_p, H_l = _zeros(3, 3), _zeros(3, 3)
    err = prior.errorVector(lm, H_p, H_l)
    H[0] = H_l
    return err


def plane_factor(
    kx: int, ke: int, kl: int, coeffs: NDArray[np.float64], noise: gtsam.noiseModel.Base
) -> gtsam.CustomFactor:
    """Plane observation factor on (pose, extrinsic, landmark), measured sensor-frame coeffs (4,)."""
    measured = gtsam.OrientedPlane3(np.asarray(coeffs, float))
    return gtsam.CustomFactor(noise, [kx, ke, kl], partial(plane_error, measured))


def shifted_plane_factor(
    kx: int,
    ke: int,
    kl: int,
    kt: int,
    coeffs: NDArray[np.float64],
    table: TimeShiftTable,
    i: int,
    noise: gtsam.noiseModel.Base,
) -> gtsam.CustomFactor:
    """Plane observation factor on (pose i, extrinsic, landmark, clock offset)."""
    measured = gtsam.OrientedPlane3(np.asarray(coeffs, float))
    return gtsam.CustomFactor(noise, [kx, ke, kl, kt], partial(shifted_plane_error, measured, table, i))


def shifted_motion_factor(
    ki: int,
    kj: int,
    ke: int,
    kt: int,
    T_si_sj: NDArray[np.float64],
    table: TimeShiftTable,
    i: int,
    j: int,
    noise: gtsam.noiseModel.Base,
) -> gtsam.CustomFactor:
    """Sensor relative-motion factor on (x_i, x_j, extrinsic, clock offset)."""
    measured = gtsam.Pose3(np.asarray(T_si_sj, float))
    return gtsam.CustomFactor(noise, [ki, kj, ke, kt], partial(shifted_motion_error, measured, table, i, j))


def sensor_motion_factor(
    ki: int, kj: int, ke: int, T_si_sj: NDArray[np.float64], noise: gtsam.noiseModel.Base
) -> gtsam.CustomFactor:
    """Sensor relative-motion factor on (x_i, x_j, extrinsic)."""
    measured = gtsam.Pose3(np.asarray(T_si_sj, float))
    return gtsam.CustomFactor(noise, [ki, kj, ke], partial(sensor_motion_error, measured))


def odometry_factor(
    ka: int, kb: int, ko: int, integrator: OdometryIntegrator, interval: int, noise: gtsam.noiseModel.Base
) -> gtsam.CustomFactor:
    """Biased wheel-odometry factor on (x_a, x_b, omega) for interval ``interval`` of ``integrator``."""
    return gtsam.CustomFactor(noise, [ka, kb, ko], partial(odometry_error, integrator, interval))


def flat_floor_factor(kx: int, z0_m: float, noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    """Prior that the base pose has height ``z0_m`` and no roll / pitch in odom."""
    return gtsam.CustomFactor(noise, [kx], partial(flat_floor_error, float(z0_m)))


def plane_prior_factor(
    kl: int, coeffs: NDArray[np.float64], noise: gtsam.noiseModel.Base
) -> gtsam.CustomFactor:
    """Prior on a plane landmark (e.g. the floor) at coeffs (4,) in odom."""
    prior = gtsam.OrientedPlane3(np.asarray(coeffs, float))
    return gtsam.CustomFactor(noise, [kl], partial(plane_prior_error, prior))
