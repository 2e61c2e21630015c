"""Checks of a :class:`CalibProblem` before any graph is built (numpy only).

Malformed input raises :class:`SolverError` with what was expected, what was found and the fix.
A problem that is well formed but degenerate (too little motion, no planes) is not an error: the
solver reports it through its observability verdicts and ``status``.
"""

from __future__ import annotations

import numpy as np

from calibtool.errors import SolverError, one_line
from calibtool.geometry import PARAM_NAMES_6DOF
from calibtool.solver.problem import (
    ODOMETRY_PARAMS,
    SENSOR_TYPES,
    CalibProblem,
    OdometrySpec,
    PlaneMeasurement,
    SensorMotionObs,
    SensorSpec,
    TrajectoryData,
    are_rigid,
    finite_positive,
    is_plane,
    is_rigid,
)


def _fail(what: str, expected: str, found: str, fix: str) -> SolverError:
    return SolverError(one_line(f"{what}: expected {expected}, found {found}; {fix}"))


def validate_problem(problem: CalibProblem) -> None:
    """Raise :class:`SolverError` on the first malformed part of ``problem``."""
    _check_sensors(problem.sensors)
    _check_odometry(problem.odometry)
    if not problem.trajectories:
        raise _fail("problem", "at least one trajectory", "none", "pass one TrajectoryData per log")
    names = [t.name for t in problem.trajectories]
    if len(set(names)) != len(names):
        raise _fail("trajectories", "unique log names", f"{names}", "name each log once")
    n_in = 3 if problem.odometry.model == "twist_scale" else 2
    for traj in problem.trajectories:
        _check_trajectory(traj, n_in, problem.odometry.model)
    poses = {t.name: t.n_poses for t in problem.trajectories}
    sensors = {s.name for s in problem.sensors}
    for m in problem.motions:
        _check_motion(m, poses, sensors)
    for key, lm in problem.landmarks.items():
        if key[1] != lm.id or key[0] not in poses or not is_plane(lm.coeffs_world, 1e-3):
            raise _fail(
                f"landmark {key}",
                "key (log, id) of a known log matching LandmarkInit.id and a unit-normal plane",
                f"id {lm.id}, coeffs {np.asarray(lm.coeffs_world).tolist()}",
                "key landmarks by (log name, id) and normalize their coefficients",
            )
    _check_planes(problem.planes, poses, sensors, problem)
    if not np.isfinite(problem.floor_height_m):
        raise _fail("floor_height_m", "a finite number", f"{problem.floor_height_m}", "pass metres")


def _check_sensors(sensors: tuple[SensorSpec, ...]) -> None:
    if not sensors:
        raise _fail("problem", "at least one sensor", "none", "pass one SensorSpec per sensor")
    names = [s.name for s in sensors]
    if len(set(names)) != len(names):
        raise _fail("sensors", "unique names", f"{names}", "name each sensor once")
    for s in sensors:
        if s.type not in SENSOR_TYPES:
            raise _fail(
                f"sensor {s.name}",
                f"type in {SENSOR_TYPES}",
                repr(s.type),
                "use 'lidar', 'rgbd' or 'laser2d'",
            )
        unknown = sorted(set(s.held_pose_params) - set(PARAM_NAMES_6DOF))
        if unknown:
            raise _fail(
                f"sensor {s.name} held_pose_params",
                f"names among {PARAM_NAMES_6DOF}",
                f"{unknown}",
                "name pose parameters x y z roll pitch yaw",
            )
        if not (is_rigid(s.T_base_sensor_init, 1e-5) and is_rigid(s.prior_mean, 1e-5)):
            raise _fail(
                f"sensor {s.name} T_base_sensor_init",
                "a (4, 4) rigid transform",
                f"{np.asarray(s.T_base_sensor_init).tolist()}",
                "orthonormalize the rotation",
            )
        if not (finite_positive(s.prior_sigma_translation_m) and finite_positive(s.prior_sigma_rotation_rad)):
            raise _fail(
                f"sensor {s.name} prior sigmas",
                "finite positive values",
                f"{s.prior_sigma_translation_m}, {s.prior_sigma_rotation_rad}",
                "set them from the config",
            )


def _check_odometry(odo: OdometrySpec) -> None:
    if odo.model not in ODOMETRY_PARAMS:
        raise _fail(
            "odometry model", f"one of {tuple(ODOMETRY_PARAMS)}", repr(odo.model), "fix the model name"
        )
    names = set(odo.param_names)
    for label, values in (("initial_params", odo.initial_params), ("prior_sigmas", odo.prior_sigmas)):
        # every value is positive but the initial curvature bias, which may be 0 or negative
        ok = [
            np.isfinite(float(v))
            if (label, k) == ("initial_params", "curvature_radpm")
            else finite_positive(float(v))
            for k, v in values.items()
        ]
        if set(values) != names or not all(ok):
            raise _fail(
                f"odometry {label}",
                f"positive values for exactly {sorted(names)}",
                f"{dict(values)}",
                f"give every {odo.model} parameter once",
            )
    if odo.track_width_m is not None and not finite_positive(float(odo.track_width_m)):
        raise _fail(
            "odometry track_width_m",
            "a positive width in metres or None",
            f"{odo.track_width_m}",
            "pass metres",
        )


