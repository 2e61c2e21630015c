"""The information of a predicted chunk's graph, in numpy: ``solver.information.information_matrix``
without building the graph.

``plan-next`` predicts measurements equal to their predictions, so every factor of the chunk's
graph sits at zero error: its robust kernel weighs 1 and its information is ``A^T A`` with ``A`` its
Jacobian whitened by its noise model. The Jacobians are the solver factors' own, batched
(``solver.factors``: ``plane_error_jacobians``, ``sensor_pose_jacobians``, ...); the factors and
noise models are the ones ``solver.graph.build_graph`` adds for the problem (the same gates and
plane split, the same sigmas, widenings and floor); the columns are ``information_matrix``'s. Its
tests hold it to ``information_matrix`` on predicted chunks.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from calibtool.solver import factors
from calibtool.solver.graph import StartValues, has_time_offsets, motion_passes_gate, split_planes
from calibtool.solver.noise import kernel_weights, kernel_width
from calibtool.solver.odometry import OdometryIntegrator, interval_sigmas
from calibtool.solver.problem import CalibProblem
from calibtool.solver.settings import PlaneNoise
from calibtool.solver.tangent import isotropic_tangent_sigmas


def plane_tangent_covariances(
    coeffs: NDArray[np.float64], cov_coeffs: NDArray[np.float64], floor: PlaneNoise
) -> NDArray[np.float64]:
    """(K, 3, 3) ``solver.noise.plane_tangent_covariance`` of each measured plane coeffs (K, 4) with
    covariance (K, 4, 4): projected on the measured normal's Unit3 basis, the floor added."""
    B = factors.unit3_basis(coeffs[:, :3])
    G = np.zeros((len(coeffs), 3, 4))
    G[:, :2, :3] = np.transpose(B, (0, 2, 1))
    G[:, 2, 3] = 1.0
    C = G @ cov_coeffs @ np.transpose(G, (0, 2, 1))
    C = 0.5 * (C + np.transpose(C, (0, 2, 1)))
    C[:, [0, 1, 2], [0, 1, 2]] += [
        floor.floor_normal_rad**2,
        floor.floor_normal_rad**2,
        floor.floor_distance_m**2,
    ]
    return C


def _sqrt_information(C: NDArray[np.float64]) -> NDArray[np.float64]:
    """(K, d, d) ``gtsam.noiseModel.Gaussian.Covariance(C).R()``: the upper-triangular R with
    ``R^T R = C^-1`` (the transposed lower Cholesky factor of the information)."""
    L = np.linalg.cholesky(np.linalg.inv(C))
    return np.asarray(np.transpose(L, (0, 2, 1)))


class _Blocks:
    """Whitened Jacobian rows (K, m, D) of factors with their columns (K, D), summed into H."""

    def __init__(self) -> None:
        self.parts: list[tuple[NDArray[np.intp], NDArray[np.float64]]] = []

    def add(self, cols: NDArray[np.intp], A: NDArray[np.float64]) -> None:
        if len(A):
            self.parts.append((np.asarray(cols, np.intp), A))

    def hessian(self, size: int) -> NDArray[np.float64]:
        idx, val = [], []
        for cols, A in self.parts:
            idx.append((cols[:, :, None] * size + cols[:, None, :]).ravel())
            val.append(np.einsum("kmi,kmj->kij", A, A).ravel())
        if not idx:
            return np.zeros((size, size))
        H = np.bincount(np.concatenate(idx), weights=np.concatenate(val), minlength=size * size)
        return np.asarray(H.reshape(size, size), float)


