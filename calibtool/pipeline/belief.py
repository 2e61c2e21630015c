"""The belief a solve saves for ``plan-next``: glue from the front end's measurements and the
solver's joint marginal to :class:`calibtool.planning.belief.Belief`."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from calibtool.config import CalibConfig
from calibtool.geometry import transform_points
from calibtool.pipeline.measure import LogMeasurements
from calibtool.planning.belief import (
    N_AZIMUTH_BINS,
    N_ELEVATION_BINS,
    Belief,
    Grid,
    LogBelief,
    SensorModel,
    direction_bins,
)
from calibtool.planning.grid import build_occupancy_grid, mark_free_disc
from calibtool.solver import problem as sp
from calibtool.solver.results import SolveOutput

EXTENT_VOXEL_M = 0.10
"""Sample spacing of the planes' seen parts."""
PLANE_BAND_M = 0.05
"""A map point within this distance of an observed plane belongs to its seen part."""
WALL_GAP_M = 0.6
"""Vertical gaps in a wall's seen part up to this tall are filled (a LiDAR's rings on a far wall)."""
WALL_MAX_NZ = 0.3
"""A plane whose normal's z is at most this is a wall (vertical enough to fill its gaps)."""
MIN_DIRECTION_POINTS = 2
"""Points needed in a direction bin for the sensor to count as seeing that way."""


def build_belief(
    logs: Sequence[LogMeasurements],
    problem: sp.CalibProblem,
    out: SolveOutput,
    cfg: CalibConfig,
    param_labels: Sequence[str],
    tolerances: NDArray[np.float64],
    estimated: NDArray[np.bool_],
    values_user: NDArray[np.float64],
    time_shifts_s: dict[str, float],
) -> Belief | None:
    """The belief of a solve, or None when the solver left no joint marginal (a failed solve).

    time_shifts_s: per sensor, the shift its stamps were measured with (the solver's clock offsets
    are relative to it; the belief holds the whole offset)."""
    jb = out.belief
    if jb is None:
        return None
    names = [s.name for s in problem.sensors]
    sigma = np.sqrt(np.clip(np.diag(out.calib_covariance), 0.0, None))
    X = jb.T_base_sensor
    log_beliefs = tuple(_log_belief(m, problem, out, X, names, cfg) for m in logs)
    return Belief(
        status=out.status,
        param_labels=tuple(param_labels),
        tolerances=np.asarray(tolerances, float),
        estimated=np.asarray(estimated, bool),
        values_user=np.asarray(values_user, float),
        sigma_user=sigma,
        blocks=jb.blocks,
        covariance=jb.covariance,
        information=jb.information,
        prior_information=jb.prior_information,
        user_from_tangent=jb.user_from_tangent,
        T_base_sensor={k: np.asarray(v, float) for k, v in X.items()},
        time_offset_s={k: v + time_shifts_s.get(k, 0.0) for k, v in jb.time_offset_s.items()},
        odometry_model=problem.odometry.model,
        odometry_params=problem.odometry.param_names,
        omega=jb.omega,
        odometry_rate_hz=_rate_hz(logs[0].odometry.stamps_ns),
        floor_height_m=float(problem.floor_height_m),
        odometry_weight=_mean_weight(out, "odometry"),
        sensors=tuple(_sensor_model(logs, name, out) for name in names),
        logs=log_beliefs,
        noise_scale=dict(out.noise_scale),
    )


def _rate_hz(stamps_ns: NDArray[np.int64]) -> float:
    d = np.diff(np.asarray(stamps_ns, np.int64))
    d = d[d > 0]
    return 1e9 / float(np.median(d)) if len(d) else 0.0


def _sensor_model(logs: Sequence[LogMeasurements], name: str, out: SolveOutput) -> SensorModel:
    points = [P for m in logs for P in m.sensors[name].map_points.values() if len(P)]
    P = np.concatenate(points).astype(float) if points else np.zeros((0, 3))
    r = np.linalg.norm(P, axis=1)
    P, r = P[r > 1e-6], r[r > 1e-6]
    counts = np.zeros((N_ELEVATION_BINS, N_AZIMUTH_BINS), np.int64)
    e, a = direction_bins(P)
    np.add.at(counts, (e, a), 1)
    s0 = logs[0].sensors[name]
    rates = []
    for m in logs:
        s = m.sensors[name]
        span = (s.keyframe_stamps_ns[-1] - s.keyframe_stamps_ns[0]) if len(s.keyframe_stamps_ns) > 1 else 0
        if s.n_clouds > 1 and span > 0:
            rates.append((s.n_clouds - 1) * 1e9 / span)
    rng = (float(np.percentile(r, 1)), float(np.percentile(r, 99))) if len(r) else (0.0, 0.0)
    return SensorModel(
        name=name,
        type=s0.setup.type.value,
        rate_hz=float(np.median(rates)) if rates else 0.0,
        direction_mask=counts >= MIN_DIRECTION_POINTS,
        range_m=rng,
        motion_weight=_motion_weight(name, logs, out),
        plane_weight=_mean_weight(out, f"plane:{name}"),
    )


