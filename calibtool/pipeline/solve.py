"""Use case ``calibtool solve``: logs in, a :class:`~calibtool.result.CalibrationResult` out.

Per log: discover what to calibrate, read the wheel odometry, run the front end per sensor
(KISS-ICP, keyframes, planes, initialization), then build one batch problem over every log (shared
extrinsics and odometry bias, one trajectory and one plane map per log), solve it in GTSAM (with EM
re-association on request) and assemble the result with its uncertainty and verdicts. A sensor whose
solution lands far from the guess its front end worked with (``frontend.reseed``) is measured and
solved again from that solution, once: the guess seeds and deskews its odometry.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from itertools import pairwise
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from calibtool.config import CalibConfig
from calibtool.errors import LogError, SolverError
from calibtool.frontend.association import PlaneAssociation, associate_planes
from calibtool.frontend.motion import MotionPairs, gate_motion_pairs, relative_motions, turn_rate_excess
from calibtool.frontend.settings import AssociationSettings
from calibtool.geometry import PARAM_NAMES_6DOF, pose_error, transform_points
from calibtool.io import open_log
from calibtool.model import PlaneObs, SensorType
from calibtool.pipeline.cache import FrontendCache, log_digest
from calibtool.pipeline.discover import LogSetup, discover
from calibtool.pipeline.measure import (
    LogMeasurements,
    OdometryCorrection,
    WheelOdometry,
    held_pose_params,
    load_wheel_odometry,
    log_losses,
    measure_sensors,
    planar_increments,
    wheel_increments,
)
from calibtool.result import (
    ANGLE_PARAMS,
    CalibrationResult,
    FloorInfo,
    Observability,
    OdometryEstimate,
    ReportData,
    ResultStatus,
    SensorEstimate,
    TrajectoryOut,
    build_provenance,
)
from calibtool.solver import problem as sp
from calibtool.solver.calibration import TIME_OFFSET
from calibtool.solver.results import SolveOutput

Progress = Callable[[float, str], None]


def _noop(fraction: float, what: str) -> None:
    return None


def log_names(paths: Sequence[Path]) -> list[str]:
    """Unique short names of the logs (file or directory stem, numbered on clashes)."""
    names: list[str] = []
    for p in paths:
        stem = Path(p).name.split(".")[0] or "log"
        name, k = stem, 2
        while name in names:
            name, k = f"{stem}_{k}", k + 1
        names.append(name)
    return names


def with_floor(cfg: CalibConfig, setup: LogSetup) -> CalibConfig:
    """``cfg`` with ``frontend.floor.z_base_m`` set to the floor height the log's setup resolved."""
    if setup.floor is None:
        return cfg
    floor = cfg.frontend.floor.model_copy(update={"z_base_m": setup.floor.z_base_m})
    return cfg.model_copy(update={"frontend": cfg.frontend.model_copy(update={"floor": floor})})