def predicted_information(
    problem: CalibProblem,
    start: StartValues,
    integrators: Mapping[str, OdometryIntegrator],
    *,
    continuation: bool = False,
) -> tuple[NDArray[np.float64], tuple[int, ...]]:
    """``information_matrix(problem, start, integrators, continuation=...)`` of a one-trajectory
    problem whose measurements equal their predictions at ``start``: (H, landmark ids), H over the
    calibration tangent (per sensor ``E [, t]``, then the bias), the used landmarks (by id, 3
    each), then every pose (6 each)."""
    (traj,) = problem.trajectories
    cfg = problem.settings
    shifted = has_time_offsets(problem) and traj.time_shifts is not None
    table = traj.time_shifts
    accepted, _ = split_planes(problem, start)
    lm_ids = tuple(sorted({problem.planes[r].landmark for r in accepted}))
    # columns
    e_col, t_col = {}, {}
    at = 0
    for s in problem.sensors:
        e_col[s.name] = at
        at += 6
        if shifted:
            t_col[s.name] = at
            at += 1
    omega = np.asarray(start.omega, float)
    b_col = at
    at += len(omega)
    l_col = {j: at + 3 * k for k, j in enumerate(lm_ids)}
    at += 3 * len(lm_ids)
    x_col = at
    T = np.asarray(start.T_odom_base[traj.name], float)
    at += 6 * len(T)
    size = at
    six, three = np.arange(6), np.arange(3)
    blocks = _Blocks()
    noise_scale = problem.noise_scale

    def pose_cols(i: NDArray[np.intp]) -> NDArray[np.intp]:
        return x_col + 6 * np.asarray(i, np.intp)[:, None] + six

    # first-pose prior (zero error: the identity Jacobian)
    if not continuation:
        fp = cfg.first_pose
        sig = isotropic_tangent_sigmas(
            translation_m=fp.sigma_translation_m, rotation_rad=fp.sigma_rotation_rad
        )
        blocks.add(pose_cols(np.array([0])), np.diag(1.0 / sig)[None])
    # odometry between consecutive poses
    integrator = integrators[traj.name]
    on = cfg.odometry_noise
    sig_i = traj.odom_sigmas
    if sig_i is None:
        sig_i = interval_sigmas(
            integrator.integrate(problem.odometry.initial_vector()), on, traj.turn_rate_excess_radps
        )
    if len(T) > 1:
        n_int = len(T) - 1
        sig6 = np.column_stack(
            [
                np.full(n_int, on.out_of_plane_sigma_rad),
                np.full(n_int, on.out_of_plane_sigma_rad),
                sig_i[:n_int, 2],
                sig_i[:n_int, 0],
                sig_i[:n_int, 1],
                np.full(n_int, on.out_of_plane_sigma_m),
            ]
        )
        k = noise_scale.get("odometry")
        if k is not None:
            sig6 = sig6 * np.asarray(k, float)
        err, J_a, J_b, J_o = factors.odometry_errors_and_jacobians(integrator, T, omega)
        A = np.concatenate([J_a, J_b, J_o], axis=2) / sig6[:, :, None]
        if on.robust:  # the whitened error is not quite zero here: the kernel's weight
            w = kernel_weights(
                cfg.robust.kind, kernel_width(cfg.robust, 6), np.linalg.norm(err / sig6, axis=1)
            )
            A *= np.sqrt(w)[:, None, None]
        i = np.arange(n_int)
        cols = np.concatenate(
            [
                pose_cols(i),
                pose_cols(i + 1),
                np.broadcast_to(b_col + np.arange(len(omega)), (n_int, len(omega))),
            ],
            axis=1,
        )
        blocks.add(cols, A)
    ff = cfg.flat_floor
    if ff.use:
        w = 1.0 / np.array([ff.sigma_z_m, ff.sigma_roll_rad, ff.sigma_pitch_rad])
        blocks.add(pose_cols(np.arange(len(T))), factors.flat_floor_jacobians(T) * w[None, :, None])
    # floor priors on the floor landmarks
    fl = cfg.floor_landmark
    if fl.use and not continuation:
        w = 1.0 / np.array([fl.sigma_normal_rad, fl.sigma_normal_rad, fl.sigma_distance_m])
        z0 = float(traj.T_odom_base_init[0][2, 3])
        prior = np.array([0.0, 0.0, 1.0, -(z0 + problem.floor_height_m)])
        for j in lm_ids:
            lm = problem.landmarks[(traj.name, j)]
            if not lm.is_floor:
                continue
            n_l = np.asarray(start.landmarks[(traj.name, j)], float)[:3]
            B_p, B_l = factors.unit3_basis(np.stack([prior[:3], n_l]))
            J = np.zeros((3, 3))
            J[:2, :2] = B_p.T @ B_l
            J[2, 2] = -1.0
            blocks.add(np.array([l_col[j] + three]), (J * w[:, None])[None])
    # sensor-motion factors
    phis = {s: np.asarray(v, float) for s, v in start.T_base_sensor.items()}
    taus = {s.name: float(start.time_offset_s.get(s.name, s.time_offset_init_s)) for s in problem.sensors}
    poses = _SensorPoses(T, phis, taus, table if shifted else None)
    by_sensor: dict[str, list[int]] = {}
    for r, m in enumerate(problem.motions):
        mc = getattr(cfg.motion, problem.sensor(m.sensor).type)
        if mc.use and motion_passes_gate(problem, m, start):
            by_sensor.setdefault(m.sensor, []).append(r)
    for name, rows in by_sensor.items():
        mc = getattr(cfg.motion, problem.sensor(name).type)
        ms = [problem.motions[r] for r in rows]
        ii = np.array([m.i for m in ms], np.intp)
        jj = np.array([m.j for m in ms], np.intp)
        s_t = np.array(
            [
                m.sigma_translation_m if m.sigma_translation_m is not None else mc.sigma_translation_m
                for m in ms
            ]
        )
        s_r = np.array(
            [m.sigma_rotation_rad if m.sigma_rotation_rad is not None else mc.sigma_rotation_rad for m in ms]
        )
        sig6 = np.column_stack([s_r, s_r, s_r, s_t, s_t, s_t])
        k = noise_scale.get(f"motion:{name}")
        if k is not None:
            sig6 = sig6 * np.asarray(k, float)
        (S_i, Ji, Ti), (S_j, Jj, Tj) = poses.at(name, ii), poses.at(name, jj)
        G = factors.between_jacobian_at_prediction(S_i, S_j)
        parts = [G @ Ji, Jj, G + np.eye(6)]
        col_parts = [pose_cols(ii), pose_cols(jj), np.broadcast_to(e_col[name] + six, (len(ii), 6))]
        if shifted:
            parts.append((np.einsum("kab,kb->ka", G, Ti) + Tj)[:, :, None])
            col_parts.append(np.full((len(ii), 1), t_col[name]))
        blocks.add(np.concatenate(col_parts, axis=1), np.concatenate(parts, axis=2) / sig6[:, :, None])
    # plane observations
    by_plane_sensor: dict[str, list[int]] = {}
    for r in accepted:
        by_plane_sensor.setdefault(problem.planes[r].sensor, []).append(r)
    for name, rows in by_plane_sensor.items():
        ps = [problem.planes[r] for r in rows]
        ii = np.array([p.pose_index for p in ps], np.intp)
        coeffs = np.array([np.asarray(p.coeffs, float) for p in ps])
        cov = np.array([np.asarray(p.covariance, float) for p in ps])
        lms = np.array([np.asarray(start.landmarks[(p.log, p.landmark)], float) for p in ps])
        R = _sqrt_information(plane_tangent_covariances(coeffs, cov, cfg.plane_noise))
        k = noise_scale.get(f"plane:{name}")
        if k is not None:
            R = R / np.asarray(k, float)[None, :, None]
        S, Jx, Jt = poses.at(name, ii)
        J_T, J_l = factors.plane_error_jacobians(coeffs, lms, S)
        parts = [J_T @ Jx, J_T, J_l]
        col_parts = [
            pose_cols(ii),
            np.broadcast_to(e_col[name] + six, (len(ii), 6)),
            np.array([l_col[p.landmark] for p in ps], np.intp)[:, None] + three,
        ]
        if shifted:
            parts.append(np.einsum("kab,kb->ka", J_T, Jt)[:, :, None])
            col_parts.append(np.full((len(ii), 1), t_col[name]))
        blocks.add(np.concatenate(col_parts, axis=1), R @ np.concatenate(parts, axis=2))
    return blocks.hessian(size), lm_ids


