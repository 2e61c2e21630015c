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
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from calibtool.config import CalibConfig
from calibtool.errors import LogError
from calibtool.frontend.association import PlaneAssociation, associate_planes
from calibtool.frontend.motion import MotionPairs, gate_motion_pairs, relative_motions
from calibtool.frontend.settings import AssociationSettings
from calibtool.geometry import pose_error, transform_points
from calibtool.io import open_log
from calibtool.model import PlaneObs, SensorType
from calibtool.pipeline.discover import LogSetup, discover
from calibtool.pipeline.measure import (
    LogMeasurements,
    SensorMeasurements,
    load_wheel_odometry,
    measure_sensor,
    planar_increments,
    wheel_increments,
)
from calibtool.result import (
    CalibrationResult,
    Observability,
    OdometryEstimate,
    ReportData,
    ResultStatus,
    SensorEstimate,
    TrajectoryOut,
    build_provenance,
)
from calibtool.solver import problem as sp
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


def measure_logs(
    paths: Sequence[Path],
    cfg: CalibConfig,
    progress: Progress = _noop,
    guesses: Mapping[str, NDArray[np.float64]] | None = None,
) -> list[LogMeasurements]:
    """Run the front end on every log; the first log decides the sensors when the config has none.

    guesses: per sensor name, the extrinsic the front end works with instead of the log's guess
    (see :func:`calibtool.pipeline.measure.measure_sensor`).
    """
    rng = np.random.default_rng(cfg.seed)
    out: list[LogMeasurements] = []
    sensors = None
    names = log_names(paths)
    for k, (path, name) in enumerate(zip(paths, names, strict=True)):
        t0 = time.perf_counter()
        with open_log([path]) as log:
            setup = discover(log, cfg, sensors)  # the first log decides the sensors (odometry checked first)
            sensors = list(setup.sensor_configs)
            odom = load_wheel_odometry(log, setup, cfg)
            t_read = time.perf_counter() - t0
            measured: dict[str, SensorMeasurements] = {}
            for j, s in enumerate(setup.sensors):
                progress((k + j / max(len(setup.sensors), 1)) / len(paths), f"{name}: {s.name}")
                measured[s.name] = measure_sensor(log, cfg, s, odom, rng, (guesses or {}).get(s.name))
        out.append(
            LogMeasurements(
                name, setup, odom, measured, {"read": t_read, "frontend": time.perf_counter() - t0 - t_read}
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


def _pose_stamps(m: LogMeasurements) -> NDArray[np.int64]:
    stamps = np.unique(np.concatenate([s.keyframe_stamps_ns for s in m.sensors.values()]))
    return stamps[m.odometry.contains(stamps)]


def _motions(m: LogMeasurements, stamps: NDArray[np.int64], cfg: CalibConfig) -> list[sp.SensorMotionObs]:
    """Sensor-odometry relative motions between keyframes ~baseline apart, gated against wheels."""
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
        for a, b, T in zip(i[ok], j[ok], pairs.T_sensor_pairs[ok], strict=True):
            out.append(sp.SensorMotionObs(m.name, s.setup.name, index[int(keys[a])], index[int(keys[b])], T))
    return out


def _associate(
    idx: _LogIndex,
    T_odom_base: NDArray[np.float64],
    X: dict[str, NDArray[np.float64]],
    settings: AssociationSettings,
    cfg: CalibConfig,
) -> PlaneAssociation:
    T_ws = np.stack(
        [T_odom_base[p] @ X[o.sensor] for o, p in zip(idx.observations, idx.obs_pose, strict=True)]
    )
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
        )
        for s in first.sensors.values()
    )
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
        trajectories.append(sp.TrajectoryData(m.name, stamps, T0, increments))
        motions += _motions(m, stamps, cfg)
        pose_of = {int(t): i for i, t in enumerate(stamps)}
        obs = [o for s in m.sensors.values() for o in s.planes if int(o.stamp_ns) in pose_of]
        idx = _LogIndex(m.name, stamps, obs, np.array([pose_of[int(o.stamp_ns)] for o in obs], np.intp))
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
        cfg.frontend.floor.z_base_m,
        cfg.solver,
    )
    return problem, indices


def _reassociate(indices: list[_LogIndex], cfg: CalibConfig) -> Callable[[SolveOutput], sp.Association]:
    """The EM E-step: re-associate every plane observation under the current estimates."""
    settings = cfg.frontend.association.model_copy(update={"match_to": "fused"})

    def estep(out: SolveOutput) -> sp.Association:
        X = {k: s.T_base_sensor for k, s in out.sensors.items()}
        planes: list[sp.PlaneMeasurement] = []
        landmarks: dict[sp.LandmarkKey, sp.LandmarkInit] = {}
        for idx in indices:
            if not idx.observations:
                continue
            T = out.trajectories[idx.name].T_odom_base
            p, lms = _measurements(idx, _associate(idx, T, X, settings, cfg))
            planes += p
            landmarks.update(lms)
        return sp.Association(tuple(planes), landmarks)

    return estep