def measure_logs(
    paths: Sequence[Path],
    cfg: CalibConfig,
    progress: Progress = _noop,
    guesses: Mapping[str, NDArray[np.float64]] | None = None,
    time_shifts_s: Mapping[str, float] | None = None,
    jobs: int = 1,
    deskew_extrinsics: Mapping[str, NDArray[np.float64]] | None = None,
    cache: FrontendCache | None = None,
    sha256_by_file: Mapping[str, str] | None = None,
    deskew_odometry: OdometryCorrection | None = None,
) -> list[LogMeasurements]:
    """Run the front end on every log; the first log decides the sensors when the config has none.

    guesses: per sensor name, the extrinsic the front end works with instead of the log's guess
    (see :func:`calibtool.pipeline.measure.measure_sensor`). time_shifts_s: per sensor name, the
    clock offset its stamps are moved by before measuring. deskew_extrinsics: per sensor name, a
    solved extrinsic its sweeps are deskewed with through the wheel odometry, corrected by the
    solved bias ``deskew_odometry`` (None: the raw odometry). jobs: sensors
    measured at once, each in a forked process of its own
    (:func:`calibtool.pipeline.measure.measure_sensors`); the result does not depend on it.
    cache: sensors measured before with the same inputs are taken from it, and those measured
    here are stored in it (:mod:`calibtool.pipeline.cache`); sha256_by_file: the logs' files'
    hashes by resolved path (the provenance's), which key it.
    """
    out: list[LogMeasurements] = []
    sensors = None
    names = log_names(paths)
    for k, (path, name) in enumerate(zip(paths, names, strict=True)):
        t0 = time.perf_counter()
        with open_log([path]) as log:
            # the first log decides the sensors (odometry checked first); 2D lasers are calibrated too
            setup = discover(log, cfg, sensors, include_laser2d=True)
            sensors = list(setup.sensor_configs)
            odom = load_wheel_odometry(log, setup, cfg)
            log_cfg = with_floor(cfg, setup)
            t_read = time.perf_counter() - t0
            origin = log.start_ns

            def done(j: int, what: str, k: int = k, name: str = name, n: int = len(setup.sensors)) -> None:
                progress((k + j / max(n, 1)) / len(paths), f"{name}: {what} measured")

            keys: dict[str, str] = {}
            known = {}
            if cache is not None:
                digest = log_digest(path, sha256_by_file or {})
                for sensor in setup.sensors:
                    keys[sensor.name] = cache.key(
                        digest,
                        k,
                        sensor.name,
                        setup,
                        log_cfg,
                        (guesses or {}).get(sensor.name),
                        (time_shifts_s or {}).get(sensor.name, 0.0),
                        (deskew_extrinsics or {}).get(sensor.name),
                        deskew_odometry if sensor.name in (deskew_extrinsics or {}) else None,
                    )
                    hit = cache.load(keys[sensor.name])
                    if hit is not None:
                        known[sensor.name] = hit
            measured = measure_sensors(
                log,
                path,
                log_cfg,
                setup,
                odom,
                (cfg.seed, k),
                guesses or {},
                time_shifts_s or {},
                jobs,
                done,
                deskew_extrinsics,
                known,
                deskew_odometry,
            )
            losses = log_losses(log, measured)
            if cache is not None and not losses:  # a log with losses is measured by reading it
                for sensor_name, m in measured.items():
                    if sensor_name not in known:
                        cache.store(keys[sensor_name], m)
        out.append(
            LogMeasurements(
                name,
                setup,
                odom,
                measured,
                {"read": t_read, "frontend": time.perf_counter() - t0 - t_read},
                [f"{name}: {loss.describe(origin)}; solved on the rest" for loss in losses],
            )
        )
    return out


# -- the batch problem ---------------------------------------------------------------------


@dataclass
class _LogIndex:
    """Keyframe poses of one log and which plane observations went where."""

    name: str
    stamps_ns: NDArray[np.int64]
    observations: list[PlaneObs]
    obs_pose: NDArray[np.intp]
    motions_gated: dict[str, int] = field(default_factory=dict)
    """Per sensor, motion pairs the front end's gate against wheel odometry left out."""
    time_shifts: sp.TimeShiftTable | None = None


def _pose_stamps(m: LogMeasurements) -> NDArray[np.int64]:
    stamps = np.unique(np.concatenate([s.keyframe_stamps_ns for s in m.sensors.values()]))
    return stamps[m.odometry.contains(stamps)]


def _motions(
    m: LogMeasurements, stamps: NDArray[np.int64], cfg: CalibConfig, gated: dict[str, int]
) -> list[sp.SensorMotionObs]:
    """Sensor-odometry relative motions between keyframes ~baseline apart, gated against wheels
    (``gated``: how many each sensor lost to the gate)."""
    mf = cfg.frontend.motion_factors
    index = {int(t): i for i, t in enumerate(stamps)}
    base_at = m.odometry.pose_function()
    out: list[sp.SensorMotionObs] = []
    for s in m.sensors.values():
        traj = s.trajectory
        if traj is None or len(traj) < 2:
            continue
        keys = s.keyframe_stamps_ns
        keys = keys[(keys >= traj.stamps_ns[0]) & (keys <= traj.stamps_ns[-1])]
        if len(keys) < 2:
            continue
        Ts = traj.pose_function()(keys)
        Tb = base_at(keys)
        base_ns = round(mf.baseline_s * 1e9)
        j = np.searchsorted(keys, keys + base_ns)
        i = np.flatnonzero(j < len(keys))
        j = j[i]
        if len(i) == 0:
            continue
        pairs = MotionPairs(
            relative_motions(Tb[i], Tb[j]),
            relative_motions(Ts[i], Ts[j]),
            i,
            j,
            np.stack([keys[i], keys[j]], 1),
        )
        ok = gate_motion_pairs(
            pairs, s.T_base_sensor_start, mf.max_translation_disagreement_m, mf.max_rotation_disagreement_rad
        )
        gated[s.setup.name] = int(np.count_nonzero(~ok))
        for a, b, T in zip(i[ok], j[ok], pairs.T_sensor_pairs[ok], strict=True):
            out.append(sp.SensorMotionObs(m.name, s.setup.name, index[int(keys[a])], index[int(keys[b])], T))
    return out


