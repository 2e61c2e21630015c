"""Builds the SCLAM factor graph and its initial values from a :class:`CalibProblem`.

Variables (keys from ``gtsam.symbol_shorthand``): ``X(log << 32 | i)`` base pose T_odom_base of
keyframe i, ``L(log << 32 | j)`` plane landmark j in odom, ``E(s)`` extrinsic T_base_sensor of
sensor s, ``t(s)`` its clock offset (1,) in seconds (only when the problem has time-shift tables),
``B(0)`` the odometry bias vector Omega (one for all logs).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, E, L, X
from numpy.typing import NDArray

from calibtool.geometry import PARAM_NAMES_6DOF, inv_T, rotation_angle_rad
from calibtool.solver import factors
from calibtool.solver.noise import (
    isotropic_pose_noise,
    kernel_width,
    plane_noise,
    pose_noise,
    robust,
    widened,
)
from calibtool.solver.odometry import OdometryIntegrator, interval_sigmas
from calibtool.solver.plane_block import PlaneBlock, PlaneBlockBuilder
from calibtool.solver.problem import CalibProblem, LandmarkKey, SensorMotionObs, SensorSpec, TrajectoryData
from calibtool.solver.tangent import xyzrpy_from_tangent_jacobian

BIAS_KEY = B(0)
FIXED_TIME_OFFSET_SIGMA_S = 1e-6
HELD_POSE_SIGMA = 1e-5
"""Prior sigma (m, rad) holding a sensor's ``held_pose_params`` at the prior mean."""
"""Prior sigma holding a clock offset that is not estimated (``SensorSpec.estimate_time_offset``)."""


def time_offset_key(sensor_index: int) -> int:
    """Key of sensor ``sensor_index``'s clock offset variable."""
    return int(gtsam.symbol("t", sensor_index))


@dataclass(frozen=True, eq=False)
class StartValues:
    """Starting point of an optimization (defaults: the problem's initial values).

    T_base_sensor: sensor -> (4, 4); omega: (n,) bias; T_odom_base: log -> (M, 4, 4);
    landmarks: (log, id) -> (4,) plane in odom; time_offset_s: sensor -> clock offset (s).
    """

    T_base_sensor: dict[str, NDArray[np.float64]]
    omega: NDArray[np.float64]
    T_odom_base: dict[str, NDArray[np.float64]]
    landmarks: dict[LandmarkKey, NDArray[np.float64]]
    time_offset_s: dict[str, float] = field(default_factory=dict)

    @staticmethod
    def from_problem(problem: CalibProblem) -> StartValues:
        """The initial values stored in the problem."""
        return StartValues(
            {s.name: np.asarray(s.T_base_sensor_init, float) for s in problem.sensors},
            problem.odometry.initial_vector(),
            {t.name: np.asarray(t.T_odom_base_init, float) for t in problem.trajectories},
            {k: np.asarray(v.coeffs_world, float) for k, v in problem.landmarks.items()},
            {s.name: float(s.time_offset_init_s) for s in problem.sensors},
        )


@dataclass
class GraphIndex:
    """Where everything went: keys per variable and factor indices per group.

    groups: group name ('odometry', 'flat_floor', 'floor_prior', 'motion:<sensor>',
    'plane:<sensor>') -> factor indices in the graph. plane_rows: plane group -> indices into
    ``problem.planes`` (same order). calib_priors: factor indices of the priors on E and B.
    planes: the plane factors again, as one batched :class:`PlaneBlock` (for the LM loop).
    """

    pose_keys: dict[str, NDArray[np.int64]]
    extrinsic_keys: dict[str, int]
    landmark_keys: dict[LandmarkKey, int]
    time_offset_keys: dict[str, int] = field(default_factory=dict)
    groups: dict[str, list[int]] = field(default_factory=dict)
    plane_rows: dict[str, list[int]] = field(default_factory=dict)
    calib_priors: list[int] = field(default_factory=list)
    rejected_planes: list[int] = field(default_factory=list)
    gated_motions: int = 0
    planes: PlaneBlock = field(default_factory=lambda: PlaneBlock([], []))

    def key_dims(self, n_bias: int) -> list[tuple[int, int]]:
        """(key, tangent dimension) of every variable: poses and extrinsics 6, planes 3, bias n."""
        out = [(int(k), 6) for keys in self.pose_keys.values() for k in keys]
        out += [(k, 6) for k in self.extrinsic_keys.values()]
        out += [(k, 1) for k in self.time_offset_keys.values()]
        out += [(k, 3) for k in self.landmark_keys.values()]
        out.append((BIAS_KEY, n_bias))
        return out

    def add(self, graph: gtsam.NonlinearFactorGraph, group: str, factor: gtsam.NonlinearFactor) -> int:
        """Append ``factor`` to ``graph`` under ``group``; returns its index."""
        idx = graph.size()
        graph.add(factor)
        self.groups.setdefault(group, []).append(idx)
        return idx


