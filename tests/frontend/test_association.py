"""Plane landmark association across keyframes and sensors, and the floor."""

from __future__ import annotations

import numpy as np
import pytest

from calibtool.errors import FrontendError
from calibtool.frontend.association import associate_planes
from calibtool.frontend.floor import find_floor_in_sensor
from calibtool.frontend.settings import AssociationSettings, FloorSettings
from calibtool.geometry import T_from_xyz_rpy, make_T, transform_points
from calibtool.model import PlaneObs

from .synthetic import R_BODY_OPTICAL, box_room, cast_rays, perturb_poses, plane_in_sensor, rich_planar_path

# floor, ceiling, 4 walls, and a cabinet front 1 m in front of the +x wall, parallel to it
PLANES = np.r_[box_room(), [[-1.0, 0.0, 0.0, 4.0]]]
CABINET_Y = (-3.6, -1.0)
X_LIDAR = T_from_xyz_rpy([0.2, 0.0, 0.8], [0.0, 0.0, 0.0])
X_CAMERA = make_T(T_from_xyz_rpy([0, 0, 0], [0.0, 0.1, 0.0])[:3, :3] @ R_BODY_OPTICAL, [0.3, 0.0, 0.6])
FLOOR = FloorSettings()


def _obs(
    k: int, T_world_sensor: np.ndarray, sensor: str, stamp_ns: int, rng: np.random.Generator
) -> PlaneObs:
    """An observation of plane k whose centroid is the sensor's foot point on it (noisy coeffs)."""
    q = plane_in_sensor(PLANES[k], T_world_sensor)
    foot = -q[3] * q[:3]
    noisy = q + np.r_[rng.normal(0, 1e-3, 3), rng.normal(0, 1e-3)]
    noisy[:3] /= np.linalg.norm(noisy[:3])
    cov = np.diag([1e-6, 1e-6, 1e-6, 1e-6])
    return PlaneObs(sensor, stamp_ns, noisy, cov, foot, np.array([1.5, 0.8]), 800, 0.01)


def _visible(T_world_sensor: np.ndarray, sensor: str) -> list[int]:
    """Planes a sensor sees: LiDAR all walls and the floor (the cabinet hides its wall behind it
    for y in the cabinet's span), the camera the floor and what its optical axis hits."""
    p = T_world_sensor[:3, 3]
    in_front_of_cabinet = CABINET_Y[0] <= p[1] <= CABINET_Y[1]
    if sensor == "lidar":
        return [0, 3, 4, 5] + ([6] if in_front_of_cabinet else [2])
    hit_pt, hit = cast_rays(PLANES[:6], T_world_sensor, np.array([[0.0, 0.0, 1.0]]), 5.0)
    if not len(hit) or hit[0] == 0:
        return [0]
    world_hit = transform_points(T_world_sensor, hit_pt)[0]
    k = 6 if hit[0] == 2 and CABINET_Y[0] <= world_hit[1] <= CABINET_Y[1] else int(hit[0])
    return [0, k]


def _scene(rng: np.random.Generator) -> tuple[list[PlaneObs], np.ndarray, list[int]]:
    """Observations of both sensors along a path (every 0.5 s), their poses, their true plane."""
    path = rich_planar_path()[::5]
    path[:, :2, 3] += [-2.0, 2.0]  # keep the path inside the room
    obs, poses, truth = [], [], []
    for k, T_wb in enumerate(path):
        for sensor, X in (("lidar", X_LIDAR), ("kinect", X_CAMERA)):
            T_ws = T_wb @ X
            for plane in _visible(T_ws, sensor):
                obs.append(_obs(plane, T_ws, sensor, k * 500_000_000, rng))
                poses.append(T_ws)
                truth.append(plane)
    return obs, np.stack(poses), truth


def _check_grouping(ids: np.ndarray, truth: list[int]) -> None:
    truth_arr = np.asarray(truth)
    for lm in np.unique(ids[ids >= 0]):
        assert len(np.unique(truth_arr[ids == lm])) == 1, "a landmark mixes different planes"
    for plane in np.unique(truth_arr):
        assert len(np.unique(ids[truth_arr == plane])) == 1, f"plane {plane} split or dropped"


def test_groups_walls_across_poses_and_sensors_and_finds_the_floor() -> None:
    rng = np.random.default_rng(0)
    obs, poses, truth = _scene(rng)
    noisy_poses = perturb_poses(poses, rng, 0.01, np.radians(0.3))
    assoc = associate_planes(obs, noisy_poses, AssociationSettings(), FLOOR)
    _check_grouping(assoc.landmark_ids, truth)
    truth_arr = np.asarray(truth)
    assert assoc.floor_landmark == assoc.landmark_ids[truth_arr == 0][0]
    kinect_walls = {truth[i] for i, o in enumerate(obs) if o.sensor == "kinect" and truth[i] != 0}
    assert len(kinect_walls) >= 3  # the camera shares several walls with the LiDAR
    for plane in np.unique(truth_arr):
        lm = assoc.landmark_ids[truth_arr == plane][0]
        q = assoc.landmarks_world[lm]
        assert abs(q[:3] @ PLANES[plane, :3]) > np.cos(np.radians(0.5))
        assert abs(q[3] - PLANES[plane, 3] * np.sign(q[:3] @ PLANES[plane, :3])) < 0.02
    assert assoc.n_observations.sum() == len(obs)
    tagged = assoc.apply(obs)
    assert [o.landmark for o in tagged] == assoc.landmark_ids.tolist()