def _associate(
    idx: _LogIndex,
    T_odom_base: NDArray[np.float64],
    X: dict[str, NDArray[np.float64]],
    settings: AssociationSettings,
    cfg: CalibConfig,
    time_offsets_s: Mapping[str, float] | None = None,
) -> PlaneAssociation:
    """Landmarks of a log's plane observations, each seen from ``T_odom_base[pose] @ X[sensor]``,
    the base moved to the sensor's clock by its offset (relative to its clouds' stamps) when given."""
    poses = T_odom_base[idx.obs_pose]
    if time_offsets_s and idx.time_shifts is not None:
        tau = np.array([time_offsets_s.get(o.sensor, 0.0) for o in idx.observations])
        dx, dy, th = idx.time_shifts.at_many(idx.obs_pose, tau).T
        D = np.zeros((len(tau), 4, 4))
        D[:, 0, 0] = D[:, 1, 1] = np.cos(th)
        D[:, 1, 0], D[:, 0, 1] = np.sin(th), -np.sin(th)
        D[:, 0, 3], D[:, 1, 3], D[:, 2, 2], D[:, 3, 3] = dx, dy, 1.0, 1.0
        poses = poses @ D
    T_ws = np.stack([T @ X[o.sensor] for T, o in zip(poses, idx.observations, strict=True)])
    return associate_planes(idx.observations, T_ws, settings, cfg.frontend.floor)


def _measurements(
    idx: _LogIndex, assoc: PlaneAssociation
) -> tuple[list[sp.PlaneMeasurement], dict[sp.LandmarkKey, sp.LandmarkInit]]:
    planes = [
        sp.PlaneMeasurement(idx.name, int(p), o.sensor, int(lm), o.coeffs, o.covariance)
        for o, p, lm in zip(idx.observations, idx.obs_pose, assoc.landmark_ids, strict=True)
        if lm >= 0
    ]
    landmarks: dict[sp.LandmarkKey, sp.LandmarkInit] = {}
    for j, q in enumerate(assoc.landmarks_world):
        q = np.asarray(q, float) / np.linalg.norm(q[:3])
        landmarks[(idx.name, j)] = sp.LandmarkInit(j, q, j == assoc.floor_landmark)
    return planes, landmarks


def time_shift_table(
    odom: WheelOdometry,
    stamps_ns: NDArray[np.int64],
    T_odom_base: NDArray[np.float64],
    lo_s: float,
    hi_s: float,
) -> sp.TimeShiftTable:
    """The base's planar motion from each keyframe to ``t_i + tau`` for tau on a 2 ms grid over
    ``[lo_s, hi_s]`` (times clamped to the odometry's span), from wheel odometry; ``T_odom_base``
    (M, 4, 4) the odometry's poses at the keyframes ``stamps_ns`` (M,)."""
    span = (int(odom.stamps_ns[0]), int(odom.stamps_ns[-1]))
    return sp.TimeShiftTable.from_poses(stamps_ns, T_odom_base, odom.pose_function(), span, lo_s, hi_s)


