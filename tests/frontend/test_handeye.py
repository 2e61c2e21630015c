"""Planar-aware extrinsic initialization, and the OpenCV baseline wrapper."""

from __future__ import annotations

import importlib.abc
import sys

import numpy as np
import pytest

from calibtool.errors import FrontendError
from calibtool.frontend.floor import SensorFloor
from calibtool.frontend.handeye import (
    ParamStatus,
    init_extrinsic,
    leveling_rotation,
    opencv_hand_eye,
    rpy_summary,
)
from calibtool.frontend.motion import MotionPairs, make_motion_pairs
from calibtool.frontend.settings import HandEyeSettings
from calibtool.geometry import T_from_xyz_rpy, inv_T, make_T, pose_error

from .synthetic import (
    R_BODY_OPTICAL,
    box_room,
    integrate_unicycle,
    perturb_poses,
    plane_in_sensor,
    rich_planar_path,
    sensor_trajectory,
    straight_path,
)

# a depth camera: optical frame, tilted down 14 degrees, rolled 2 degrees, looking 23 degrees left
X_TRUE = make_T(T_from_xyz_rpy([0, 0, 0], [0.03, 0.25, 0.4])[:3, :3] @ R_BODY_OPTICAL, [0.35, -0.12, 0.9])
SETTINGS = HandEyeSettings()
FRAME_NS = 100_000_000


def _pairs(path: np.ndarray, seed: int | None = None, outlier_fraction: float = 0.0) -> MotionPairs:
    """Base and sensor motion pairs over 1.5 s; with a seed, sensor poses get 1 cm / 0.17 degree
    noise and a fraction of the pairs a gross translation error (failed registrations)."""
    Ts = sensor_trajectory(path, X_TRUE)
    rng = np.random.default_rng(seed)
    if seed is not None:
        Ts = perturb_poses(Ts, rng, 0.01, 0.003)
    stamps = np.arange(len(path), dtype=np.int64) * FRAME_NS
    pairs = make_motion_pairs(stamps, path, Ts, SETTINGS.pair_baseline_s, SETTINGS.pair_stride_s)
    bad = rng.random(len(pairs)) < outlier_fraction
    pairs.T_sensor_pairs[bad, :3, 3] += rng.normal(0, 0.5, (int(bad.sum()), 3))
    return pairs


def _floor_of(X: np.ndarray, n_frames: int = 20) -> SensorFloor:
    return SensorFloor(plane_in_sensor(box_room()[0], X), n_frames, 0.001, 0.001)


def _param_errors(T_est: np.ndarray) -> dict[str, float]:
    """Per-parameter errors: translation in metres, rotation as the rpy of the error rotation."""
    est, true = rpy_summary(T_est), rpy_summary(X_TRUE)
    out = {k: est[k] - true[k] for k in ("x", "y", "z")}
    E = rpy_summary(make_T(T_est[:3, :3] @ X_TRUE[:3, :3].T, np.zeros(3)))
    return out | {k: E[k] for k in ("roll", "pitch", "yaw")}


def test_rich_planar_motion_noiseless_from_nothing() -> None:
    init = init_extrinsic(_pairs(rich_planar_path()), SETTINGS, floor=_floor_of(X_TRUE))
    dt, dr = pose_error(init.T_base_sensor, X_TRUE)
    assert dt < 1e-4 and np.degrees(dr) < 0.005
    assert all(s is ParamStatus.OBSERVABLE for s in init.status.values())
    assert init.source == {
        "x": "planar_coupling",
        "y": "planar_coupling",
        "z": "floor",
        "roll": "floor",
        "pitch": "floor",
        "yaw": "planar_coupling",
    }
    assert init.axis_floor_angle_rad < 1e-6  # rotation axis and floor agree


def test_without_floor_roll_pitch_come_from_rotation_axes_and_z_stays_free() -> None:
    init = init_extrinsic(_pairs(rich_planar_path()), SETTINGS)
    err = _param_errors(init.T_base_sensor)
    assert max(abs(err[k]) for k in ("x", "y")) < 1e-4
    assert max(abs(err[k]) for k in ("roll", "pitch", "yaw")) < np.radians(0.005)
    assert init.source["roll"] == "rotation_axis" and init.status["roll"] is ParamStatus.OBSERVABLE
    assert init.status["z"] is ParamStatus.UNOBSERVABLE and init.source["z"] == "nominal"
    assert init.T_base_sensor[2, 3] == 0.0  # no nominal given: z of the identity


def test_noise_and_outliers_within_reported_sigma() -> None:
    init = init_extrinsic(
        _pairs(rich_planar_path(), seed=4, outlier_fraction=0.2), SETTINGS, floor=_floor_of(X_TRUE)
    )
    err = _param_errors(init.T_base_sensor)
    assert np.hypot(err["x"], err["y"]) < 0.01 and abs(np.degrees(err["yaw"])) < 0.5
    for k in ("x", "y", "yaw"):
        assert abs(err[k]) <= 3.0 * init.sigma[k], k
    assert 0.6 * init.n_pairs < init.n_inliers < 0.9 * init.n_pairs  # most of the 20 % outliers rejected