def test_parallel_planes_one_metre_apart_stay_separate() -> None:
    rng = np.random.default_rng(1)
    obs, poses, truth = _scene(rng)
    assoc = associate_planes(obs, poses, AssociationSettings(distance_gate_m=0.3), FLOOR)
    truth_arr = np.asarray(truth)
    wall, cabinet = assoc.landmark_ids[truth_arr == 2][0], assoc.landmark_ids[truth_arr == 6][0]
    assert wall != cabinet and wall >= 0 and cabinet >= 0


def test_result_does_not_depend_on_input_order() -> None:
    rng = np.random.default_rng(2)
    obs, poses, truth = _scene(rng)
    a = associate_planes(obs, poses, AssociationSettings(), FLOOR)
    perm = rng.permutation(len(obs))
    b = associate_planes([obs[i] for i in perm], poses[perm], AssociationSettings(), FLOOR)
    _check_grouping(b.landmark_ids, [truth[i] for i in perm])
    assert np.array_equal(a.landmark_ids[perm], b.landmark_ids)  # same numbering: by first sighting
    assert np.allclose(a.landmarks_world, b.landmarks_world)


def test_recent_matching_survives_heading_drift() -> None:
    """Wheel odometry with a 2 % heading-scale error: walls drift by degrees over the log."""
    rng = np.random.default_rng(3)
    obs, poses, truth = _scene(rng)
    stamps = np.array([o.stamp_ns for o in obs]) * 1e-9
    yaw_drift_rad = 0.004 * stamps  # 2 % of the path's 0.2 rad/s average turn rate
    drifted = np.stack(
        [T_from_xyz_rpy(np.zeros(3), [0, 0, a]) @ P for a, P in zip(yaw_drift_rad, poses, strict=True)]
    )
    recent = associate_planes(obs, drifted, AssociationSettings(match_to="recent"), FLOOR)
    truth_arr = np.asarray(truth)
    for lm in np.unique(recent.landmark_ids[recent.landmark_ids >= 0]):
        assert len(np.unique(truth_arr[recent.landmark_ids == lm])) == 1
    # the floor is immune to planar drift: one landmark for every floor observation
    assert len(np.unique(recent.landmark_ids[truth_arr == 0])) == 1
    assert recent.floor_landmark == recent.landmark_ids[truth_arr == 0][0]


def test_mismatched_poses_and_empty_input() -> None:
    rng = np.random.default_rng(4)
    obs, poses, _ = _scene(rng)
    with pytest.raises(FrontendError, match="one T_world_sensor per observation"):
        associate_planes(obs, poses[:-1], AssociationSettings(), FLOOR)
    empty = associate_planes([], np.zeros((0, 4, 4)), AssociationSettings(), FLOOR)
    assert empty.floor_landmark == -1 and empty.landmarks_world.shape == (0, 4)


def test_floor_in_sensor_frame_with_a_wrong_nominal() -> None:
    rng = np.random.default_rng(5)
    obs, _, truth = _scene(rng)
    kinect = [o for o in obs if o.sensor == "kinect"]
    nominal = X_CAMERA @ T_from_xyz_rpy([0.15, -0.1, 0.1], np.radians([6.0, -6.0, 5.0]))  # ~20 cm, 10 deg
    floor = find_floor_in_sensor(kinect, nominal, FLOOR)
    assert floor is not None and floor.n_frames == len({o.stamp_ns for o in kinect})
    true_floor = plane_in_sensor(PLANES[0], X_CAMERA)
    assert np.degrees(np.arccos(floor.coeffs_sensor[:3] @ true_floor[:3])) < 0.2
    assert abs(floor.coeffs_sensor[3] - 0.6) < 0.002
    walls = [o for o, t in zip(obs, truth, strict=True) if t != 0]
    assert find_floor_in_sensor(walls, X_CAMERA, FLOOR) is None


def test_two_sensors_whose_guesses_err_in_opposite_directions_still_share_their_walls() -> None:
    """The LiDAR's guess 3 deg off in yaw one way and the camera's 3 deg the other: each sensor's
    walls come out 6 deg from the other's. Within one sensor the tight gates hold; across sensors
    both extrinsics' errors are allowed for, so the walls are shared, and nothing else merges."""
    rng = np.random.default_rng(5)
    obs, poses, truth = _scene(rng)
    turn = {"lidar": np.radians(3.0), "kinect": np.radians(-3.0)}
    # a yaw error of the extrinsic: the sensor frame turned about the base's vertical axis
    path_T_wb = [
        P @ np.linalg.inv(X_LIDAR if o.sensor == "lidar" else X_CAMERA)
        for o, P in zip(obs, poses, strict=True)
    ]
    guessed = np.stack(
        [
            T_wb
            @ T_from_xyz_rpy(np.zeros(3), [0, 0, turn[o.sensor]])
            @ (X_LIDAR if o.sensor == "lidar" else X_CAMERA)
            for o, T_wb in zip(obs, path_T_wb, strict=True)
        ]
    )
    tight = associate_planes(obs, guessed, AssociationSettings(extrinsic_sigma_rot_rad=0.0), FLOOR)
    shared = associate_planes(obs, guessed, AssociationSettings(), FLOOR)
    sensors = np.array([o.sensor for o in obs])

    def shared_walls(assoc):
        ids = assoc.landmark_ids
        walls = [lm for lm in np.unique(ids[ids >= 0]) if lm != assoc.floor_landmark]
        return [lm for lm in walls if len(set(sensors[ids == lm])) == 2]

    assert not shared_walls(tight)  # 6 deg apart: no wall shared by the two sensors
    assert len(shared_walls(shared)) >= 3
    truth_arr = np.asarray(truth)
    for lm in np.unique(shared.landmark_ids[shared.landmark_ids >= 0]):
        assert len(np.unique(truth_arr[shared.landmark_ids == lm])) == 1, "a landmark mixes planes"