def build_problem(logs: list[LogMeasurements], cfg: CalibConfig) -> tuple[sp.CalibProblem, list[_LogIndex]]:
    """The solver's :class:`CalibProblem` from the front end's measurements of every log."""
    first = logs[0]
    sensors = tuple(
        sp.SensorSpec(
            s.setup.name,
            s.setup.frame_id,
            s.setup.type.value,
            s.T_base_sensor_start,
            s.setup.prior_sigma_translation_m,
            s.setup.prior_sigma_rotation_rad,
            s.setup.T_base_sensor_init,  # the prior stays on the user's guess; the start is the init
            s.setup.time_offset.initial_s - s.time_shift_s,  # relative to the clock the clouds are on
            s.setup.time_offset.prior_sigma_s,
            s.setup.time_offset.range_s,
            s.setup.time_offset.estimate,
            held_pose_params(s.setup),
        )
        for s in first.sensors.values()
    )
    lo = min(s.time_offset_init_s - s.time_offset_range_s for s in sensors)  # relative offsets
    hi = max(s.time_offset_init_s + s.time_offset_range_s for s in sensors)
    oc = cfg.robot.odometry
    if oc.model == "twist_scale":
        odometry = sp.OdometrySpec.twist_scale(
            oc.prior_sigma_scale, oc.prior_sigma_curvature_radpm, oc.diff_drive.track_width_m
        )
    else:
        odometry = sp.OdometrySpec.diff_drive(
            oc.diff_drive.wheel_radius_m, oc.diff_drive.track_width_m, oc.prior_sigma_geometry_m
        )
    X = {s.name: s.T_base_sensor_init for s in sensors}
    trajectories: list[sp.TrajectoryData] = []
    motions: list[sp.SensorMotionObs] = []
    planes: list[sp.PlaneMeasurement] = []
    landmarks: dict[sp.LandmarkKey, sp.LandmarkInit] = {}
    indices: list[_LogIndex] = []
    for m in logs:
        stamps = _pose_stamps(m)
        if len(stamps) < 2:
            raise LogError(
                f"log {m.name}: {len(stamps)} keyframe(s) inside the odometry span; the robot must move "
                "(and the clouds overlap the odometry in time)"
            )
        inc = planar_increments if oc.model == "twist_scale" else wheel_increments
        increments = tuple(inc(m.odometry, int(a), int(b)) for a, b in pairwise(stamps))
        T0 = m.odometry.pose_function()(stamps)
        shifts = time_shift_table(m.odometry, stamps, T0, lo, hi)
        on = cfg.solver.odometry_noise
        excess = turn_rate_excess(
            stamps[:-1],
            stamps[1:],
            m.odometry.heading_at,
            on.turn_rate_step_s,
            on.turn_accel_allowance_radps2,
        )
        trajectories.append(
            sp.TrajectoryData(
                m.name, stamps, T0, increments, time_shifts=shifts, turn_rate_excess_radps=excess
            )
        )
        gated: dict[str, int] = {}
        motions += _motions(m, stamps, cfg, gated)
        pose_of = {int(t): i for i, t in enumerate(stamps)}
        obs = [o for s in m.sensors.values() for o in s.planes if int(o.stamp_ns) in pose_of]
        idx = _LogIndex(
            m.name, stamps, obs, np.array([pose_of[int(o.stamp_ns)] for o in obs], np.intp), gated, shifts
        )
        indices.append(idx)
        if obs:
            p, lms = _measurements(idx, _associate(idx, T0, X, cfg.frontend.association, cfg))
            planes += p
            landmarks.update(lms)
    problem = sp.CalibProblem(
        sensors,
        odometry,
        tuple(trajectories),
        tuple(motions),
        tuple(planes),
        landmarks,
        with_floor(cfg, first.setup).frontend.floor.z_m,
        cfg.solver,
    )
    return problem, indices


def _reassociate(indices: list[_LogIndex], cfg: CalibConfig) -> Callable[[SolveOutput], sp.Association]:
    """The EM E-step: re-associate every plane observation under the current estimates."""
    settings = cfg.frontend.association.model_copy(update={"match_to": "fused"})

    def estep(out: SolveOutput) -> sp.Association:
        X = {k: s.T_base_sensor for k, s in out.sensors.items()}
        tau = {k: s.time_offset_s for k, s in out.sensors.items()}
        planes: list[sp.PlaneMeasurement] = []
        landmarks: dict[sp.LandmarkKey, sp.LandmarkInit] = {}
        for idx in indices:
            if not idx.observations:
                continue
            T = out.trajectories[idx.name].T_odom_base
            p, lms = _measurements(idx, _associate(idx, T, X, settings, cfg, tau))
            planes += p
            landmarks.update(lms)
        return sp.Association(tuple(planes), landmarks)

    return estep


def far_from_guess(
    logs: Sequence[LogMeasurements], out: SolveOutput, cfg: CalibConfig
) -> dict[str, NDArray[np.float64]]:
    """Solved extrinsics (by sensor) farther than ``frontend.reseed`` from the guess they were measured with.

    Only sensors whose pose the data determine count: a lever arm the motion cannot see drifts
    within its prior (docs/observability.md) and is no better a guess than the log's. A pose
    parameter held by the config or the sensor type (``not_estimated``) does not move, and the
    clock offset is measured again on its own terms (:func:`time_offsets_to_remeasure`): neither
    keeps a determined pose from being measured again (a LiDAR whose offset was still `weak` or
    held at 0 kept 0.14-0.4 deg of its guess's yaw error at 2-7 sigma after a figure-eight in the
    hall, ``bench/probe_lidar_sweep.py``). A LiDAR whose turning sweeps were deskewed by the
    wheels through the guess (``frontend.reseed.turning_sweep_rad``) is held to the tighter
    ``turning_*`` limits.
    """
    lim = cfg.frontend.reseed
    far = {}
    for name, m in logs[0].sensors.items():
        est = out.sensors.get(name)
        if est is None:
            continue
        guess = m.setup.T_base_sensor_init if m.guess is None else m.guess
        pose = [est.observability.get(k, "observable") for k in PARAM_NAMES_6DOF]
        if any(v not in ("observable", "not_estimated") for v in pose):
            continue
        dt, dr = pose_error(est.T_base_sensor, guess)
        max_t, max_r = lim.translation_m, lim.rotation_rad
        if guess_deskew_turn_rad(logs, name) > lim.turning_sweep_rad:
            max_t, max_r = min(max_t, lim.turning_translation_m), min(max_r, lim.turning_rotation_rad)
        if dt > max_t or dr > max_r:
            far[name] = np.asarray(est.T_base_sensor, float)
    return far


