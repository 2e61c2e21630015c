"""A hand-built CalibrationResult with every field filled, shared by the report tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calibtool.geometry import T_from_xyz_rpy
from calibtool.result import (
    CalibrationResult,
    MapConsistency,
    OdometryEstimate,
    ReportData,
    SensorEstimate,
    TrajectoryOut,
)

START_NS = 1_700_000_000_123_456_789


def _covariance(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    A = rng.normal(scale=scale, size=(n, n))
    return A @ A.T + np.eye(n) * scale**2


def _room(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3) float32 points on the four walls and the floor of a 6 m x 4 m room."""
    side = rng.integers(0, 5, n)
    u, v = rng.uniform(0, 1, n), rng.uniform(0, 2.5, n)
    x = np.where(side == 0, 0.0, np.where(side == 1, 6.0, 6.0 * u))
    y = np.where(side == 2, 0.0, np.where(side == 3, 4.0, 4.0 * u))
    x = np.where(side == 4, 6.0 * u, x)
    y = np.where(side == 4, 4.0 * rng.uniform(0, 1, n), y)
    z = np.where(side == 4, 0.0, v)
    return np.stack([x, y, z], axis=1).astype(np.float32)


def _trajectory(label: str, scale: float) -> TrajectoryOut:
    k = np.arange(50)
    theta = 0.1 * k
    T = np.repeat(np.eye(4)[None], len(k), axis=0)
    T[:, :3, :3] = [T_from_xyz_rpy([0, 0, 0], [0.0, 0.0, th])[:3, :3] for th in theta]
    T[:, 0, 3] = 3.0 + scale * 1.5 * np.cos(theta)
    T[:, 1, 3] = 2.0 + scale * 1.5 * np.sin(theta)
    stamps = START_NS + k * 100_000_001
    return TrajectoryOut(name="run 1", stamps_ns=stamps, T_odom_base=T, label=label)


def make_result(seed: int = 7) -> CalibrationResult:
    """Two sensors (one with yaw near pi), twist_scale odometry, trajectories and plot data."""
    rng = np.random.default_rng(seed)
    lidar = SensorEstimate(
        name="lidar",
        frame_id="velodyne",
        parent_frame="base_link",
        topic="/velodyne_points",
        type="lidar",
        T_base_sensor=T_from_xyz_rpy([0.31234567891, -0.0123, 0.85], [0.01, -0.02, 0.7]),
        covariance=_covariance(rng, 6, 1e-3),
        observable={
            "x": "observable",
            "y": "observable",
            "z": "unobservable",
            "roll": "observable",
            "pitch": "observable",
            "yaw": "weak",
        },
        T_base_sensor_initial=T_from_xyz_rpy([0.3, 0.0, 0.8], [0.0, 0.0, 0.68]),
    )
    kinect = SensorEstimate(
        name="kinect",
        frame_id="kinect_depth_optical_frame",
        parent_frame="base_link",
        topic="/kinect/points",
        type="rgbd",
        T_base_sensor=T_from_xyz_rpy([-0.2, 0.1, 0.4], [-1.5, 0.3, 3.1]),
        covariance=_covariance(rng, 6, 2e-3),
        observable={p: "observable" for p in ("x", "y", "z", "roll", "pitch", "yaw")},
        T_base_sensor_initial=T_from_xyz_rpy([-0.21, 0.1, 0.41], [-1.57, 0.3, 3.14]),
    )
    odom = OdometryEstimate(
        model="twist_scale",
        params={"linear_scale": 1.0123, "angular_scale": 0.9876},
        covariance=_covariance(rng, 2, 1e-3),
        param_names=("linear_scale", "angular_scale"),
        observable={"linear_scale": "observable", "angular_scale": "observable"},
    )
    room = _room(rng, 30_000)
    report = ReportData(
        residuals={"plane": rng.normal(size=400), "motion": rng.standard_t(3, size=300)},
        residual_units={"plane": "m"},
        map_before={"lidar": room[:15_000] + np.float32([0.05, 0.02, 0.0]), "kinect": room[15_000:] - 0.05},
        map_after={"lidar": room[:15_000], "kinect": room[15_000:]},
        map_times_s={
            "lidar": np.repeat(np.arange(50) * 0.1, 300),
            "kinect": np.repeat(np.arange(30) * 0.2, 500),
        },
        tolerances={
            "translation_m": 0.01,
            "rotation_rad": 0.0035,
            "linear_scale": 0.005,
            "angular_scale": 0.005,
        },
    )
    return CalibrationResult(
        status="degenerate",
        base_frame="base_link",
        sensors={"lidar": lidar, "kinect": kinect},
        odometry=odom,
        unobservable_directions=["z of lidar: no floor seen; stays at its prior"],
        timing_s={"read": 1.25, "frontend": 3.5, "solve": 0.75, "total": 5.5},
        convergence=[
            {"iteration": i, "cost": 100.0 * 0.3**i, "param_change": 0.1 * 0.2**i} for i in range(6)
        ],
        provenance={
            "calibtool": "0.1.0",
            "dependencies": {"numpy": "2.4.6"},
            "inputs": [{"path": "/data/run1.mcap", "size_bytes": 10, "sha256": "ab" * 32}],
            "seed": 3,
            "command": "calibtool solve run1.mcap --out run",
        },
        effective_config={
            "robot": {"base_frame": "base_link", "odometry": {"model": "twist_scale"}},
            "sensors": [{"name": "lidar", "topic": "/velodyne_points", "type": "lidar"}],
        },
        trajectories=[_trajectory("optimized", 1.0), _trajectory("wheel_odometry", 1.02)],
        report_data=report,
        map_consistency={
            "lidar": MapConsistency(0.0412, 0.0123456789, 0.118, 0.0311, 3987),
            "kinect": MapConsistency(0.0501, 0.0219, 0.166, 0.052, 2511),
        },
    )


@pytest.fixture()
def result() -> CalibrationResult:
    return make_result()


@pytest.fixture(scope="session")
def written(tmp_path_factory: pytest.TempPathFactory) -> tuple[CalibrationResult, Path]:
    """The sample result written once, with report.html, into a fresh run directory."""
    from calibtool.report import write_run_dir

    r = make_result()
    out = tmp_path_factory.mktemp("written") / "run"
    write_run_dir(r, out)
    return r, out
