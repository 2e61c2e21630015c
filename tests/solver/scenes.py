"""Synthetic SCLAM scenes with known truth: a box room, a drive program, three sensors.

Measurements are generated directly (no point clouds) from the truth with the noise the solver is
told about, in numpy only, so the tests check the solver against an independent model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from calibtool.geometry import T_from_xyz_rpy, inv_T
from calibtool.solver.odometry import OdometryIntegrator, planar_motion_matrix
from calibtool.solver.problem import (
    CalibProblem,
    LandmarkInit,
    OdometrySpec,
    PlaneMeasurement,
    SensorMotionObs,
    SensorSpec,
    TrajectoryData,
)
from calibtool.solver.settings import SolverConfig

R_BODY_OPTICAL = Rotation.from_euler("xyz", [-np.pi / 2, 0.0, -np.pi / 2]).as_matrix()
KEYFRAME_DT_S = 0.5
SUBSTEP_DT_S = 0.05
TRUE_TWIST_SCALE = np.array([1.015, 0.985, 0.003])  # scales and curvature bias rad/m
TRUE_DIFF_DRIVE = np.array([0.1012, 0.0991, 0.4060])
NOMINAL_RADIUS_M, NOMINAL_TRACK_M = 0.1, 0.4
PLANE_SIGMA = {"lidar": (math.radians(0.02), 0.0007), "rgbd": (math.radians(0.1), 0.002)}


@dataclass(frozen=True)
class WorldPlane:
    """A plane (4,) in odom, with sample points (P, 3) on its visible patch."""

    id: int
    coeffs: NDArray[np.float64]
    samples: NDArray[np.float64]
    is_floor: bool = False


@dataclass(frozen=True)
class Rig:
    """A sensor: name, type, true T_base_sensor, FOV half-angles (rad) about its view axis, range."""

    name: str
    type: str
    T_base_sensor: NDArray[np.float64]
    half_h_rad: float
    half_v_rad: float
    range_m: float
    optical: bool


@dataclass
class Truth:
    """What generated a scene."""

    T_base_sensor: dict[str, NDArray[np.float64]]
    omega: NDArray[np.float64]
    T_odom_base: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    planes: list[WorldPlane] = field(default_factory=list)


def _rect(center, u, v, half_u, half_v, step=0.5) -> NDArray[np.float64]:
    a = np.arange(-half_u, half_u + 1e-9, step)
    b = np.arange(-half_v, half_v + 1e-9, step)
    A, B = np.meshgrid(a, b)
    return np.asarray(center) + A.reshape(-1, 1) * np.asarray(u) + B.reshape(-1, 1) * np.asarray(v)


def _plane_through(pid, normal, center, u, half_u, half_v, is_floor=False) -> WorldPlane:
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    u = np.asarray(u, float) - n * (n @ np.asarray(u, float))
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    coeffs = np.append(n, -n @ np.asarray(center, float))
    return WorldPlane(pid, coeffs, _rect(center, u, v, half_u, half_v), is_floor)


def room(half_x=4.0, half_y=3.5, height=2.5) -> list[WorldPlane]:
    """Floor, four walls facing inwards and three extra planes (a ramp, a box face, a panel)."""
    h2 = height / 2
    return [
        _plane_through(0, [0, 0, 1], [0, 0, 0], [1, 0, 0], half_x, half_y, is_floor=True),
        _plane_through(1, [-1, 0, 0], [half_x, 0, h2], [0, 1, 0], half_y, h2),
        _plane_through(2, [1, 0, 0], [-half_x, 0, h2], [0, 1, 0], half_y, h2),
        _plane_through(3, [0, -1, 0], [0, half_y, h2], [1, 0, 0], half_x, h2),
        _plane_through(4, [0, 1, 0], [0, -half_y, h2], [1, 0, 0], half_x, h2),
        _plane_through(5, [-0.5, -0.3, 0.81], [2.5, 2.0, 0.4], [0, 1, 0], 0.6, 0.4),
        _plane_through(6, [0.707, 0.707, 0.0], [-2.5, -2.2, 0.5], [0, 0, 1], 0.5, 0.7),
        _plane_through(7, [0.6, -0.6, 0.5], [-3.0, 2.5, 1.0], [0, 0, 1], 0.6, 0.6),
    ]


def rig() -> list[Rig]:
    """A LiDAR on top, two RGB-D cameras in optical frames (z forward) looking left and right."""
    lidar = T_from_xyz_rpy([0.10, 0.02, 0.45], [0.01, -0.02, 0.05])
    kin = T_from_xyz_rpy([0.25, 0.10, 0.35], [0.0, 0.15, 0.6])
    kin[:3, :3] = kin[:3, :3] @ R_BODY_OPTICAL
    xt = T_from_xyz_rpy([0.20, -0.12, 0.30], [0.02, 0.10, -0.7])
    xt[:3, :3] = xt[:3, :3] @ R_BODY_OPTICAL
    return [
        Rig("lidar", "lidar", lidar, math.pi, math.radians(15), 20.0, False),
        Rig("kinect", "rgbd", kin, math.radians(31), math.radians(24), 5.0, True),
        Rig("xtion", "rgbd", xt, math.radians(29), math.radians(22.5), 5.0, True),
    ]


def figure_eight_and_spins(speed=0.4, radius=1.0) -> list[tuple[float, float, float]]:
    """Drive program (v m/s, w rad/s, duration s): figure-eight, spins both ways, straight bits."""
    w = speed / radius
    loop = 2 * math.pi / w
    return [
        (speed, w, loop),
        (speed, -w, loop),
        (0.0, 0.8, 2 * math.pi / 0.8),
        (speed, 0.0, 2.0),
        (0.0, -0.8, 2 * math.pi / 0.8),
        (-speed, 0.0, 2.0),
    ]


def straight_back_and_forth(speed=0.4, length_m=3.0, times=2) -> list[tuple[float, float, float]]:
    """Drive program along base x only."""
    return [(speed, 0.0, length_m / speed), (-speed, 0.0, length_m / speed)] * times


def _se2_exp(vx, w):
    if abs(w) < 1e-9:
        return np.array([vx, 0.0]), 0.0
    return np.array([vx * math.sin(w) / w, vx * (1 - math.cos(w)) / w]), w


def drive(program, start_xy_yaw=(0.0, 0.0, 0.0)) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """True keyframe poses (M, 4, 4) and the true sub-step twists (M-1, K, 2) [v dt, w dt]."""
    twists = []
    for v, w, dur in program:
        n = round(dur / SUBSTEP_DT_S)
        twists += [(v * SUBSTEP_DT_S, w * SUBSTEP_DT_S)] * n
    K = round(KEYFRAME_DT_S / SUBSTEP_DT_S)
    n_int = len(twists) // K
    tw = np.array(twists[: n_int * K]).reshape(n_int, K, 2)
    x, y, th = start_xy_yaw
    poses = [T_from_xyz_rpy([x, y, 0], [0, 0, th])]
    for interval in tw:
        for ds, dth in interval:
            t, _ = _se2_exp(ds, dth)
            c, s = math.cos(th), math.sin(th)
            x, y, th = x + c * t[0] - s * t[1], y + s * t[0] + c * t[1], th + dth
        poses.append(T_from_xyz_rpy([x, y, 0], [0, 0, th]))
    return np.array(poses), tw


ODOM_NOISE_FRACTION = 0.005
ODOM_NOISE_FLOOR_M = 3e-4
ODOM_NOISE_FLOOR_RAD = 3e-4


def odometry_increments(model: str, tw: NDArray[np.float64], rng) -> tuple[list, NDArray[np.float64]]:
    """Raw biased increments per interval from true twists (M-1, K, 2) with random noise, and
    the (M-1, 3) sigmas of each interval's forward / lateral / yaw motion that noise implies."""
    out, sig = [], []
    for interval in tw:
        s_ds = ODOM_NOISE_FLOOR_M + ODOM_NOISE_FRACTION * np.abs(interval[:, 0])
        s_th = ODOM_NOISE_FLOOR_RAD + ODOM_NOISE_FRACTION * np.abs(interval[:, 1])
        ds = interval[:, 0] + s_ds * rng.standard_normal(len(interval))
        dth = interval[:, 1] + s_th * rng.standard_normal(len(interval))
        s_yaw = np.sqrt(np.sum(s_th**2))
        dist = np.sum(np.abs(interval[:, 0]))
        s_fwd = np.sqrt(np.sum(s_ds**2))
        sig.append([s_fwd, s_fwd + 0.5 * dist * s_yaw, s_yaw])
        if model == "twist_scale":
            s_lin, s_ang, curv = TRUE_TWIST_SCALE
            d_odom = ds / s_lin
            out.append(np.column_stack([d_odom, np.zeros(len(ds)), (dth - curv * d_odom) / s_ang]))
        else:
            r_l, r_r, b = TRUE_DIFF_DRIVE
            out.append(np.column_stack([(ds - dth * b / 2) / r_l, (ds + dth * b / 2) / r_r]))
    return out, np.array(sig)


