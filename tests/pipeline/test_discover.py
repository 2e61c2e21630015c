"""Zero-config discovery: sensor names from topics and frames, the sensors of a log."""

from __future__ import annotations

import re
from pathlib import Path

import io_bagfactory as F  # noqa: N812 (the factory, F.Msg, F.write_ros1 ...)
import numpy as np
import pytest
import yaml

from calibtool.config import SensorConfig, config_from_dict
from calibtool.errors import LogError
from calibtool.io import open_log
from calibtool.pipeline.discover import sensor_configs, sensor_names

ROOT = Path(__file__).resolve().parents[2]
T0 = 1_700_000_000_000_000_000
STEP = 100_000_000

# Topic sets of real drivers and robots: topic -> (frame id of its clouds, the name a user would pick).
SETUPS: dict[str, dict[str, tuple[str | None, str]]] = {
    "issue: namespaced group of sensors": {
        "/sensors/depth_front/depth/points": ("depth_front_depth_optical_frame", "depth_front"),
        "/sensors/lidar_top/points": ("lidar_top", "lidar_top"),
    },
    "velodyne driver": {"/velodyne_points": ("velodyne", "velodyne")},
    "velodyne in a namespace": {"/velodyne/velodyne_points": ("velodyne", "velodyne")},
    "ouster driver (os1 era)": {"/os_cloud_node/points": ("os_sensor", "ouster")},
    "ouster-ros": {"/ouster/points": ("os_sensor", "ouster")},
    "ouster frames in an older driver": {"/os1_cloud_node/points": ("os1_lidar", "os1")},
    "realsense": {"/camera/depth/color/points": ("camera_depth_optical_frame", "camera")},
    "realsense, ROS 2 default namespace": {
        "/camera/camera/depth/color/points": ("camera_depth_optical_frame", "camera")
    },
    "two realsenses": {
        "/front_camera/depth/color/points": ("front_camera_depth_optical_frame", "front_camera"),
        "/rear_camera/depth/color/points": ("rear_camera_depth_optical_frame", "rear_camera"),
    },
    "openni kinect, registered": {"/camera/depth_registered/points": ("camera_rgb_optical_frame", "camera")},
    "zed": {"/zed2/zed_node/point_cloud/cloud_registered": ("zed2_left_camera_frame", "zed2")},
    "livox": {"/livox/lidar": ("livox_frame", "livox")},
    "robosense": {"/rslidar_points": ("rslidar", "rslidar")},
    "autoware: generic topic, named from the frame": {"/points_raw": ("velodyne", "velodyne")},
    "azure kinect: generic topic, frame with suffixes": {"/points2": ("depth_camera_link", "depth_camera")},
    "frame with a tf prefix": {"/cloud": ("/robot1/kinect_depth_optical_frame", "kinect")},
    "jeeves (the sample logs)": {
        "/re05/points": ("re05_link", "re05"),
        "/kinect/depth/points": ("kinect_depth_optical_frame", "kinect"),
        "/xtion/depth/points": ("xtion_depth_optical_frame", "xtion"),
    },
    "clash: same driver in two namespaces": {
        "/front/velodyne_points": ("front_velodyne", "front_velodyne"),
        "/rear/velodyne_points": ("rear_velodyne", "rear_velodyne"),
    },
    "clash: one of the namesakes has no parent": {
        "/velodyne_points": ("velodyne", "velodyne"),
        "/left/velodyne_points": ("velodyne_left", "left_velodyne"),
    },
    "clash: two robots, same camera": {
        "/robot1/kinect/depth/points": ("robot1/kinect_depth_optical_frame", "robot1_kinect"),
        "/robot2/kinect/depth/points": ("robot2/kinect_depth_optical_frame", "robot2_kinect"),
    },
    "clash without parents: numbered in topic order": {
        "/velodyne/points": ("velodyne", "velodyne_1"),
        "/velodyne_points": ("velodyne", "velodyne_2"),
    },
    "clash: a parent makes a name another topic holds": {
        "/a/x/points": (None, "a_x_1"),
        "/a_x/points": (None, "a_x_2"),
        "/b/x/points": (None, "b_x"),
    },
    "clash: a numbered name already taken": {
        "/lidar/points": (None, "lidar_1"),
        "/lidar_points": (None, "lidar_2"),
        "/lidar_1/points": (None, "lidar_1_1"),
        "/lidar_1_points": (None, "lidar_1_2"),
    },
    "nothing meaningful anywhere": {"/points": (None, "sensor_2"), "/cloud": ("frame", "sensor_1")},
    "odd characters and case": {"/Front-LiDAR/points": ("x", "front_lidar")},
    "leading digit": {"/3d_lidar/points": ("laser", "sensor_3d_lidar")},
}