def test_straight_driving_fixes_yaw_not_the_lever_arm() -> None:
    nominal = X_TRUE @ T_from_xyz_rpy([0.15, -0.1, 0.1], np.radians([5.0, -5.0, 8.0]))
    init = init_extrinsic(
        _pairs(straight_path()), SETTINGS, floor=_floor_of(X_TRUE), T_base_sensor_nominal=nominal
    )
    assert init.status["x"] is ParamStatus.UNOBSERVABLE and init.status["y"] is ParamStatus.UNOBSERVABLE
    assert init.source["x"] == "nominal" and np.allclose(init.T_base_sensor[:2, 3], nominal[:2, 3], atol=1e-3)
    assert init.status["yaw"] is ParamStatus.OBSERVABLE
    assert abs(_param_errors(init.T_base_sensor)["yaw"]) < np.radians(0.01)


def test_straight_driving_without_floor_determines_no_rotation() -> None:
    init = init_extrinsic(_pairs(straight_path(), seed=5), SETTINGS)
    assert {k: init.status[k] for k in ("x", "y", "roll", "pitch")} == dict.fromkeys(
        ("x", "y", "roll", "pitch"), ParamStatus.UNOBSERVABLE
    )
    assert init.status["yaw"] is not ParamStatus.OBSERVABLE


@pytest.mark.parametrize("seed", [None, 3], ids=["noiseless", "noisy"])
def test_spin_in_place_ties_yaw_to_the_lever_arm_azimuth(seed: int | None) -> None:
    path = integrate_unicycle(np.zeros(300), np.full(300, 0.6), 0.1)
    init = init_extrinsic(_pairs(path, seed=seed), SETTINGS, floor=_floor_of(X_TRUE))
    for k in ("x", "y", "yaw"):
        assert init.status[k] is ParamStatus.UNOBSERVABLE and init.source[k] == "nominal", k
    radius = np.hypot(*init.T_base_sensor[:2, 3])  # but the lever arm's length is determined
    assert radius == pytest.approx(np.hypot(*X_TRUE[:2, 3]), abs=1e-3 if seed is None else 0.01)


def test_a_single_arc_leaves_the_lever_arm_and_yaw_free() -> None:
    path = integrate_unicycle(np.full(300, 0.3), np.full(300, 0.4), 0.1)
    init = init_extrinsic(_pairs(path, seed=8), SETTINGS, floor=_floor_of(X_TRUE))
    assert all(init.status[k] is ParamStatus.UNOBSERVABLE for k in ("x", "y", "yaw"))
    assert init.status["roll"] is ParamStatus.OBSERVABLE and init.status["z"] is ParamStatus.OBSERVABLE


def test_leveling_rotation() -> None:
    rng = np.random.default_rng(6)
    for u in [*rng.normal(size=(5, 3)), np.array([0, 0, 1.0]), np.array([0, 0, -1.0])]:
        R0 = leveling_rotation(u)
        assert np.allclose(R0 @ (u / np.linalg.norm(u)), [0, 0, 1]) and np.allclose(R0 @ R0.T, np.eye(3))
        assert np.linalg.det(R0) == pytest.approx(1.0)


def test_opencv_wrapper_is_correct_on_general_motion() -> None:
    """On non-planar motion OpenCV solves hand-eye exactly: the wrapping of poses is right."""
    rng = np.random.default_rng(7)
    A = np.stack([T_from_xyz_rpy(rng.normal(size=3), rng.normal(0, 0.6, 3)) for _ in range(30)])
    B = inv_T(X_TRUE)[None] @ A @ X_TRUE[None]
    for method in ("tsai", "park", "daniilidis"):
        out = opencv_hand_eye(A, B, method)
        assert out.failure is None
        dt, dr = pose_error(out.T_base_sensor, X_TRUE)
        assert dt < 1e-4 and dr < 1e-5, method


def test_opencv_on_planar_motion_is_nan_safe() -> None:
    pairs = _pairs(straight_path())
    for method in ("tsai", "park", "horaud", "andreff", "daniilidis"):
        out = opencv_hand_eye(pairs.T_base_pairs, pairs.T_sensor_pairs, method)
        assert out.T_base_sensor.shape == (4, 4)
        assert (out.failure is None) == bool(np.all(np.isfinite(out.T_base_sensor)))
    with pytest.raises(ValueError, match="method must be one of"):
        opencv_hand_eye(pairs.T_base_pairs, pairs.T_sensor_pairs, "magic")


def test_opencv_missing_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "cv2", None)  # what `import cv2` meets when OpenCV is not installed
    with pytest.raises(FrontendError, match=r"pip install 'calibtool\[baseline\]'") as info:
        opencv_hand_eye(np.eye(4)[None], np.eye(4)[None])
    assert "\n" not in str(info.value)


class _Cv2MissingADependency(importlib.abc.MetaPathFinder):
    """``import cv2`` fails because a module cv2 itself imports is missing."""

    def find_spec(self, name: str, path: object = None, target: object = None) -> None:
        if name == "cv2":
            raise ModuleNotFoundError("No module named 'cv2_dependency'", name="cv2_dependency")


def test_opencv_broken_install_is_not_reported_as_missing(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delitem(sys.modules, "cv2", raising=False)
    monkeypatch.setattr(sys, "meta_path", [_Cv2MissingADependency(), *sys.meta_path])
    with pytest.raises(ModuleNotFoundError, match="cv2_dependency"):
        opencv_hand_eye(np.eye(4)[None], np.eye(4)[None])