def dead_reckoning(model: str, increments, omega, T0) -> NDArray[np.float64]:
    """Initial poses (M, 4, 4) by integrating raw increments with bias ``omega``."""
    pm = OdometryIntegrator(model, increments).integrate(np.asarray(omega, float))
    poses = [T0]
    for th, t in zip(pm.theta, pm.t, strict=True):
        poses.append(poses[-1] @ planar_motion_matrix(th, t))
    return np.array(poses)


def plane_in_frame(coeffs_world, T_world_frame) -> NDArray[np.float64]:
    """The plane (4,) expressed in the frame whose pose in the world is T_world_frame (4, 4)."""
    n, d = coeffs_world[:3], coeffs_world[3]
    R, t = T_world_frame[:3, :3], T_world_frame[:3, 3]
    return np.append(R.T @ n, n @ t + d)


def _tangent_basis(n) -> NDArray[np.float64]:
    a = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    b1 = np.cross(n, a)
    b1 /= np.linalg.norm(b1)
    return np.column_stack([b1, np.cross(n, b1)])


def visible(r: Rig, T_odom_sensor, plane: WorldPlane, min_points=3) -> bool:
    """Facing the sensor and with enough sample points inside its FOV and range."""
    if plane_in_frame(plane.coeffs, T_odom_sensor)[3] <= 0.05:
        return False
    p = (plane.samples - T_odom_sensor[:3, 3]) @ T_odom_sensor[:3, :3]
    if r.optical:
        fwd, right, up = p[:, 2], p[:, 0], -p[:, 1]
    else:
        fwd, right, up = p[:, 0], -p[:, 1], p[:, 2]
    rng_m = np.linalg.norm(p, axis=1)
    az = np.arctan2(right, fwd)
    el = np.arctan2(up, np.hypot(fwd, right))
    ok = (rng_m < r.range_m) & (rng_m > 0.3) & (np.abs(az) <= r.half_h_rad) & (np.abs(el) <= r.half_v_rad)
    return int(ok.sum()) >= min_points