def far_from_guess(
    first: LogMeasurements, out: SolveOutput, cfg: CalibConfig
) -> dict[str, NDArray[np.float64]]:
    """Solved extrinsics (by sensor) farther than ``frontend.reseed`` from the guess they were measured with.

    Only sensors the data determine count: a lever arm the motion cannot see drifts within its
    prior (docs/observability.md) and is no better a guess than the log's.
    """
    lim = cfg.frontend.reseed
    far = {}
    for name, m in first.sensors.items():
        est = out.sensors.get(name)
        if est is None:
            continue
        guess = m.setup.T_base_sensor_init if m.guess is None else m.guess
        if any(v != "observable" for v in est.observability.values()):
            continue
        dt, dr = pose_error(est.T_base_sensor, guess)
        if dt > lim.translation_m or dr > lim.rotation_rad:
            far[name] = np.asarray(est.T_base_sensor, float)
    return far


# -- the result ----------------------------------------------------------------------------


def _maps(logs: list[LogMeasurements], X: dict[str, NDArray], poses: dict[str, tuple]) -> dict[str, NDArray]:
    """World points per sensor: keyframe samples through given base poses and extrinsics."""
    out: dict[str, list[NDArray]] = {}
    for m in logs:
        stamps, T = poses[m.name]
        at = {int(t): i for i, t in enumerate(stamps)}
        for name, s in m.sensors.items():
            for t, P in s.map_points.items():
                if t in at:
                    out.setdefault(name, []).append(
                        transform_points(T[at[t]] @ X[name], P).astype(np.float32)
                    )
    return {k: np.concatenate(v) for k, v in out.items()}


def _result(
    logs: list[LogMeasurements],
    cfg: CalibConfig,
    problem: sp.CalibProblem,
    out: SolveOutput,
    timing: dict[str, float],
    provenance: dict,
) -> CalibrationResult:
    from calibtool.solver.calibration import calib_params  # imports gtsam

    setup: LogSetup = logs[0].setup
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
        )
    o = out.odometry
    odometry = OdometryEstimate(
        o.model,
        dict(o.params),
        o.covariance,
        tuple(o.params),
        {k: Observability(v) for k, v in o.observability.items()},
        dict(o.initial_params),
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
    report = ReportData(
        residuals={
            k: np.linalg.norm(b.whitened, axis=1) for k, b in out.residuals.items() if len(b.whitened)
        },
        residual_units={},
        map_before=_maps(logs, X0, before),
        map_after=_maps(logs, X1, after),
        tolerances={p.label: p.tolerance for p in calib_params(problem)},  # the solver's own
    )
    notes = [n for m in logs for s in m.sensors.values() for n in s.notes]
    message = [out.message] if out.message else []
    return CalibrationResult(
        status=ResultStatus(out.status),
        base_frame=setup.base_frame,
        sensors=sensors,
        odometry=odometry,
        unobservable_directions=tuple(out.unobservable_directions) + tuple(message) + tuple(notes),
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
        effective_config=cfg.model_dump(mode="json"),
        trajectories=tuple(trajs),
        report_data=report,
        decided_by_prior=out.prior_dominated,
    )


def solve_logs(
    paths: Sequence[Path | str],
    cfg: CalibConfig,
    *,
    em: bool = True,
    command: str | Sequence[str] = "calibtool solve",
    progress: Progress = _noop,
) -> CalibrationResult:
    """Calibrate from ``paths`` (one or several logs of the same robot); see the module docstring."""
    from calibtool.solver.solve import solve, solve_em

    t0 = time.perf_counter()
    log_paths = [Path(p) for p in paths]
    for p in log_paths:
        if not p.exists():
            raise LogError(f"log {p} not found; pass a .bag, .db3, .mcap file or a rosbag2 directory")
    provenance = build_provenance(log_paths, cfg.seed, command)
    timing = {"read": 0.0, "frontend": 0.0, "solve": 0.0}

    def measure_and_solve(
        guesses: Mapping[str, NDArray[np.float64]] | None, what: str
    ) -> tuple[list[LogMeasurements], sp.CalibProblem, SolveOutput]:
        logs = measure_logs(log_paths, cfg, progress, guesses)
        t1 = time.perf_counter()
        progress(0.9, what)
        problem, indices = build_problem(logs, cfg)
        out = solve_em(problem, _reassociate(indices, cfg)) if em else solve(problem)
        timing["read"] += sum(m.timing_s["read"] for m in logs)
        timing["frontend"] += sum(m.timing_s["frontend"] for m in logs)
        timing["solve"] += time.perf_counter() - t1
        return logs, problem, out

    logs, problem, out = measure_and_solve(None, "solving")
    far = far_from_guess(logs[0], out, cfg) if out.status != "failed" else {}
    if far:
        progress(0.5, f"measuring again from the solution: {', '.join(sorted(far))}")
        logs, problem, out = measure_and_solve(far, "solving again")
    timing["total"] = time.perf_counter() - t0
    progress(1.0, "done")
    return _result(logs, cfg, problem, out, timing, provenance)