def build_graph(
    problem: CalibProblem, start: StartValues, integrators: Mapping[str, OdometryIntegrator]
) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values, GraphIndex]:
    """The factor graph, its initial values and the index, for a validated problem."""
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    accepted, rejected = split_planes(problem, start)
    used = {(problem.planes[r].log, problem.planes[r].landmark) for r in accepted}
    index = _insert_variables(problem, start, values, used)
    index.rejected_planes = rejected
    _add_calibration_priors(problem, graph, index)
    for traj in problem.trajectories:
        _add_trajectory(problem, traj, integrators[traj.name], graph, index)
    _add_floor_priors(problem, graph, index)
    for m in problem.motions:
        _add_motion(problem, m, start, graph, index)
    _add_planes(problem, accepted, graph, index, values)
    return graph, values, index


def without_factors(
    graph: gtsam.NonlinearFactorGraph, factor_ids: NDArray[np.int64]
) -> gtsam.NonlinearFactorGraph:
    """A graph of ``graph``'s factors but those at ``factor_ids`` (the same factor objects, in order)."""
    drop = {int(i) for i in factor_ids}
    out = gtsam.NonlinearFactorGraph()
    for i in range(graph.size()):
        if i not in drop:
            out.push_back(graph.at(i))
    return out


def _insert_variables(
    problem: CalibProblem, start: StartValues, values: gtsam.Values, used: set[LandmarkKey]
) -> GraphIndex:
    """Insert poses, extrinsics, the bias and the landmarks in ``used`` (those with measurements)."""
    pose_keys: dict[str, NDArray[np.int64]] = {}
    log_idx = {t.name: k for k, t in enumerate(problem.trajectories)}
    for traj in problem.trajectories:
        keys = np.array([X(log_idx[traj.name] << 32 | i) for i in range(traj.n_poses)], dtype=np.int64)
        for key, T in zip(keys, start.T_odom_base[traj.name], strict=True):
            values.insert(int(key), gtsam.Pose3(T))
        pose_keys[traj.name] = keys
    extrinsic_keys = {}
    for s_idx, s in enumerate(problem.sensors):
        extrinsic_keys[s.name] = E(s_idx)
        values.insert(E(s_idx), gtsam.Pose3(start.T_base_sensor[s.name]))
    values.insert(BIAS_KEY, np.asarray(start.omega, float))
    time_offset_keys: dict[str, int] = {}
    if has_time_offsets(problem):
        for s_idx, s in enumerate(problem.sensors):
            time_offset_keys[s.name] = time_offset_key(s_idx)
            tau = start.time_offset_s.get(s.name, s.time_offset_init_s)
            values.insert(time_offset_keys[s.name], np.array([float(tau)]))
    landmark_keys: dict[LandmarkKey, int] = {}
    per_log: dict[str, int] = {}
    for key in sorted(used, key=lambda k: (log_idx[k[0]], k[1])):
        j = per_log.get(key[0], 0)
        per_log[key[0]] = j + 1
        landmark_keys[key] = L(log_idx[key[0]] << 32 | j)
        values.insert(landmark_keys[key], gtsam.OrientedPlane3(np.asarray(start.landmarks[key], float)))
    return GraphIndex(pose_keys, extrinsic_keys, landmark_keys, time_offset_keys)