def guess_deskew_turn_rad(logs: Sequence[LogMeasurements], sensor: str) -> float:
    """The angle ``sensor`` turned over its keyframe sweeps deskewed by the wheels through the guess,
    averaged over all its keyframes (the others counting 0), rad."""
    ms = [log.sensors[sensor] for log in logs if sensor in log.sensors]
    n = sum(len(m.keyframe_stamps_ns) for m in ms)
    return sum(float(np.sum(m.guess_deskew_turns_rad)) for m in ms) / n if n else 0.0


def time_offsets_to_remeasure(first: LogMeasurements, out: SolveOutput, cfg: CalibConfig) -> dict[str, float]:
    """Per sensor, the clock offset (s, total) to measure it again with: those the data determine
    that were solved farther than ``frontend.reseed.time_offset_s`` and than two sigmas from the
    offset their clouds were measured with. The solver models the offset through the base motion
    around each keyframe; the front end (deskewing, sensor odometry against wheels,
    initialization) sees it only from the clouds' stamps, and a front end measured far from the
    offset widens its sigma a little: offsets of 126-177 ms left the first solve of a figure-eight
    42 ms short of them at 2.1 ms sigma, `weak` against the 2 ms tolerance, and not measured again
    they stayed there. So a `weak` offset counts too while its sigma is within
    ``frontend.reseed.weak_time_offset_tolerances`` tolerances; one known only to tens of
    milliseconds does not (the shared real log's, -191 +- 10 ms, measured again there fell to
    -58 ms with the laser's lever arm 80 mm away)."""
    rs = cfg.frontend.reseed
    weak_sigma_s = rs.weak_time_offset_tolerances * cfg.solver.observability.tolerances.time_offset_s
    out_shifts = {}
    for name, m in first.sensors.items():
        est = out.sensors.get(name)
        if est is None:
            continue
        verdict = est.observability.get(TIME_OFFSET)
        close = verdict == "weak" and est.sigma.get(TIME_OFFSET, np.inf) <= weak_sigma_s
        if verdict != "observable" and not close:
            continue
        if abs(est.time_offset_s) > max(rs.time_offset_s, 2.0 * est.sigma.get(TIME_OFFSET, 0.0)):
            out_shifts[name] = m.time_shift_s + est.time_offset_s
    return out_shifts


def remeasure_config(cfg: CalibConfig) -> CalibConfig:
    """The configuration a log is measured again with: keyframes ``frontend.reseed.keyframe_density``
    times as dense."""
    k = cfg.frontend.reseed.keyframe_density
    if k == 1.0:
        return cfg
    kf = cfg.frontend.keyframes
    keyframes = kf.model_copy(
        update={"min_translation_m": kf.min_translation_m / k, "min_rotation_rad": kf.min_rotation_rad / k}
    )
    frontend = cfg.frontend.model_copy(update={"keyframes": keyframes})
    return cfg.model_copy(update={"frontend": frontend})


def deskew_extrinsics(out: SolveOutput, cfg: CalibConfig) -> dict[str, NDArray[np.float64]]:
    """Per sensor, the solved extrinsic to deskew its sweeps with when it is measured again
    (``frontend.reseed.deskew_with_wheels``): those whose rotation the data determine.

    A sweep deskewed with the sensor's own odometry carries that odometry's timing into the planes
    (on the figure-eight benchmark logs it pulled the clock offsets 2-4 ms one way); the wheel
    odometry runs on the clock the offsets are measured against, but turns the sweep about the
    base's axis seen through the extrinsic, so it takes a solved one: through the log's guess (3
    degrees off) it tilted the LiDAR's planes enough to move every rotation 0.1-0.2 degrees.
    """
    if not cfg.frontend.reseed.deskew_with_wheels:
        return {}
    return {
        name: np.asarray(est.T_base_sensor, float)
        for name, est in out.sensors.items()
        if all(est.observability.get(p) == "observable" for p in ANGLE_PARAMS)
    }