def _mean_weight(out: SolveOutput, group: str) -> float:
    """Mean robust-kernel weight of a factor group at the solution (1 without such factors)."""
    block = out.residuals.get(group)
    return float(np.mean(block.weights)) if block is not None and len(block.weights) else 1.0


def _motion_weight(name: str, logs: Sequence[LogMeasurements], out: SolveOutput) -> float:
    """Kept motion factors (times their mean robust weight) per keyframe pair the sensor could give."""
    block = out.residuals.get(f"motion:{name}")
    kept = float(np.sum(block.weights)) if block is not None and len(block.weights) else 0.0
    possible = sum(max(len(m.sensors[name].keyframe_stamps_ns) - 1, 0) for m in logs)
    return float(min(kept / possible, 1.0)) if possible else 0.0


def stop_pose(
    m: LogMeasurements, T_keyframe: NDArray[np.float64], t_keyframe_ns: int
) -> tuple[NDArray[np.float64], int]:
    """Where the robot stopped, and when: the last keyframe's solved pose carried on to the log's
    last odometry stamp by the wheel odometry. Keyframes come every 0.15 m or 0.3 rad, so the last
    one may be a second before the end of the drive: after a figure-eight in the hall the robot
    turned 9.5 degrees more, and a plan started from the keyframe drove 1.3 m off its path over 8 m."""
    t_end = int(m.odometry.stamps_ns[-1])
    if t_end <= t_keyframe_ns:
        return T_keyframe, t_keyframe_ns
    O = m.odometry.pose_function()(np.array([t_keyframe_ns, t_end], np.int64))
    return T_keyframe @ (np.linalg.inv(O[0]) @ O[1]), t_end


def _log_belief(
    m: LogMeasurements,
    problem: sp.CalibProblem,
    out: SolveOutput,
    X: dict[str, NDArray[np.float64]],
    names: list[str],
    cfg: CalibConfig,
) -> LogBelief:
    traj = out.trajectories[m.name]
    at = {int(t): i for i, t in enumerate(traj.stamps_ns)}
    T = traj.T_odom_base
    lm_coeffs = {j: np.asarray(c, float) for j, c in traj.landmarks.items()}
    floor_ids = {k[1] for k, v in problem.landmarks.items() if k[0] == m.name and v.is_floor}
    scans = []
    for name, s in m.sensors.items():
        for t, P in s.map_points.items():
            if int(t) in at:
                T_os = T[at[int(t)]] @ X[name]
                scans.append((T_os[:3, 3], transform_points(T_os, P)))
    floor_z = float(T[0][2, 3] + problem.floor_height_m)
    grid = build_occupancy_grid(scans, cfg.planning.grid_resolution_m, floor_z)
    path_xy = T[:, :2, 3]
    grid = mark_free_disc(grid, path_xy, cfg.planning.footprint_radius_m)
    obs = [p for p in problem.planes if p.log == m.name and p.landmark in lm_coeffs]
    sensor_idx = {n: k for k, n in enumerate(names)}
    obs_T = np.stack([T[p.pose_index] @ X[p.sensor] for p in obs]) if obs else np.zeros((0, 4, 4))
    ext_xyz, ext_lm, ext_mask = _extents(m, obs, obs_T, lm_coeffs, sensor_idx, traj.stamps_ns)
    stamps_of = {
        (o.sensor, int(o.stamp_ns), tuple(np.round(o.coeffs, 9))): o
        for s in m.sensors.values()
        for o in s.planes
    }
    n_in, rms = [], []
    for p in obs:
        o = stamps_of.get((p.sensor, int(traj.stamps_ns[p.pose_index]), tuple(np.round(p.coeffs, 9))))
        n_in.append(o.n_inliers if o is not None else 0)
        rms.append(o.rms_m if o is not None else np.nan)
    ids = np.array(sorted(lm_coeffs), np.int64)
    T_last, t_last = stop_pose(m, np.asarray(T[-1], float), int(traj.stamps_ns[-1]))
    return LogBelief(
        name=m.name,
        T_odom_last=T_last,
        last_stamp_ns=t_last,
        landmark_ids=ids,
        landmark_coeffs=np.array([lm_coeffs[int(j)] for j in ids]).reshape(-1, 4),
        landmark_is_floor=np.array([int(j) in floor_ids for j in ids], bool),
        extent_xyz=ext_xyz,
        extent_landmark=ext_lm,
        extent_sensors=ext_mask,
        obs_sensor=np.array([sensor_idx[p.sensor] for p in obs], np.int64),
        obs_landmark=np.array([p.landmark for p in obs], np.int64),
        obs_T_odom_sensor=obs_T,
        obs_n_inliers=np.array(n_in, np.int64),
        obs_rms_m=np.array(rms, float),
        path_xy_m=np.asarray(path_xy, float),
        grid=Grid(grid.origin_xy_m, grid.resolution_m, grid.cells, grid.top_z_m),
    )