def has_time_offsets(problem: CalibProblem) -> bool:
    """Whether the problem estimates sensor clock offsets (every log carries a time-shift table)."""
    return bool(problem.trajectories) and all(t.time_shifts is not None for t in problem.trajectories)


def _add_calibration_priors(
    problem: CalibProblem, graph: gtsam.NonlinearFactorGraph, index: GraphIndex
) -> None:
    for s in problem.sensors:
        noise = extrinsic_prior_noise(s)
        prior = gtsam.PriorFactorPose3(index.extrinsic_keys[s.name], gtsam.Pose3(s.prior_mean), noise)
        index.calib_priors.append(index.add(graph, "calibration_prior", prior))
    for s in problem.sensors:
        if s.name not in index.time_offset_keys:
            continue
        sigma = s.time_offset_prior_sigma_s if s.estimate_time_offset else FIXED_TIME_OFFSET_SIGMA_S
        prior_t = gtsam.PriorFactorVector(
            index.time_offset_keys[s.name],
            np.array([float(s.time_offset_init_s)]),
            gtsam.noiseModel.Isotropic.Sigma(1, sigma),
        )
        index.calib_priors.append(index.add(graph, "calibration_prior", prior_t))
    odo = problem.odometry
    noise = gtsam.noiseModel.Diagonal.Sigmas(odo.prior_sigma_vector())
    prior_b = gtsam.PriorFactorVector(BIAS_KEY, odo.initial_vector(), noise)
    index.calib_priors.append(index.add(graph, "calibration_prior", prior_b))


def extrinsic_prior_noise(s: SensorSpec) -> gtsam.noiseModel.Base:
    """The extrinsic prior's noise: the sensor's prior sigmas, isotropic in its tangent; with
    ``held_pose_params``, a Gaussian whose information holds those parameters (``x y z roll pitch
    yaw`` of ``T_base_sensor``, base axes) to :data:`HELD_POSE_SIGMA` at the prior mean, mapped
    into the tangent there (``J^T diag(sigma)^-2 J``, J = d xyz-rpy / d tangent)."""
    t, r = s.prior_sigma_translation_m, s.prior_sigma_rotation_rad
    if not s.held_pose_params:
        return isotropic_pose_noise(translation_m=t, rotation_rad=r)
    sigma_user = np.array(
        [
            HELD_POSE_SIGMA if name in s.held_pose_params else (t if k < 3 else r)
            for k, name in enumerate(PARAM_NAMES_6DOF)
        ]
    )
    J = xyzrpy_from_tangent_jacobian(s.prior_mean)
    return gtsam.noiseModel.Gaussian.Information(J.T @ np.diag(sigma_user**-2) @ J)


def _add_trajectory(
    problem: CalibProblem,
    traj: TrajectoryData,
    integrator: OdometryIntegrator,
    graph: gtsam.NonlinearFactorGraph,
    index: GraphIndex,
) -> None:
    cfg = problem.settings
    keys = index.pose_keys[traj.name]
    T0 = np.asarray(traj.T_odom_base_init[0], float)
    fp = cfg.first_pose
    first = isotropic_pose_noise(translation_m=fp.sigma_translation_m, rotation_rad=fp.sigma_rotation_rad)
    index.add(graph, "first_pose", gtsam.PriorFactorPose3(int(keys[0]), gtsam.Pose3(T0), first))
    sig = traj.odom_sigmas
    if sig is None:
        sig = interval_sigmas(
            integrator.integrate(problem.odometry.initial_vector()),
            cfg.odometry_noise,
            traj.turn_rate_excess_radps,
        )
    k = problem.noise_scale.get("odometry")
    oop_m, oop_rad = cfg.odometry_noise.out_of_plane_sigma_m, cfg.odometry_noise.out_of_plane_sigma_rad
    for i in range(traj.n_poses - 1):
        noise: gtsam.noiseModel.Base = pose_noise(
            x_m=sig[i, 0], y_m=sig[i, 1], z_m=oop_m, roll_rad=oop_rad, pitch_rad=oop_rad, yaw_rad=sig[i, 2]
        )
        if k is not None:
            noise = widened(noise, k)
        if cfg.odometry_noise.robust:
            noise = robust(noise, cfg.robust)
        f = factors.odometry_factor(int(keys[i]), int(keys[i + 1]), BIAS_KEY, integrator, i, noise)
        index.add(graph, "odometry", f)
    ff = cfg.flat_floor
    if ff.use:
        noise = gtsam.noiseModel.Diagonal.Sigmas(
            np.array([ff.sigma_z_m, ff.sigma_roll_rad, ff.sigma_pitch_rad])
        )
        for key in keys:
            index.add(graph, "flat_floor", factors.flat_floor_factor(int(key), float(T0[2, 3]), noise))


