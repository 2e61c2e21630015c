"""Malformed problems raise SolverError naming the contract; settings reject unknown keys."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from pydantic import ValidationError

from calibtool.errors import SolverError
from calibtool.solver.problem import (
    CalibProblem,
    LandmarkInit,
    OdometrySpec,
    PlaneMeasurement,
    SensorMotionObs,
)
from calibtool.solver.settings import ObservabilitySettings, SolverConfig
from calibtool.solver.solve import solve

from . import scenes


@pytest.fixture(scope="module")
def small() -> CalibProblem:
    problem, _ = scenes.make_problem({"spin": [(0.0, 0.8, 3.0)]}, seed=1, sensor_names=("lidar", "kinect"))
    return problem


def test_small_problem_is_valid(small: CalibProblem) -> None:
    assert solve(small).status in ("ok", "degenerate")


def test_unknown_sensor_in_plane(small: CalibProblem) -> None:
    p = replace(small.planes[0], sensor="velodyne")
    with pytest.raises(SolverError, match=r"expected a known log, sensor and pose index"):
        solve(replace(small, planes=(p, *small.planes[1:])))


def test_plane_without_landmark(small: CalibProblem) -> None:
    p = replace(small.planes[0], landmark=99)
    with pytest.raises(SolverError, match=r"landmark 99.*add its LandmarkInit"):
        solve(replace(small, planes=(p, *small.planes[1:])))


def test_non_unit_normal(small: CalibProblem) -> None:
    p = replace(small.planes[0], coeffs=np.array([0.0, 0.0, 2.0, 1.0]))
    with pytest.raises(SolverError, match=r"unit-normal coeffs"):
        solve(replace(small, planes=(p, *small.planes[1:])))


def test_indefinite_plane_covariance(small: CalibProblem) -> None:
    p = replace(small.planes[0], covariance=-np.eye(4))
    with pytest.raises(SolverError, match=r"positive semi-definite"):
        solve(replace(small, planes=(p, *small.planes[1:])))


def test_wrong_increment_shape(small: CalibProblem) -> None:
    traj = small.trajectories[0]
    bad = replace(traj, increments=(np.zeros((3, 2)), *traj.increments[1:]))
    with pytest.raises(SolverError, match=r"\(K >= 1, 3\) finite twist_scale increments"):
        solve(replace(small, trajectories=(bad,)))


def test_missing_interval(small: CalibProblem) -> None:
    traj = small.trajectories[0]
    with pytest.raises(SolverError, match=r"expected \d+ intervals"):
        solve(replace(small, trajectories=(replace(traj, increments=traj.increments[1:]),)))


def test_motion_indices_out_of_order(small: CalibProblem) -> None:
    m = SensorMotionObs("spin", "lidar", 3, 1, np.eye(4))
    with pytest.raises(SolverError, match=r"0 <= i < j < M"):
        solve(replace(small, motions=(m,)))


def test_non_rigid_extrinsic(small: CalibProblem) -> None:
    s = replace(small.sensors[0], T_base_sensor_init=2 * np.eye(4))
    with pytest.raises(SolverError, match=r"rigid transform"):
        solve(replace(small, sensors=(s, *small.sensors[1:])))


def test_odometry_parameters_must_match_the_model(small: CalibProblem) -> None:
    odo = OdometrySpec("diff_drive", {"linear_scale": 1.0}, {"linear_scale": 0.1})
    with pytest.raises(SolverError, match=r"track_width_m"):
        solve(replace(small, odometry=odo))


def test_landmark_key_must_match_its_id(small: CalibProblem) -> None:
    lms = dict(small.landmarks)
    lms[("spin", 42)] = LandmarkInit(41, np.array([0.0, 0.0, 1.0, 0.0]))
    with pytest.raises(SolverError, match=r"landmark \('spin', 42\)"):
        solve(replace(small, landmarks=lms))


def test_measurement_on_the_wrong_side_is_rejected_not_fatal(small: CalibProblem) -> None:
    p = small.planes[0]
    flipped = PlaneMeasurement(p.log, p.pose_index, p.sensor, p.landmark, -p.coeffs, p.covariance)
    out = solve(replace(small, planes=(*small.planes, flipped)))
    assert out.diagnostics["rejected_planes"] == 1.0


def test_settings_reject_unknown_keys_and_are_frozen() -> None:
    with pytest.raises(ValidationError, match="max_iteratons"):
        SolverConfig.model_validate({"optimizer": {"max_iteratons": 3}})
    cfg = SolverConfig()
    with pytest.raises(ValidationError):
        cfg.optimizer.max_iterations = 3  # type: ignore[misc]
    with pytest.raises(ValidationError, match="unobservable_sigma_ratio"):
        ObservabilitySettings(weak_sigma_ratio=10.0, unobservable_sigma_ratio=5.0)
    assert SolverConfig.model_validate(cfg.model_dump()) == cfg


def test_settings_module_does_not_import_gtsam() -> None:
    code = "import sys, calibtool.solver.settings, calibtool.solver.problem; print('gtsam' in sys.modules)"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "False"


def test_non_rigid_initial_base_pose(small: CalibProblem) -> None:
    traj = small.trajectories[0]
    T = np.array(traj.T_odom_base_init, float)
    T[len(T) // 2, 0, 0] += 1e-3
    bad = replace(small, trajectories=(replace(traj, T_odom_base_init=T), *small.trajectories[1:]))
    with pytest.raises(SolverError, match=r"T_odom_base_init: expected \(\d+, 4, 4\) rigid transforms"):
        solve(bad)
