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

from calibtool.geometry import inv_Ts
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


# ------------------------------------------------------------------ the same Jacobians, batched
# numpy twins of the error functions' Jacobians above, many factors at once, for the planner's
# predicted information (``planning.information``); tests/solver/test_factors_batched.py holds
# them to the gtsam chain rules above on random inputs. Tangents as above: right perturbations,
# ``[rot, trans]`` for poses, ``[normal (2), distance]`` for planes.


def unit3_basis(n: NDArray[np.float64]) -> NDArray[np.float64]:
    """(K, 3, 2) ``gtsam.Unit3(n).basis()`` of each normal of ``n`` (K, 3) (any length)."""
    n = np.asarray(n, float)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    a = np.abs(n)
    axis = np.zeros_like(n)
    use_x = (a[:, 0] <= a[:, 1]) & (a[:, 0] <= a[:, 2])
    use_y = ~use_x & (a[:, 1] <= a[:, 0]) & (a[:, 1] <= a[:, 2])
    axis[use_x, 0] = 1.0
    axis[use_y, 1] = 1.0
    axis[~use_x & ~use_y, 2] = 1.0
    b1 = _cross(n, axis)
    b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
    return np.stack([b1, _cross(n, b1)], axis=2)


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """(K, 3) row-wise cross products (``np.cross`` costs more in its axis handling on small K)."""
    return np.column_stack(
        [
            a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
            a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0],
        ]
    )