def _add_floor_priors(problem: CalibProblem, graph: gtsam.NonlinearFactorGraph, index: GraphIndex) -> None:
    fl = problem.settings.floor_landmark
    if not fl.use:
        return
    noise = gtsam.noiseModel.Diagonal.Sigmas(
        np.array([fl.sigma_normal_rad, fl.sigma_normal_rad, fl.sigma_distance_m])
    )
    for key, lm in problem.landmarks.items():
        if lm.is_floor and key in index.landmark_keys:
            z0 = float(problem.trajectory(key[0]).T_odom_base_init[0][2, 3])
            coeffs = np.array([0.0, 0.0, 1.0, -(z0 + problem.floor_height_m)])
            index.add(
                graph, "floor_prior", factors.plane_prior_factor(index.landmark_keys[key], coeffs, noise)
            )


def motion_passes_gate(problem: CalibProblem, m: SensorMotionObs, start: StartValues) -> bool:
    """Compare the sensor motion with wheel odometry through the start extrinsic.

    The rotation angle does not depend on the extrinsic; the translation norm depends on the
    lever arm through ``(R - I) t``, so its gate widens by ``2 |sin(angle / 2)|`` times three prior
    sigmas of the sensor's translation.
    """
    sensor = problem.sensor(m.sensor)
    gate = getattr(problem.settings.motion, sensor.type)
    T = start.T_odom_base[m.log]
    phi = start.T_base_sensor[m.sensor]
    predicted = inv_T(phi) @ inv_T(T[m.i]) @ T[m.j] @ phi
    angle = rotation_angle_rad(predicted[:3, :3])
    d_rot = abs(rotation_angle_rad(m.T_si_sj[:3, :3]) - angle)
    d_trans = abs(np.linalg.norm(m.T_si_sj[:3, 3]) - np.linalg.norm(predicted[:3, 3]))
    allowed = gate.gate_translation_m + 2 * abs(np.sin(angle / 2)) * 3 * sensor.prior_sigma_translation_m
    return bool(d_rot <= gate.gate_rotation_rad and d_trans <= allowed)


def _add_motion(
    problem: CalibProblem,
    m: SensorMotionObs,
    start: StartValues,
    graph: gtsam.NonlinearFactorGraph,
    index: GraphIndex,
) -> None:
    cfg = getattr(problem.settings.motion, problem.sensor(m.sensor).type)
    if not cfg.use:
        return
    if not motion_passes_gate(problem, m, start):
        index.gated_motions += 1
        return
    s_t = m.sigma_translation_m if m.sigma_translation_m is not None else cfg.sigma_translation_m
    s_r = m.sigma_rotation_rad if m.sigma_rotation_rad is not None else cfg.sigma_rotation_rad
    base: gtsam.noiseModel.Base = isotropic_pose_noise(translation_m=s_t, rotation_rad=s_r)
    k = problem.noise_scale.get(f"motion:{m.sensor}")
    noise = robust(base if k is None else widened(base, k), problem.settings.robust)
    keys = index.pose_keys[m.log]
    ki, kj, ke = int(keys[m.i]), int(keys[m.j]), index.extrinsic_keys[m.sensor]
    table = problem.trajectory(m.log).time_shifts
    if m.sensor in index.time_offset_keys and table is not None:
        kt = index.time_offset_keys[m.sensor]
        T_ij = np.asarray(m.T_si_sj, float)
        f = factors.shifted_motion_factor(ki, kj, ke, kt, T_ij, table, m.i, m.j, noise)
    else:
        f = factors.sensor_motion_factor(ki, kj, ke, np.asarray(m.T_si_sj, float), noise)
    index.add(graph, f"motion:{m.sensor}", f)