def solved_odometry_correction(problem: sp.CalibProblem, out: SolveOutput) -> OdometryCorrection:
    """The solved odometry bias that a LiDAR measured again deskews its sweeps with, through the
    wheel odometry and :func:`deskew_extrinsics` (the raw odometry's turn carried a 1 % wrong
    track width into every sweep of a 4 Hz LiDAR on a figure-eight: ``WheelOdometry.corrected``)."""
    odo = problem.odometry
    return OdometryCorrection(
        odo.model, tuple(float(out.odometry.params[n]) for n in odo.param_names), odo.track_width_m
    )


# -- the result ----------------------------------------------------------------------------


def _keyframe_clouds(
    logs: list[LogMeasurements], X: dict[str, NDArray], poses: dict[str, tuple]
) -> dict[str, list[list[NDArray[np.float32]]]]:
    """Per sensor, per log, per keyframe (in stamp order): its map points in ``odom`` through the
    given base poses and extrinsics."""
    out: dict[str, list[list[NDArray[np.float32]]]] = {}
    for m in logs:
        stamps, T = poses[m.name]
        at = {int(t): i for i, t in enumerate(stamps)}
        for name, s in m.sensors.items():
            out.setdefault(name, []).append(
                [
                    transform_points(T[at[t]] @ X[name], s.map_points[t]).astype(np.float32)
                    for t in sorted(s.map_points)
                    if t in at
                ]
            )
    return out


def _maps(clouds: dict[str, list[list[NDArray[np.float32]]]]) -> dict[str, NDArray[np.float32]]:
    """World points per sensor: every keyframe's map points, one array."""
    return {
        k: np.concatenate([P for log in v for P in log]).reshape(-1, 3).astype(np.float32)
        for k, v in clouds.items()
        if any(log for log in v)
    }


def _map_times_s(logs: list[LogMeasurements], poses: dict[str, tuple]) -> dict[str, NDArray[np.float32]]:
    """Per sensor, each map point's keyframe time (s) from its log's first wheel-odometry stamp, in
    the order of :func:`_keyframe_clouds`."""
    out: dict[str, list[NDArray[np.float32]]] = {}
    for m in logs:
        at = {int(t) for t in poses[m.name][0]}
        origin = int(m.odometry.stamps_ns[0])
        for name, s in m.sensors.items():
            out.setdefault(name, []).extend(
                np.full(len(s.map_points[t]), (t - origin) / 1e9, np.float32)
                for t in sorted(s.map_points)
                if t in at
            )
    return {k: np.concatenate(v) for k, v in out.items() if v}


DOWNWEIGHTED = 0.5
"""A measurement whose robust-kernel weight is below this counts as rejected as an outlier."""


def _rejections(
    logs: list[LogMeasurements], indices: list[_LogIndex], out: SolveOutput
) -> dict[str, dict[str, int]]:
    """Per sensor (and for the odometry), how many measurements were left out or down-weighted, by
    reason."""
    rej: dict[str, dict[str, int]] = {}
    for m, idx in zip(logs, indices, strict=True):
        for name, s in m.sensors.items():
            r = rej.setdefault(name, {})
            r["clouds_outside_odometry"] = r.get("clouds_outside_odometry", 0) + s.clouds_outside
            r["motions_gated_against_wheels"] = r.get(
                "motions_gated_against_wheels", 0
            ) + idx.motions_gated.get(name, 0)
    n_obs: dict[str, int] = {}
    for idx in indices:
        for o in idx.observations:
            n_obs[o.sensor] = n_obs.get(o.sensor, 0) + 1
    for name, r in rej.items():
        planes = out.residuals.get(f"plane:{name}")
        used = 0 if planes is None else len(planes.rows)
        r["planes_unassociated"] = max(n_obs.get(name, 0) - used, 0)
        r["planes_downweighted"] = (
            0 if planes is None else int(np.count_nonzero(planes.weights < DOWNWEIGHTED))
        )
        motion = out.residuals.get(f"motion:{name}")
        r["motions_downweighted"] = (
            0 if motion is None else int(np.count_nonzero(motion.weights < DOWNWEIGHTED))
        )
    odometry = out.residuals.get("odometry")
    if odometry is not None:  # wheel slip, a bump: intervals the robust kernel set aside
        rej["odometry"] = {"intervals_downweighted": int(np.count_nonzero(odometry.weights < DOWNWEIGHTED))}
    return rej