class _SensorPoses:
    """Each sensor's poses ``x_k * Delta_k(tau) * phi`` at every keyframe k, with their Jacobians in
    x_k and tau (no shift without a clock-offset table), computed once per sensor."""

    def __init__(self, T_odom_base, T_base_sensor, tau_s, table) -> None:  # type: ignore[no-untyped-def]
        self.T, self.phi, self.tau, self.table = T_odom_base, T_base_sensor, tau_s, table
        self.done: dict[str, tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]] = {}

    def at(self, sensor: str, rows: NDArray[np.intp]):  # type: ignore[no-untyped-def]
        """(S (K, 4, 4), dS/dx (K, 6, 6), dS/dtau (K, 6)) at keyframes ``rows``."""
        if sensor not in self.done:
            n = len(self.T)
            if self.table is None:
                D, xi = np.broadcast_to(np.eye(4), (n, 4, 4)), np.zeros((n, 6))
            else:
                D, xi = factors.shift_poses(self.table, np.arange(n), self.tau[sensor])
            phi = self.phi[sensor]
            J_x, J_tau = factors.sensor_pose_jacobians(phi, D, xi)
            self.done[sensor] = (self.T @ D @ phi, J_x, J_tau)
        S, J_x, J_tau = self.done[sensor]
        return S[rows], J_x[rows], J_tau[rows]
