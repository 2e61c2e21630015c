"""Synthetic calibration problems of any length for timing the back end: a slalom down a corridor.

A straight corridor lined with wall panels (each a separate plane landmark, a few centimetres
proud of or behind its neighbours and slightly turned), pillar faces across the corridor and tilted
panels every few metres, and the floor. The robot drives a slalom (yaw rate ``A cos(2 pi t / P)``,
so the curvature changes sign all the time and every extrinsic parameter is observable) at
0.4 m/s with a keyframe every 0.5 s; a LiDAR and two RGB-D cameras (the rig of
``tests/solver/scenes.py``) measure planes at every keyframe, the LiDAR also its own motion over
two keyframes. Measurements, odometry noise and bias, and the starting values come from the
helpers of ``tests/solver/scenes.py`` (generated from the truth with the noise the solver is told
about); what is new here is the corridor, the slalom and a visibility test that looks only at
planes within sensor range, so generating 5 000 keyframes stays linear too.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the project root, for tests.solver.scenes

from calibtool.geometry import T_from_xyz_rpy, inv_T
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
from tests.solver.scenes import (
    KEYFRAME_DT_S,
    ODOM_NOISE_FLOOR_M,
    ODOM_NOISE_FLOOR_RAD,
    ODOM_NOISE_FRACTION,
    PLANE_SIGMA,
    SUBSTEP_DT_S,
    TRUE_TWIST_SCALE,
    WorldPlane,
    dead_reckoning,
    perturb,
    plane_in_frame,
    rig,
    visible,
)

SPEED_MPS = 0.4
SLALOM_RATE_RADPS = 0.35
SLALOM_PERIOD_S = 10.0
HALF_WIDTH_M = 1.3
HEIGHT_M = 2.5
PANEL_M = 6.0
FEATURE_EVERY_M = 5.0
LIDAR_RANGE_M = 6.0
LOOKUP_M = 7.0
MOTION_GAP = 2
MOTION_SIGMA = (0.018, math.radians(0.4))


@dataclass(frozen=True)
class Corridor:
    """Plane landmarks (without the floor) sorted by the x of their centre."""

    planes: list[WorldPlane]
    center_x: NDArray[np.float64]

    def near(self, x: float) -> list[WorldPlane]:
        lo, hi = np.searchsorted(self.center_x, [x - LOOKUP_M, x + LOOKUP_M])
        return self.planes[lo:hi]


def _patch(pid: int, normal, center, u, half_u: float, half_v: float, step: float = 0.5) -> WorldPlane:
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    u = np.asarray(u, float) - n * (n @ np.asarray(u, float))
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    a = np.arange(-half_u, half_u + 1e-9, step)
    b = np.arange(-half_v, half_v + 1e-9, step)
    A, B = np.meshgrid(a, b)
    samples = np.asarray(center, float) + A.reshape(-1, 1) * u + B.reshape(-1, 1) * v
    return WorldPlane(pid, np.append(n, -n @ np.asarray(center, float)), samples)


def corridor(length_m: float, rng: np.random.Generator) -> Corridor:
    """Wall panels on both sides, pillar faces and tilted panels; ids from 1 (0 is the floor)."""
    planes: list[WorldPlane] = []
    pid = 1
    for x0 in np.arange(-5.0, length_m + 10.0, PANEL_M):
        for side in (1.0, -1.0):
            yaw = rng.normal(0.0, math.radians(1.0))
            normal = [-side * math.sin(yaw), -side * math.cos(yaw), 0.0]
            y = side * (HALF_WIDTH_M + rng.uniform(-0.05, 0.05))
            planes.append(
                _patch(
                    pid,
                    normal,
                    [x0 + PANEL_M / 2, y, HEIGHT_M / 2],
                    [1, 0, 0],
                    PANEL_M / 2 - 0.1,
                    HEIGHT_M / 2 - 0.1,
                )
            )
            pid += 1
    for k, x0 in enumerate(np.arange(2.0, length_m + 10.0, FEATURE_EVERY_M)):
        side = 1.0 if k % 2 else -1.0
        # a pillar face across the corridor (facing the robot) and a tilted panel on the other wall
        planes.append(
            _patch(pid, [-1.0, 0.0, 0.0], [x0, side * (HALF_WIDTH_M - 0.25), 1.0], [0, 1, 0], 0.25, 1.0)
        )
        planes.append(
            _patch(
                pid + 1,
                [-0.5, side * 0.6, 0.62],
                [x0 + 1.0, -side * (HALF_WIDTH_M - 0.3), 0.4],
                [1, 0, 0],
                0.5,
                0.3,
                step=0.25,
            )
        )
        pid += 2
    planes.sort(key=lambda p: float(p.samples[:, 0].mean()))
    return Corridor(planes, np.array([p.samples[:, 0].mean() for p in planes]))


def slalom_twists(n_keyframes: int) -> NDArray[np.float64]:
    """True sub-step twists (n_keyframes - 1, K, 2) ``[v dt, w dt]`` of the slalom."""
    K = round(KEYFRAME_DT_S / SUBSTEP_DT_S)
    t = (np.arange((n_keyframes - 1) * K) + 0.5) * SUBSTEP_DT_S  # mid-step: no net heading drift
    w = SLALOM_RATE_RADPS * np.cos(2 * math.pi * t / SLALOM_PERIOD_S)
    tw = np.column_stack([np.full(len(t), SPEED_MPS * SUBSTEP_DT_S), w * SUBSTEP_DT_S])
    return tw.reshape(n_keyframes - 1, K, 2)


def integrate(tw: NDArray[np.float64], start: tuple[float, float, float]) -> NDArray[np.float64]:
    """True keyframe poses (M, 4, 4) from the sub-step twists (exact SE(2) integration)."""
    x, y, th = start
    poses = [T_from_xyz_rpy([x, y, 0.0], [0.0, 0.0, th])]
    for interval in tw:
        for ds, dth in interval:
            if abs(dth) < 1e-12:
                fx, fy = ds, 0.0
            else:
                fx, fy = ds * math.sin(dth) / dth, ds * (1 - math.cos(dth)) / dth
            c, s = math.cos(th), math.sin(th)
            x, y, th = x + c * fx - s * fy, y + s * fx + c * fy, th + dth
        poses.append(T_from_xyz_rpy([x, y, 0.0], [0.0, 0.0, th]))
    return np.array(poses)


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _tangent_basis(n: NDArray[np.float64]) -> NDArray[np.float64]:
    a = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    b1 = _cross(n, a)
    b1 /= math.sqrt(b1 @ b1)
    return np.column_stack([b1, _cross(n, b1)])


def noisy_plane(true_coeffs, sensor_type: str, rng: np.random.Generator) -> tuple[NDArray, NDArray]:
    """``tests.solver.scenes.noisy_plane`` (same model and draws) with a cheaper cross product."""
    s_n, s_d = PLANE_SIGMA[sensor_type]
    n = true_coeffs[:3]
    n_m = n + _tangent_basis(n) @ (s_n * rng.standard_normal(2))
    n_m /= math.sqrt(n_m @ n_m)
    meas = np.append(n_m, true_coeffs[3] + s_d * rng.standard_normal())
    G = np.zeros((4, 3))
    G[:3, :2] = _tangent_basis(n_m)
    G[3, 2] = 1.0
    return meas, G @ np.diag([s_n**2, s_n**2, s_d**2]) @ G.T


def twist_increments(
    tw: NDArray[np.float64], truth: NDArray[np.float64], rng: np.random.Generator
) -> tuple[list[NDArray[np.float64]], NDArray[np.float64]]:
    """``tests.solver.scenes.odometry_increments`` (same noise model) for a given twist_scale truth.

    truth: (linear_scale, angular_scale, curvature_radpm). Returns the raw (K, 3) increments per
    interval and the (M-1, 3) forward / lateral / yaw sigmas the noise implies.
    """
    s_lin, s_ang, curv = truth
    out, sig = [], []
    for interval in tw:
        s_ds = ODOM_NOISE_FLOOR_M + ODOM_NOISE_FRACTION * np.abs(interval[:, 0])
        s_th = ODOM_NOISE_FLOOR_RAD + ODOM_NOISE_FRACTION * np.abs(interval[:, 1])
        ds = interval[:, 0] + s_ds * rng.standard_normal(len(interval))
        dth = interval[:, 1] + s_th * rng.standard_normal(len(interval))
        s_yaw = float(np.sqrt(np.sum(s_th**2)))
        s_fwd = float(np.sqrt(np.sum(s_ds**2)))
        sig.append([s_fwd, s_fwd + 0.5 * float(np.sum(np.abs(interval[:, 0]))) * s_yaw, s_yaw])
        d_odom = ds / s_lin
        out.append(np.column_stack([d_odom, np.zeros(len(ds)), (dth - curv * d_odom) / s_ang]))
    return out, np.array(sig)


def _pose_noise(rng: np.random.Generator, s_t: float, s_r: float) -> NDArray[np.float64]:
    from scipy.spatial.transform import Rotation

    dT = np.eye(4)
    dT[:3, :3] = Rotation.from_rotvec(s_r * rng.standard_normal(3)).as_matrix()
    dT[:3, 3] = s_t * rng.standard_normal(3)
    return dT


@dataclass(frozen=True)
class SyntheticCase:
    """A problem and its truth: T_base_sensor per sensor, odometry bias by parameter name, poses (M, 4, 4)."""

    problem: CalibProblem
    T_base_sensor_true: dict[str, NDArray[np.float64]]
    odometry_true: dict[str, float]
    T_odom_base_true: NDArray[np.float64]


def corridor_problem(
    n_keyframes: int, seed: int = 0, curvature_radpm: float = 0.0, settings: SolverConfig | None = None
) -> SyntheticCase:
    """A one-log problem of ``n_keyframes`` keyframes (see the module docstring).

    The extrinsics start off the truth by 4 cm and 3 degrees (the simulator's /tf_static error),
    the odometry bias at its nominal value (1, 1, 0) against a true linear and angular scale of the
    scenes' ``TRUE_TWIST_SCALE`` and a curvature bias of ``curvature_radpm`` (rad/m), the poses by
    dead reckoning. A curvature bias bends the dead-reckoned start by ``curvature_radpm`` rad per
    metre driven (3 rad over the 1 000 m of 5 000 keyframes at 0.003 rad/m).
    """
    rng = np.random.default_rng(seed)
    rigs = [replace(r, range_m=LIDAR_RANGE_M) if r.type == "lidar" else r for r in rig()]
    tw = slalom_twists(n_keyframes)
    start = (0.0, -0.35, 0.0)
    T_true = integrate(tw, start)
    world = corridor(float(T_true[-1, 0, 3]) + 1.0, rng)
    sensors = [
        SensorSpec(r.name, f"{r.name}_frame", r.type, perturb(r.T_base_sensor, rng, 0.04, math.radians(3.0)))
        for r in rigs
    ]
    odometry = OdometrySpec.twist_scale()
    true_bias = np.array([*TRUE_TWIST_SCALE[:2], curvature_radpm])
    inc, odom_sigmas = twist_increments(tw, true_bias, rng)
    T_init = dead_reckoning("twist_scale", inc, odometry.initial_vector(), T_true[0])
    init_ext = {s.name: s.T_base_sensor_init for s in sensors}
    motions: list[SensorMotionObs] = []
    planes: list[PlaneMeasurement] = []
    landmarks: dict[tuple[str, int], LandmarkInit] = {}
    fx, fy = np.meshgrid(np.arange(-6.0, 6.01, 0.5), np.arange(-HALF_WIDTH_M, HALF_WIDTH_M + 1e-9, 0.5))
    for i in range(n_keyframes):
        x_i = float(T_true[i, 0, 3])
        floor = WorldPlane(
            0,
            np.array([0.0, 0.0, 1.0, 0.0]),
            np.column_stack([fx.ravel() + x_i, fy.ravel(), np.zeros(fx.size)]),
            is_floor=True,
        )
        candidates = [floor, *world.near(x_i)]
        for r in rigs:
            T_os = T_true[i] @ r.T_base_sensor
            for wp in candidates:
                if not visible(r, T_os, wp):
                    continue
                meas, cov = noisy_plane(plane_in_frame(wp.coeffs, T_os), r.type, rng)
                planes.append(PlaneMeasurement("corridor", i, r.name, wp.id, meas, cov))
                if ("corridor", wp.id) not in landmarks:
                    T_init_os = T_init[i] @ init_ext[r.name]
                    landmarks[("corridor", wp.id)] = LandmarkInit(
                        wp.id, plane_in_frame(meas, inv_T(T_init_os)), wp.is_floor
                    )
            if r.type == "lidar" and i + MOTION_GAP < n_keyframes:
                j = i + MOTION_GAP
                X = r.T_base_sensor
                true_rel = inv_T(X) @ inv_T(T_true[i]) @ T_true[j] @ X
                motions.append(
                    SensorMotionObs("corridor", r.name, i, j, true_rel @ _pose_noise(rng, *MOTION_SIGMA))
                )
    stamps = np.arange(n_keyframes, dtype=np.int64) * round(KEYFRAME_DT_S * 1e9)
    traj = TrajectoryData("corridor", stamps, T_init, tuple(inc), odom_sigmas)
    problem = CalibProblem(
        sensors=tuple(sensors),
        odometry=odometry,
        trajectories=(traj,),
        motions=tuple(motions),
        planes=tuple(planes),
        landmarks=landmarks,
        settings=settings or SolverConfig(),
    )
    truth = dict(zip(odometry.param_names, map(float, true_bias), strict=True))
    return SyntheticCase(problem, {r.name: r.T_base_sensor for r in rigs}, truth, T_true)