def split_planes(problem: CalibProblem, start: StartValues) -> tuple[list[int], list[int]]:
    """Rows of ``problem.planes`` kept / rejected: rejected when the measured normal, rotated into
    odom through the start values, opposes its landmark's normal (a wrong side cannot be repaired
    by a small step, and Unit3's error vanishes for opposite normals)."""
    accepted: list[int] = []
    rejected: list[int] = []
    for row, p in enumerate(problem.planes):
        T_odom_sensor = start.T_odom_base[p.log][p.pose_index] @ start.T_base_sensor[p.sensor]
        n_world = T_odom_sensor[:3, :3] @ np.asarray(p.coeffs, float)[:3]
        ok = float(n_world @ start.landmarks[(p.log, p.landmark)][:3]) > 0.0
        (accepted if ok else rejected).append(row)
    return accepted, rejected


def _add_planes(
    problem: CalibProblem,
    rows: list[int],
    graph: gtsam.NonlinearFactorGraph,
    index: GraphIndex,
    values: gtsam.Values,
) -> None:
    """One robust plane factor per accepted measurement row; the same factors as ``index.planes``."""
    cfg = problem.settings
    batch = PlaneBlockBuilder(cfg.robust.kind, kernel_width(cfg.robust, 3))
    for row in rows:
        p = problem.planes[row]
        base: gtsam.noiseModel.Base = plane_noise(p.coeffs, p.covariance, cfg.plane_noise)
        k = problem.noise_scale.get(f"plane:{p.sensor}")
        whitening = base if k is None else widened(base, k)
        noise = robust(whitening, cfg.robust)
        keys = index.pose_keys[p.log]
        kx, ke, kl = (
            int(keys[p.pose_index]),
            index.extrinsic_keys[p.sensor],
            index.landmark_keys[(p.log, p.landmark)],
        )
        table = problem.trajectory(p.log).time_shifts
        kt = index.time_offset_keys.get(p.sensor) if table is not None else None
        if kt is not None and table is not None:
            f = factors.shifted_plane_factor(kx, ke, kl, kt, p.coeffs, table, p.pose_index, noise)
        else:
            f = factors.plane_factor(kx, ke, kl, p.coeffs, noise)
        group = f"plane:{p.sensor}"
        fid = index.add(graph, group, f)
        index.plane_rows.setdefault(group, []).append(row)
        batch.add(fid, kx, ke, kl, p.coeffs, whitening, kt, table if kt is not None else None, p.pose_index)
    index.planes = batch.build(list(gtsam.utilities.allPose3s(values).keys()))


def orient_landmarks(problem: CalibProblem, start: StartValues) -> dict[LandmarkKey, NDArray[np.float64]]:
    """Landmark starts flipped (n, d -> -n, -d) where most of their measurements see the other side."""
    votes: dict[LandmarkKey, float] = {}
    for p in problem.planes:
        key = (p.log, p.landmark)
        T_odom_sensor = start.T_odom_base[p.log][p.pose_index] @ start.T_base_sensor[p.sensor]
        n_world = T_odom_sensor[:3, :3] @ np.asarray(p.coeffs, float)[:3]
        votes[key] = votes.get(key, 0.0) + float(np.sign(n_world @ start.landmarks[key][:3]))
    out = dict(start.landmarks)
    for key, v in votes.items():
        if v < 0:
            out[key] = -np.asarray(start.landmarks[key], float)
    return out
