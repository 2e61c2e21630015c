"""Sensor models measured directly (no log): organization, ranges, dropout, optical frame."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from calibtool.geometry import transform_points
from calibtool.sim.engine import prepare
from calibtool.sim.loading import load_motion, load_robot, load_world
from calibtool.sim.sensors import DepthCameraSim, LidarSim


def _setup(world: Any, overrides: dict[str, Any], limits: dict[str, float], seed: int = 0) -> Any:
    motion = load_motion({"limits": limits, "primitives": [{"wait": {"duration_s": 1.0}}]})
    return prepare(load_world(world), load_robot("jeeves", overrides), motion, seed=seed)


def test_organized_lidar(small_room: dict[str, Any], limits: dict[str, float]) -> None:
    ov = {
        "sensors": {
            "re05": {"organized": True, "beams": 8, "azimuth_steps": 90, "dropout": 0.2},
            "kinect": None,
            "xtion": None,
        }
    }
    setup = _setup(small_room, ov, limits)
    sim = setup.sensors["re05"]
    assert isinstance(sim, LidarSim)
    f = sim.measure(0, setup.world, setup.world_poses)
    assert f.organized_hw == (8, 90) and f.points_xyz.shape == (720, 3)
    missing = np.isnan(f.points_xyz[:, 0])
    assert 0.1 < missing.mean() < 0.3  # dropout 0.2, everything else hits the closed room
    rows = f.points_xyz.reshape(8, 90, 3)
    # row i is beam i: elevation grows with the row
    elev = np.degrees(np.arctan2(rows[..., 2], np.hypot(rows[..., 0], rows[..., 1])))
    assert np.all(np.diff(np.nanmedian(elev, axis=1)) > 0)
    assert f.t_offsets_ns is not None and np.all(
        f.t_offsets_ns.reshape(8, 90)[0] == f.t_offsets_ns.reshape(8, 90)[-1]
    )


def test_lidar_range_limits_and_noise(small_room: dict[str, Any], limits: dict[str, float]) -> None:
    ov = {
        "sensors": {
            "re05": {"range_m": [0.3, 2.4], "dropout": 0.0, "range_noise_m": 0.0, "quantum_m": 0.0},
            "kinect": None,
            "xtion": None,
        }
    }
    setup = _setup(small_room, ov, limits)
    f = setup.sensors["re05"].measure(0, setup.world, setup.world_poses)
    r = np.linalg.norm(f.points_xyz, axis=1)
    assert r.max() <= 2.4 + 1e-5 and r.min() >= 0.3  # floor at 2.3 m along the -30 deg beam
    # noiseless: the lowest beam (-30 deg) hits the floor 2.3 m away, exactly on z = 0
    elev = np.degrees(np.arcsin(f.points_xyz[:, 2] / r))
    lowest = np.abs(elev + 30.0) < 0.01
    p_base = transform_points(setup.extrinsics["re05"].T_base_frame_true, f.points_xyz[lowest])
    assert lowest.sum() == 900  # every column
    on_floor = np.abs(p_base[:, 2]) < 1e-4
    assert on_floor.mean() > 0.95  # the rest graze the crate's foot (centre (2, 1.5))
    assert np.all(p_base[~on_floor, 0] > 1.5) and np.all(p_base[~on_floor, 1] > 1.0)


def test_depth_camera_sees_only_floor_in_the_hall(limits: dict[str, float]) -> None:
    ov = {"sensors": {"re05": None, "xtion": None, "kinect": {"dropout": 0.0}}}
    setup = _setup("hall", ov, limits)
    sim = setup.sensors["kinect"]
    assert isinstance(sim, DepthCameraSim)
    f = sim.measure(0, setup.world, setup.world_poses)
    ok = np.isfinite(f.points_xyz[:, 0])
    assert 0.3 < ok.mean() < 0.9  # the upper rows look past 4.5 m into the empty hall
    p = transform_points(setup.extrinsics["kinect"].T_base_frame_true, f.points_xyz[ok])
    assert np.abs(p[:, 2]).max() < 0.1  # floor only: the walls are 15 m away
    assert np.all(f.points_xyz[ok, 2] <= 4.5)


def test_depth_noise_grows_with_depth(small_room: dict[str, Any], limits: dict[str, float]) -> None:
    ov = {
        "sensors": {
            "re05": None,
            "xtion": None,
            "kinect": {"dropout": 0.0, "depth_noise_per_m": 0.01, "quantum_m": 0.0},
        }
    }
    noisy = _setup(small_room, ov, limits, seed=1)
    clean_ov = {
        "sensors": {
            "re05": None,
            "xtion": None,
            "kinect": {"dropout": 0.0, "depth_noise_per_m": 0.0, "quantum_m": 0.0},
        }
    }
    clean = _setup(small_room, clean_ov, limits, seed=1)
    a = noisy.sensors["kinect"].measure(0, noisy.world, noisy.world_poses).points_xyz[:, 2]
    b = clean.sensors["kinect"].measure(0, clean.world, clean.world_poses).points_xyz[:, 2]
    ok = np.isfinite(a) & np.isfinite(b)
    rel = (a[ok] - b[ok]) / (0.01 * b[ok] ** 2)  # should be standard normal
    assert np.std(rel) == pytest.approx(1.0, abs=0.1)
    assert abs(np.mean(rel)) < 0.1


def test_non_optical_depth_frame(small_room: dict[str, Any], limits: dict[str, float]) -> None:
    ov = {
        "sensors": {
            "re05": None,
            "xtion": None,
            "kinect": {
                "optical": False,
                "frame_id": "kinect_link",
                "dropout": 0.0,
                "mount": {"translation_m": [0.0, 0.0, 1.0], "rotation_rpy_rad": [0.0, 0.0, 0.0]},
                "depth_noise_per_m": 0.0,
            },
        }
    }
    setup = _setup(small_room, ov, limits)
    f = setup.sensors["kinect"].measure(0, setup.world, setup.world_poses)
    ok = np.isfinite(f.points_xyz[:, 0])
    # body frame, looking along +x at the wall x = 3: x is the depth
    assert np.median(f.points_xyz[ok, 0]) == pytest.approx(3.0, abs=0.01)
    assert np.allclose(setup.extrinsics["kinect"].T_base_frame_true[:3, :3], np.eye(3))