def _extents(
    m: LogMeasurements,
    obs: list[sp.PlaneMeasurement],
    obs_T: NDArray[np.float64],
    lm_coeffs: dict[int, NDArray[np.float64]],
    sensor_idx: dict[str, int],
    stamps_ns: NDArray[np.int64],
) -> tuple[NDArray[np.float32], NDArray[np.int64], NDArray[np.int64]]:
    """Voxel samples of each landmark's seen part: the map points near the plane at the keyframes
    where a sensor observed it, with a bit per sensor that saw the sample."""
    points, labels, bits = [], [], []
    for p, T_os in zip(obs, obs_T, strict=True):
        P = m.sensors[p.sensor].map_points.get(int(stamps_ns[p.pose_index]))
        if P is None or not len(P):
            continue
        W = transform_points(T_os, P)
        q = lm_coeffs[p.landmark]
        W = W[np.abs(W @ q[:3] + q[3]) < PLANE_BAND_M]
        points.append(W)
        labels.append(np.full(len(W), p.landmark, np.int64))
        bits.append(np.full(len(W), 1 << sensor_idx[p.sensor], np.int64))
    if not points or not sum(len(w) for w in points):
        return np.zeros((0, 3), np.float32), np.zeros(0, np.int64), np.zeros(0, np.int64)
    W, lm, bit = np.concatenate(points), np.concatenate(labels), np.concatenate(bits)
    keys = np.column_stack([lm, np.floor(W / EXTENT_VOXEL_M).astype(np.int64)])
    cells, cell_of = np.unique(keys, axis=0, return_inverse=True)
    cell_of = cell_of.reshape(-1)
    sums = np.zeros((len(cells), 3))
    np.add.at(sums, cell_of, W)
    mask = np.zeros(len(cells), np.int64)
    np.bitwise_or.at(mask, cell_of, bit)
    xyz = (sums / np.bincount(cell_of, minlength=len(cells))[:, None]).astype(np.float32)
    return _close_vertical_gaps(xyz, cells[:, 0].copy(), mask, lm_coeffs)


def _close_vertical_gaps(
    xyz: NDArray[np.float32],
    lm: NDArray[np.int64],
    mask: NDArray[np.int64],
    lm_coeffs: dict[int, NDArray[np.float64]],
) -> tuple[NDArray[np.float32], NDArray[np.int64], NDArray[np.int64]]:
    """The seen parts of the walls with the vertical gaps up to :data:`WALL_GAP_M` filled.

    A LiDAR sees a far wall as its rings, lines a few decimetres apart; a camera that comes close
    sees the wall between them. Each vertical wall's samples are rasterized in the plane
    (``EXTENT_VOXEL_M`` pixels, along the wall and up), and in every column a gap between two seen
    pixels at most WALL_GAP_M tall is filled, with the sensors of both ends. A doorway or a window
    is taller than that, or has no wall below it."""
    add_xyz, add_lm, add_mask = [xyz], [lm], [mask]
    res = EXTENT_VOXEL_M
    max_gap = round(WALL_GAP_M / res)
    for j in np.unique(lm):
        q = np.asarray(lm_coeffs[int(j)], float)
        n = q[:3] / np.linalg.norm(q[:3])
        if abs(n[2]) > WALL_MAX_NZ:
            continue
        u = np.cross([0.0, 0.0, 1.0], n)
        u /= np.linalg.norm(u)
        v = np.cross(n, u)  # up the wall
        sel = np.flatnonzero(lm == j)
        P = xyz[sel].astype(float)
        ia = np.floor(P @ u / res).astype(np.int64)
        ib = np.floor(P @ v / res).astype(np.int64)
        order = np.lexsort((ib, ia))
        ia, ib, bits = ia[order], ib[order], mask[sel][order]
        same_col = ia[1:] == ia[:-1]
        gap = ib[1:] - ib[:-1] - 1
        fill = np.flatnonzero(same_col & (gap >= 1) & (gap <= max_gap))
        if not len(fill):
            continue
        reps = gap[fill]
        col = np.repeat(ia[fill], reps)
        first = np.repeat(ib[fill] + 1, reps)
        offs = np.arange(len(col)) - np.repeat(np.cumsum(reps) - reps, reps)
        row = first + offs
        p0 = -q[3] / np.linalg.norm(q[:3]) * n
        pts = p0 + ((col + 0.5) * res)[:, None] * u + ((row + 0.5) * res)[:, None] * v
        add_xyz.append(pts.astype(np.float32))
        add_lm.append(np.full(len(pts), j, np.int64))
        add_mask.append(np.repeat(bits[fill] | bits[fill + 1], reps))
    return np.concatenate(add_xyz), np.concatenate(add_lm), np.concatenate(add_mask)