@pytest.mark.parametrize("setup", list(SETUPS), ids=list(SETUPS))
def test_names_a_user_would_pick(setup: str) -> None:
    topics = SETUPS[setup]
    names = sensor_names({t: frame for t, (frame, _) in topics.items()})
    assert names == {t: want for t, (_, want) in topics.items()}


def test_names_are_identifiers_and_unique_for_every_setup() -> None:
    every = {t: frame for topics in SETUPS.values() for t, (frame, _) in topics.items()}
    names = sensor_names(every)
    assert len(set(names.values())) == len(every)
    for name in names.values():
        assert re.fullmatch(r"[a-z][a-z0-9_]*", name), name
        SensorConfig(name=name, topic="/t", type="lidar")  # the config accepts what discovery makes


@pytest.mark.parametrize("seed", range(5))
def test_names_do_not_depend_on_topic_order(seed: int) -> None:
    every = {t: frame for topics in SETUPS.values() for t, (frame, _) in topics.items()}
    want = sensor_names(every)
    order = np.random.default_rng(seed).permutation(sorted(every))
    assert sensor_names({str(t): every[str(t)] for t in order}) == want


def test_the_frame_decides_only_when_the_topic_says_nothing() -> None:
    assert sensor_names({"/kinect/points": "xtion_link"}) == {"/kinect/points": "kinect"}
    assert sensor_names({"/points": "xtion_link"}) == {"/points": "xtion"}


def test_a_device_kind_counts_only_without_a_device_name() -> None:
    assert sensor_names({"/lidar/points": None}) == {"/lidar/points": "lidar"}
    assert sensor_names({"/livox/lidar": None}) == {"/livox/lidar": "livox"}
    assert sensor_names({"/camera/front/depth/points": None}) == {"/camera/front/depth/points": "front"}


@pytest.mark.parametrize("log", sorted(ROOT.glob("sample_logs/*.truth.yaml")), ids=lambda p: p.name)
def test_sample_logs_keep_the_names_of_their_truth(log: Path) -> None:
    truth = yaml.safe_load(log.read_text())
    with open_log([log.with_name(log.name.removesuffix(".truth.yaml"))]) as opened:
        found = {s.name: opened.frame_id(s.topic) for s in sensor_configs(opened, config_from_dict({}))}
    assert found == {name: s["frame_id"] for name, s in truth["sensors"].items()}


# -- sensor_configs on a written log ---------------------------------------------------------


XYZ = np.dtype({"names": ["x", "y", "z"], "formats": ["<f4"] * 3, "offsets": [0, 4, 8], "itemsize": 12})


def _clouds(ts: object, topic: str, frame: str, n: int, points_xyz: np.ndarray) -> list[object]:
    pts = np.zeros(len(points_xyz), XYZ)
    pts["x"], pts["y"], pts["z"] = points_xyz.T
    return [
        F.Msg(topic, F.PC2, T0 + k * STEP, F.pointcloud2(ts, T0 + k * STEP, frame, pts)) for k in range(n)
    ]


def test_sensor_configs_name_and_type_every_cloud_topic(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    az = rng.uniform(-np.pi, np.pi, 500)
    ring = np.stack([5 * np.cos(az), 5 * np.sin(az), rng.normal(0, 0.3, 500)], 1)
    cone = np.stack([rng.uniform(-1, 1, 500), rng.uniform(-0.8, 0.8, 500), np.full(500, 2.0)], 1)
    ts = F.store(2)
    msgs = (
        _clouds(ts, "/points_raw", "velodyne", 3, ring)
        + _clouds(ts, "/sensors/depth_front/depth/points", "depth_front_depth_optical_frame", 3, cone)
        # a single cloud is not a sensor to calibrate, and does not make the others namesakes
        + _clouds(ts, "/front/points_raw", "velodyne", 1, ring)
    )
    msgs.sort(key=lambda m: m.stamp_ns)
    path = F.write_rosbag2(tmp_path / "log", msgs, ts, "mcap")
    with open_log([path]) as log:
        found = sensor_configs(log, config_from_dict({}))
    assert [(s.name, s.topic, s.type) for s in found] == [
        ("velodyne", "/points_raw", "lidar"),
        ("depth_front", "/sensors/depth_front/depth/points", "rgbd"),
    ]


def test_sensor_configs_refuse_a_log_of_single_clouds(tmp_path: Path) -> None:
    ts = F.store(2)
    path = F.write_rosbag2(tmp_path / "log", _clouds(ts, "/p", "f", 1, np.ones((5, 3))), ts, "mcap")
    with open_log([path]) as log, pytest.raises(LogError, match="fewer than 2 clouds each"):
        sensor_configs(log, config_from_dict({}))