def _check_trajectory(traj: TrajectoryData, n_in: int, model: str) -> None:
    M = traj.n_poses
    stamps = np.asarray(traj.stamps_ns)
    if M < 2 or stamps.ndim != 1 or np.any(np.diff(stamps) <= 0):
        raise _fail(
            f"log {traj.name} stamps_ns",
            "(M,) strictly increasing, M >= 2",
            f"shape {stamps.shape}",
            "pass sorted keyframe stamps",
        )
    T = np.asarray(traj.T_odom_base_init)
    if T.shape != (M, 4, 4) or not are_rigid(T, 1e-5):
        raise _fail(
            f"log {traj.name} T_odom_base_init",
            f"({M}, 4, 4) rigid transforms",
            f"shape {T.shape}",
            "pass one initial base pose per keyframe",
        )
    if len(traj.increments) != M - 1:
        raise _fail(
            f"log {traj.name} increments",
            f"{M - 1} intervals",
            f"{len(traj.increments)}",
            "give the odometry sub-steps of every interval between keyframes",
        )
    for k, inc in enumerate(traj.increments):
        a = np.asarray(inc)
        if a.ndim != 2 or a.shape[1] != n_in or len(a) == 0 or not np.all(np.isfinite(a)):
            raise _fail(
                f"log {traj.name} interval {k}",
                f"(K >= 1, {n_in}) finite {model} increments",
                f"shape {a.shape}",
                "bridge gaps in the odometry before building the problem",
            )
    if traj.odom_sigmas is not None:
        s = np.asarray(traj.odom_sigmas)
        if s.shape != (M - 1, 3) or not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise _fail(
                f"log {traj.name} odom_sigmas",
                f"({M - 1}, 3) positive sigmas",
                f"shape {s.shape}",
                "pass None to derive them from the settings",
            )


def _check_motion(m: SensorMotionObs, poses: dict[str, int], sensors: set[str]) -> None:
    ok = m.log in poses and m.sensor in sensors and 0 <= m.i < m.j < poses.get(m.log, 0)
    sig_ok = all(s is None or finite_positive(s) for s in (m.sigma_translation_m, m.sigma_rotation_rad))
    if not ok or not sig_ok or not is_rigid(m.T_si_sj, 1e-5):
        raise _fail(
            f"motion {m.sensor} {m.log} {m.i}->{m.j}",
            "a known log and sensor, 0 <= i < j < M, a rigid T_si_sj and positive sigmas",
            f"log in logs: {m.log in poses}, sensor known: {m.sensor in sensors}",
            "drop or fix the motion observation",
        )


def _check_planes(
    planes: tuple[PlaneMeasurement, ...], poses: dict[str, int], sensors: set[str], problem: CalibProblem
) -> None:
    """Every plane measurement refers to known things and has a unit normal and a PSD covariance.

    The numeric checks run on all measurements at once (EM re-validates thousands per round); the
    first failing measurement is reported.
    """

    def where(k: int) -> str:
        p = planes[k]
        return f"plane measurement {k} ({p.sensor}, {p.log}, pose {p.pose_index}, landmark {p.landmark})"

    for k, p in enumerate(planes):
        if p.log not in poses or p.sensor not in sensors or not 0 <= p.pose_index < poses[p.log]:
            raise _fail(where(k), "a known log, sensor and pose index", "unknown ones", "fix the association")
        if (p.log, p.landmark) not in problem.landmarks:
            raise _fail(
                where(k), "a landmark initialized in problem.landmarks", "none", "add its LandmarkInit"
            )
    if not planes:
        return
    coeffs = [np.asarray(p.coeffs, float) for p in planes]
    covs = [np.asarray(p.covariance, float) for p in planes]
    for k, (c, cov) in enumerate(zip(coeffs, covs, strict=True)):
        if c.shape != (4,):
            raise _fail(where(k), "unit-normal coeffs (4,)", f"{c.tolist()}", "normalize the fit")
        if cov.shape != (4, 4):
            raise _fail(
                where(k), "a symmetric (4, 4) covariance", f"shape {cov.shape}", "pass the fit covariance"
            )
    C, S = np.stack(coeffs), np.stack(covs)
    bad_coeffs = ~(np.all(np.isfinite(C), axis=1) & (np.abs(np.linalg.norm(C[:, :3], axis=1) - 1.0) < 1e-3))
    symmetric = np.all(np.isfinite(S), axis=(1, 2)) & np.all(
        np.abs(S - S.transpose(0, 2, 1)) <= 1e-12 + 1e-5 * np.abs(S.transpose(0, 2, 1)), axis=(1, 2)
    )
    psd = np.zeros(len(S), bool)
    if symmetric.any():
        scale = np.maximum(1.0, np.abs(S[symmetric]).max(axis=(1, 2)))
        psd[symmetric] = np.linalg.eigvalsh(S[symmetric]).min(axis=1) >= -1e-12 * scale
    for k in map(int, np.flatnonzero(bad_coeffs | ~symmetric | ~psd)):
        if bad_coeffs[k]:
            raise _fail(where(k), "unit-normal coeffs (4,)", f"{C[k].tolist()}", "normalize the fit")
        if not symmetric[k]:
            raise _fail(where(k), "a symmetric (4, 4) covariance", "shape (4, 4)", "pass the fit covariance")
        raise _fail(where(k), "a positive semi-definite covariance", "negative eigenvalues", "recompute it")