def _result(
    logs: list[LogMeasurements],
    cfg: CalibConfig,
    problem: sp.CalibProblem,
    out: SolveOutput,
    timing: dict[str, float],
    provenance: dict,
    indices: list[_LogIndex],
) -> CalibrationResult:
    from calibtool.report.map_consistency import scan_to_map_residual
    from calibtool.solver.calibration import calib_params  # imports gtsam

    setup: LogSetup = logs[0].setup
    if not np.all(np.isfinite(out.calib_covariance)):
        raise SolverError(
            f"the solve failed and has no uncertainty to report ({out.message}); the data leave some "
            "variable undetermined: record a longer drive that turns both ways with walls in view"
        )
    sensors = {}
    for name, est in out.sensors.items():
        s = logs[0].sensors[name].setup
        sensors[name] = SensorEstimate(
            name,
            s.frame_id,
            setup.base_frame,
            s.topic,
            SensorType(s.type),
            est.T_base_sensor,
            est.covariance,
            {k: Observability(v) for k, v in est.observability.items()},
            s.T_base_sensor_init,
            est.time_offset_s + logs[0].sensors[name].time_shift_s,
            s.time_offset.initial_s,
            est.not_estimated,
            s.mount_joint,
            s.T_mountparent_base,
            s.T_mountchild_sensor,
        )
    o = out.odometry
    odometry = OdometryEstimate(
        o.model,
        dict(o.params),
        o.covariance,
        tuple(o.params),
        {k: Observability(v) for k, v in o.observability.items()},
        {k: float(v) for k, v in problem.odometry.initial_params.items()},
    )
    trajs, before, after = [], {}, {}
    for m in logs:
        t = out.trajectories[m.name]
        wheel = m.odometry.pose_function()(t.stamps_ns)
        trajs += [
            TrajectoryOut(m.name, t.stamps_ns, t.T_odom_base, "optimized"),
            TrajectoryOut(m.name, t.stamps_ns, wheel, "wheel_odometry"),
        ]
        before[m.name], after[m.name] = (t.stamps_ns, wheel), (t.stamps_ns, t.T_odom_base)
    X0 = {n: s.setup.T_base_sensor_init for n, s in logs[0].sensors.items()}
    X1 = {n: e.T_base_sensor for n, e in out.sensors.items()}
    clouds_before, clouds_after = _keyframe_clouds(logs, X0, before), _keyframe_clouds(logs, X1, after)
    report = ReportData(
        residuals={
            k: np.linalg.norm(b.whitened, axis=1) for k, b in out.residuals.items() if len(b.whitened)
        },
        residual_units={},
        map_before=_maps(clouds_before),
        map_after=_maps(clouds_after),
        tolerances={p.label: p.tolerance for p in calib_params(problem)},  # the solver's own
        map_times_s=_map_times_s(logs, after),
    )
    notes = [n for m in logs for s in m.sensors.values() for n in s.notes]
    notes += [n for m in logs for n in m.loss_notes]
    message = [out.message] if out.message else []
    if out.noise_scale:
        message.append(noise_fit_note(out.noise_scale))
    fl = setup.floor
    floor = None if fl is None else FloorInfo(fl.z_base_m, fl.source, fl.statement)
    return CalibrationResult(
        status=ResultStatus(out.status),
        base_frame=setup.base_frame,
        sensors=sensors,
        odometry=odometry,
        unobservable_directions=tuple(out.unobservable_directions),
        notes=tuple(message) + tuple(notes),
        timing_s=timing,
        convergence=tuple(
            {
                "iteration": c.iteration,
                "cost": c.cost,
                "param_change": c.param_change,
                "kind": c.kind,
                "association_changes": c.association_changes,
            }
            for c in out.convergence
        ),
        provenance=provenance,
        effective_config=with_floor(cfg, setup).model_dump(mode="json"),
        trajectories=tuple(trajs),
        report_data=report,
        decided_by_prior=out.prior_dominated,
        floor=floor,
        data_sigma=dict(out.data_sigma),
        rejections=_rejections(logs, indices, out),
        map_consistency={
            k: scan_to_map_residual(clouds_before[k], clouds_after[k], cfg.seed)
            for k in clouds_before
            if k in clouds_after
        },
        belief_npz=_belief_npz(logs, cfg, problem, out),
    )


def noise_fit_note(scales: Mapping[str, Sequence[float]]) -> str:
    """The result's note on noise models widened from the residuals (``solver.noise_fit``)."""
    from calibtool.solver.noise import widened_components  # imports gtsam

    parts = []
    for group, k in sorted(scales.items()):
        widened = widened_components(group, k)
        if widened:
            parts.append(f"{group} " + ", ".join(f"{n} x{v:.2g}" for n, v in widened.items()))
    return (
        "noise models widened to match the residuals, which were wider than the models said "
        f"(solver.noise_fit): {'; '.join(parts)}; the sigmas include it"
    )