def _skew(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """(K, 3, 3) cross-product matrices of ``v`` (K, 3)."""
    S = np.zeros((len(v), 3, 3))
    S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return S


def pose_adjoint(T: NDArray[np.float64]) -> NDArray[np.float64]:
    """(K, 6, 6) ``Pose3.AdjointMap()`` of each pose of ``T`` (K, 4, 4): ``[[R, 0], [t^ R, R]]``."""
    R, t = T[:, :3, :3], T[:, :3, 3]
    A = np.zeros((len(T), 6, 6))
    A[:, :3, :3] = A[:, 3:, 3:] = R
    A[:, 3:, :3] = _skew(t) @ R
    return A


def plane_errors(
    measured: NDArray[np.float64], landmark: NDArray[np.float64], T_odom_sensor: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(K, 3) ``measured.errorVector(l.transform(T))`` for measured planes (K, 4), landmarks in
    odom (K, 4) and sensor poses (K, 4, 4), as :func:`plane_error` has it one at a time.

    GTSAM's definitions: ``transform`` predicts the normal ``q = R^T n_l`` (a Unit3, normalized)
    and the distance ``n_l . t + d_l``; ``errorVector`` is the measured normal's
    ``Unit3::errorVector`` ``B_measured^T q`` (2, rad) and ``d_measured - d_predicted`` (m).
    Normals of any length (normalized, as OrientedPlane3's constructor does; d taken as given).
    """
    return _PlanePrediction(measured, landmark, T_odom_sensor).errors()


def plane_errors_and_jacobians(
    measured: NDArray[np.float64], landmark: NDArray[np.float64], T_odom_sensor: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """:func:`plane_errors` (K, 3) with :func:`plane_error_jacobians` (K, 3, 6), (K, 3, 3)."""
    pred = _PlanePrediction(measured, landmark, T_odom_sensor)
    J_T, J_l = pred.jacobians()
    return pred.errors(), J_T, J_l


def plane_error_jacobians(
    measured: NDArray[np.float64], landmark: NDArray[np.float64], T_odom_sensor: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(dE/dT (K, 3, 6), dE/dl (K, 3, 3))`` of ``measured.errorVector(l.transform(T))`` for
    measured planes (K, 4), landmarks in odom (K, 4) and sensor poses (K, 4, 4), as
    :func:`_plane_error_seen_from` has them from ``transform`` and ``errorVector``."""
    return _PlanePrediction(measured, landmark, T_odom_sensor).jacobians()


class _PlanePrediction:
    """The plane measurement model of K factors: the landmarks seen from the sensor poses."""

    def __init__(
        self, measured: NDArray[np.float64], landmark: NDArray[np.float64], T_odom_sensor: NDArray[np.float64]
    ) -> None:
        self.measured, lm = np.asarray(measured, float), np.asarray(landmark, float)
        self.lm = lm
        self.n_l = lm[:, :3] / np.linalg.norm(lm[:, :3], axis=1, keepdims=True)
        self.R, self.t = T_odom_sensor[:, :3, :3], T_odom_sensor[:, :3, 3]
        self.q = np.einsum("kba,kb->ka", self.R, self.n_l)  # the normal in the sensor frame
        self.B_m = unit3_basis(self.measured[:, :3])

    def errors(self) -> NDArray[np.float64]:
        """(K, 3) ``errorVector``: normal tangent (2) and distance difference."""
        err = np.empty((len(self.lm), 3))
        q_unit = self.q / np.linalg.norm(self.q, axis=1, keepdims=True)
        err[:, :2] = np.einsum("kab,ka->kb", self.B_m, q_unit)
        err[:, 2] = self.measured[:, 3] - (np.einsum("ka,ka->k", self.n_l, self.t) + self.lm[:, 3])
        return err

    def jacobians(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """dE/dT (K, 3, 6) and dE/dl (K, 3, 3), from ``transform``'s and ``errorVector``'s."""
        q, R, t, K = self.q, self.R, self.t, len(self.lm)
        B_q, B_l = unit3_basis(q), unit3_basis(self.n_l)
        Bq_t = np.transpose(B_q, (0, 2, 1))
        Ht_T = np.zeros((K, 3, 6))  # transform's Jacobians
        Ht_T[:, :2, :3] = Bq_t @ _skew(q)
        Ht_T[:, 2, 3:] = q
        Ht_l = np.zeros((K, 3, 3))
        Ht_l[:, :2, :2] = Bq_t @ np.transpose(R, (0, 2, 1)) @ B_l
        Ht_l[:, 2, :2] = np.einsum("ka,kab->kb", t, B_l)
        Ht_l[:, 2, 2] = 1.0
        He_p = np.zeros((K, 3, 3))  # errorVector's Jacobian in the predicted plane
        He_p[:, :2, :2] = np.transpose(self.B_m, (0, 2, 1)) @ B_q
        He_p[:, 2, 2] = -1.0
        return He_p @ Ht_T, He_p @ Ht_l


def shift_poses(
    table: TimeShiftTable, rows: NDArray[np.intp], tau_s: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``Delta_i(tau)`` (K, 4, 4) of keyframes ``rows`` and their right-tangent derivative (K, 6)
    per second, as :func:`_shift` has them (``TimeShiftTable.at``'s interpolation, all rows at once)."""
    g = np.asarray(table.grid_s, float)
    step = (g[-1] - g[0]) / (len(g) - 1)
    u = (tau_s - float(g[0])) / step
    k = min(max(int(u), 0), len(g) - 2) if u == u else 0
    w = min(max(u - k, 0.0), 1.0)
    a, b = table.motion[rows, k], table.motion[rows, k + 1]
    d = b - a
    (dx, dy, th), (vx, vy, om) = (a + w * d).T, (d / step).T
    c, s = np.cos(th), np.sin(th)
    D = np.zeros((len(rows), 4, 4))
    D[:, 0, 0], D[:, 0, 1], D[:, 1, 0], D[:, 1, 1] = c, -s, s, c
    D[:, 0, 3], D[:, 1, 3], D[:, 2, 2], D[:, 3, 3] = dx, dy, 1.0, 1.0
    xi = np.zeros((len(rows), 6))
    xi[:, 2], xi[:, 3], xi[:, 4] = om, c * vx + s * vy, -s * vx + c * vy
    return D, xi


def sensor_pose_jacobians(
    T_base_sensor: NDArray[np.float64], delta: NDArray[np.float64], xi: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(dS/dx (K, 6, 6), dS/dtau (K, 6))`` of ``S = x * Delta * phi`` (dS/dphi is the identity),
    as :func:`_sensor_pose`: ``Ad((Delta phi)^-1)`` and ``Ad(phi^-1) xi``."""
    phi = np.asarray(T_base_sensor, float)[None]
    J_x = pose_adjoint(inv_Ts(delta @ phi))
    J_tau = np.einsum("ab,kb->ka", pose_adjoint(inv_Ts(phi))[0], xi)
    return J_x, J_tau


def between_jacobian_at_prediction(S_i: NDArray[np.float64], S_j: NDArray[np.float64]) -> NDArray[np.float64]:
    """(K, 6, 6) ``d Logmap(measured^-1 S_i^-1 S_j) / dS_i`` where the measurement equals its
    prediction ``S_i^-1 S_j`` (zero error: ``localCoordinates``' derivative is the identity there,
    and so is the one in ``S_j``): ``-Ad((S_i^-1 S_j)^-1)``, as the motion factors' ``between``
    has it."""
    return -pose_adjoint(inv_Ts(inv_Ts(S_i) @ S_j))


def flat_floor_jacobians(T_odom_base: NDArray[np.float64]) -> NDArray[np.float64]:
    """(K, 3, 6) Jacobians of :func:`flat_floor_error` at poses (K, 4, 4)."""
    g = T_odom_base[:, 2, :3]
    J = np.zeros((len(g), 3, 6))
    J[:, 0, 3:6] = g
    J[:, 1, 0], J[:, 1, 2] = g[:, 2], -g[:, 0]
    J[:, 2, 1], J[:, 2, 2] = g[:, 2], -g[:, 1]
    return J


class _Keys:
    """The part of a ``CustomFactor`` an error function reads: its keys."""

    def __init__(self, *keys: int) -> None:
        self._keys = list(keys)

    def keys(self) -> list[int]:
        return self._keys


def odometry_errors_and_jacobians(
    integrator: OdometryIntegrator, T_odom_base: NDArray[np.float64], omega: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """:func:`odometry_error` of every interval between consecutive poses ``T_odom_base`` (I + 1,
    4, 4) at bias ``omega``: errors (I, 6) and Jacobians in x_a (I, 6, 6), x_b (I, 6, 6) and omega
    (I, 6, n) (the error function itself, called once per interval)."""
    values = gtsam.Values()
    for i, T in enumerate(T_odom_base):
        values.insert(i, gtsam.Pose3(np.asarray(T, float)))
    ko = len(T_odom_base)
    values.insert(ko, np.asarray(omega, float))
    n_int = len(T_odom_base) - 1
    err = np.zeros((n_int, 6))
    Ha, Hb, Ho = np.zeros((n_int, 6, 6)), np.zeros((n_int, 6, 6)), np.zeros((n_int, 6, len(omega)))
    for i in range(n_int):
        H: list[NDArray[np.float64]] = [_EYE6, _EYE6, _EYE6]
        err[i] = odometry_error(integrator, i, _Keys(i, i + 1, ko), values, H)  # type: ignore[arg-type]
        Ha[i], Hb[i], Ho[i] = H
    return err, Ha, Hb, Ho