def noisy_plane(true_coeffs, sensor_type, rng) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Measured plane (4,) and its rank-3 covariance (4, 4)."""
    s_n, s_d = PLANE_SIGMA[sensor_type]
    n = true_coeffs[:3]
    Bm = _tangent_basis(n)
    n_m = n + Bm @ (s_n * rng.standard_normal(2))
    n_m /= np.linalg.norm(n_m)
    meas = np.append(n_m, true_coeffs[3] + s_d * rng.standard_normal())
    G = np.zeros((4, 3))
    G[:3, :2] = _tangent_basis(n_m)
    G[3, 2] = 1.0
    return meas, G @ np.diag([s_n**2, s_n**2, s_d**2]) @ G.T


def perturb(T, rng, trans_m=0.2, rot_rad=math.radians(10)) -> NDArray[np.float64]:
    """T moved by trans_m along and rotated by rot_rad about random axes."""
    u = rng.normal(size=3)
    a = rng.normal(size=3)
    out = np.array(T, float)
    out[:3, :3] = Rotation.from_rotvec(rot_rad * a / np.linalg.norm(a)).as_matrix() @ out[:3, :3]
    out[:3, 3] += trans_m * u / np.linalg.norm(u)
    return out


def _random_pose_noise(rng, s_t, s_r) -> NDArray[np.float64]:
    dT = np.eye(4)
    dT[:3, :3] = Rotation.from_rotvec(s_r * rng.standard_normal(3)).as_matrix()
    dT[:3, 3] = s_t * rng.standard_normal(3)
    return dT


@dataclass
class LogData:
    """Everything generated for one log."""

    trajectory: TrajectoryData
    motions: list[SensorMotionObs]
    planes: list[PlaneMeasurement]
    landmarks: dict[tuple[str, int], LandmarkInit]
    T_true: NDArray[np.float64]


def make_log(
    name,
    program,
    model,
    sensors: list[SensorSpec],
    rigs: list[Rig],
    world,
    rng,
    start=(0, 0, 0),
    motion_gap=2,
    rgbd_every=1,
    odom_sigmas_given=True,
) -> LogData:
    """Generate one log: odometry, LiDAR motions, plane measurements, landmark inits."""
    T_true, tw = drive(program, start)
    inc, odom_sigmas = odometry_increments(model, tw, rng)
    spec_omega = (
        np.array([1.0, 1.0, 0.0])
        if model == "twist_scale"
        else np.array([NOMINAL_RADIUS_M] * 2 + [NOMINAL_TRACK_M])
    )
    T_init = dead_reckoning(model, inc, spec_omega, T_true[0])
    M = len(T_true)
    motions, planes, lms = [], [], {}
    init_ext = {s.name: s.T_base_sensor_init for s in sensors}
    for r in rigs:
        if r.type == "lidar":
            for i in range(0, M - motion_gap, 1):
                j = i + motion_gap
                true_rel = inv_T(r.T_base_sensor) @ inv_T(T_true[i]) @ T_true[j] @ r.T_base_sensor
                meas = true_rel @ _random_pose_noise(rng, 0.018, math.radians(0.4))
                motions.append(SensorMotionObs(name, r.name, i, j, meas))
        for i in range(0, M, 1 if r.type == "lidar" else rgbd_every):
            T_os = T_true[i] @ r.T_base_sensor
            for wp in world:
                if not visible(r, T_os, wp):
                    continue
                meas, cov = noisy_plane(plane_in_frame(wp.coeffs, T_os), r.type, rng)
                planes.append(PlaneMeasurement(name, i, r.name, wp.id, meas, cov))
                if (name, wp.id) not in lms:
                    T_init_os = T_init[i] @ init_ext[r.name]
                    lms[(name, wp.id)] = LandmarkInit(
                        wp.id, plane_in_frame(meas, inv_T(T_init_os)), wp.is_floor
                    )
    stamps = np.arange(M, dtype=np.int64) * int(KEYFRAME_DT_S * 1e9)
    traj = TrajectoryData(name, stamps, T_init, tuple(inc), odom_sigmas if odom_sigmas_given else None)
    return LogData(traj, motions, planes, lms, T_true)


def make_problem(
    programs: dict[str, list],
    model="twist_scale",
    seed=0,
    settings: SolverConfig | None = None,
    sensor_names=("lidar", "kinect", "xtion"),
    perturb_start=True,
    **log_kw,
) -> tuple[CalibProblem, Truth]:
    """A multi-sensor problem over one log per drive program, and its truth."""
    rng = np.random.default_rng(seed)
    rigs = [r for r in rig() if r.name in sensor_names]
    world = room()
    sensors = [
        SensorSpec(
            r.name,
            f"{r.name}_frame",
            r.type,
            perturb(r.T_base_sensor, rng) if perturb_start else r.T_base_sensor,
        )
        for r in rigs
    ]
    odo = (
        OdometrySpec.twist_scale()
        if model == "twist_scale"
        else OdometrySpec.diff_drive(NOMINAL_RADIUS_M, NOMINAL_TRACK_M, prior_sigma_m=0.005)
    )
    logs = [make_log(n, prog, model, sensors, rigs, world, rng, **log_kw) for n, prog in programs.items()]
    truth = Truth(
        {r.name: r.T_base_sensor for r in rigs},
        TRUE_TWIST_SCALE if model == "twist_scale" else TRUE_DIFF_DRIVE,
        {n: lg.T_true for n, lg in zip(programs, logs, strict=True)},
        world,
    )
    problem = CalibProblem(
        sensors=tuple(sensors),
        odometry=odo,
        trajectories=tuple(lg.trajectory for lg in logs),
        motions=tuple(m for lg in logs for m in lg.motions),
        planes=tuple(p for lg in logs for p in lg.planes),
        landmarks={k: v for lg in logs for k, v in lg.landmarks.items()},
        settings=settings or SolverConfig(),
    )
    return problem, truth