def _belief_npz(
    logs: list[LogMeasurements], cfg: CalibConfig, problem: sp.CalibProblem, out: SolveOutput
) -> bytes | None:
    """The belief for ``plan-next`` (None for a failed solve)."""
    from calibtool.pipeline.belief import build_belief
    from calibtool.planning.belief import belief_bytes
    from calibtool.solver.calibration import calib_params
    from calibtool.solver.solve import _user_vector

    if out.status == "failed":
        return None
    params = calib_params(problem)
    shifts = {n: s.time_shift_s for n, s in logs[0].sensors.items()}
    belief = build_belief(
        logs,
        problem,
        out,
        cfg,
        [p.label for p in params],
        np.array([p.tolerance for p in params]),
        np.array([not p.fixed for p in params]),
        _user_vector(out),
        shifts,
    )
    return None if belief is None else belief_bytes(belief)


def solve_logs(
    paths: Sequence[Path | str],
    cfg: CalibConfig,
    *,
    em: bool = True,
    command: str | Sequence[str] = "calibtool solve",
    progress: Progress = _noop,
    jobs: int = 1,
    cache_dir: Path | str | None = None,
) -> CalibrationResult:
    """Calibrate from ``paths`` (one or several logs of the same robot); see the module docstring.

    jobs: sensors measured at once in forked processes (see :func:`measure_logs`). cache_dir: a
    front-end cache (:mod:`calibtool.pipeline.cache`): sensors of logs measured there before with
    the same settings are not measured again; the result does not depend on it."""
    from calibtool.solver.solve import solve, solve_em

    t0 = time.perf_counter()
    log_paths = [Path(p) for p in paths]
    for p in log_paths:
        if not p.exists():
            raise LogError(f"log {p} not found; pass a .bag, .db3, .mcap file or a rosbag2 directory")
    provenance = build_provenance(log_paths, cfg.seed, command)
    timing = {"read": 0.0, "frontend": 0.0, "solve": 0.0}
    cache = None if cache_dir is None else FrontendCache(cache_dir)
    sha256_by_file = {rec["path"]: rec["sha256"] for rec in provenance["inputs"]}

    def measure_and_solve(
        guesses: Mapping[str, NDArray[np.float64]] | None,
        shifts: Mapping[str, float] | None,
        what: str,
        deskew: Mapping[str, NDArray[np.float64]] | None = None,
        deskew_odo: OdometryCorrection | None = None,
    ) -> tuple[list[LogMeasurements], sp.CalibProblem, SolveOutput, list[_LogIndex]]:
        fe_cfg = cfg if guesses is None and shifts is None else remeasure_config(cfg)
        logs = measure_logs(
            log_paths, fe_cfg, progress, guesses, shifts, jobs, deskew, cache, sha256_by_file, deskew_odo
        )
        t1 = time.perf_counter()
        progress(0.9, what)
        problem, indices = build_problem(logs, cfg)
        out = solve_em(problem, _reassociate(indices, cfg)) if em else solve(problem)
        timing["read"] += sum(m.timing_s["read"] for m in logs)
        timing["frontend"] += sum(m.timing_s["frontend"] for m in logs)
        timing["solve"] += time.perf_counter() - t1
        return logs, problem, out, indices

    logs, problem, out, indices = measure_and_solve(None, None, "solving")
    far = far_from_guess(logs, out, cfg) if out.status != "failed" else {}
    max_rounds = cfg.frontend.reseed.max_time_offset_rounds
    shifts = time_offsets_to_remeasure(logs[0], out, cfg) if out.status != "failed" and max_rounds else {}
    rounds = 0
    while far or shifts:
        progress(0.5, f"measuring again from the solution: {', '.join(sorted({*far, *shifts}))}")
        known = {n: s.time_shift_s for n, s in logs[0].sensors.items() if s.time_shift_s}
        guesses = {n: s.guess for n, s in logs[0].sensors.items() if s.guess is not None}
        deskew = deskew_extrinsics(out, cfg)
        logs, problem, out, indices = measure_and_solve(
            {**guesses, **far},
            {**known, **shifts},
            "solving again",
            deskew,
            solved_odometry_correction(problem, out) if deskew else None,
        )
        rounds += 1
        if out.status == "failed" or rounds >= max_rounds:
            break
        far = {}  # the extrinsic is measured again once (frontend.reseed)
        shifts = time_offsets_to_remeasure(logs[0], out, cfg)
    timing["total"] = time.perf_counter() - t0
    progress(1.0, "done")
    result = _result(logs, cfg, problem, out, timing, provenance, indices)
    if cache is None:
        return result
    return replace(result, notes=(*result.notes, cache.describe()))
