"""Discovery of 2D lasers, odometry from TF, mountings on /tf, sensors stamped in the base frame."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import io_bagfactory as F  # noqa: N812 (the factory, F.Msg, F.write_ros1 ...)
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calibtool.config import config_from_dict
from calibtool.errors import ConfigError, LogError
from calibtool.geometry import T_from_xyz_quat
from calibtool.io import load_odometry, load_tf_odometry, open_log
from calibtool.model import SensorType
from calibtool.pipeline.discover import UNKNOWN_MOUNT_SIGMA_M, UNKNOWN_MOUNT_SIGMA_RAD, discover
from calibtool.pipeline.measure import load_wheel_odometry

ROOT = Path(__file__).resolve().parents[2]
REAL = ROOT / ".." / "shared" / "data" / "bags" / "zaki0929__bagfiles__2019-jan17-expt08.bag"
T0 = 1_700_000_000_000_000_000
STEP = 100_000_000
N = 30


XYZ = np.dtype({"names": ["x", "y", "z"], "formats": ["<f4"] * 3, "offsets": [0, 4, 8], "itemsize": 12})
LASER_XYZ, LASER_Q = (0.10, 0.0, 0.05), tuple(Rotation.from_euler("z", 0.3).as_quat())
NEATO_XYZ, NEATO_Q = (0.02, 0.01, 0.03), tuple(Rotation.from_euler("z", np.pi).as_quat())
LIDAR_XYZ, LIDAR_Q = (0.2, -0.1, 0.4), tuple(Rotation.from_euler("xyz", [0.01, -0.02, 0.5]).as_quat())
FOOT_Z = 0.12


def _odom_pose(k: int) -> tuple[tuple[float, float, float], tuple[float, ...]]:
    """The base footprint on an arc: 0.05 m and 0.04 rad per step."""
    yaw = 0.04 * k
    return (np.sin(yaw) / 0.8, (1 - np.cos(yaw)) / 0.8, 0.0), tuple(Rotation.from_euler("z", yaw).as_quat())


def _tf_log(
    tmp_path: Path,
    ros: int,
    *,
    odom_topic: bool = False,
    lidar_moves: bool = False,
    cloud: bool = True,
    extra_scans: Sequence[Any] = (),
) -> Path:
    """A log with odometry only on /tf (odom -> base_footprint; base_footprint -> base_link on
    /tf_static), a laser two links below base_link (base_laser -> neato_laser), a laser stamped in
    base_link, and a lidar whose mounting is published on /tf with every message."""
    ts = F.store(ros)
    tf_type = F.LEGACY_TF if ros == 1 else F.TF2
    static = [
        (T0, "base_footprint", "base_link", (0.0, 0.0, FOOT_Z), (0, 0, 0, 1)),
        (T0, "base_link", "base_laser", LASER_XYZ, LASER_Q),
        (T0, "base_laser", "neato_laser", NEATO_XYZ, NEATO_Q),
    ]
    msgs = [F.Msg("/tf_static", F.TF2, T0, F.tf_message(ts, static, F.TF2))]
    ranges = np.full(90, 2.0)
    for k in range(N):
        t = T0 + k * STEP
        xyz, q = _odom_pose(k)
        lidar = LIDAR_XYZ if not lidar_moves else (LIDAR_XYZ[0] + 0.01 * k, *LIDAR_XYZ[1:])
        edges = [(t, "odom", "base_footprint", xyz, q), (t, "base_link", "lidar", lidar, LIDAR_Q)]
        msgs.append(F.Msg("/tf", tf_type, t, F.tf_message(ts, edges, tf_type)))
        msgs.append(F.Msg("/scan", F.SCAN, t, F.laser_scan(ts, t, "neato_laser", ranges)))
        msgs.append(F.Msg("/base_scan", F.SCAN, t, F.laser_scan(ts, t, "base_link", ranges)))
        if cloud:
            pts = np.zeros(50, XYZ)
            pts["x"] = np.linspace(1, 5, 50)
            msgs.append(F.Msg("/points", F.PC2, t, F.pointcloud2(ts, t, "lidar", pts)))
        if odom_topic:
            msgs.append(F.Msg("/odom", F.ODOM, t, F.odometry(ts, t, xyz, q)))
    msgs += list(extra_scans)
    msgs.sort(key=lambda m: m.stamp_ns)
    if ros == 1:
        return F.write_ros1(tmp_path / "tf.bag", msgs, ts)
    return F.write_rosbag2(tmp_path / "tf", msgs, ts, "mcap")


@pytest.mark.parametrize("ros", [1, 2])
def test_tf_odometry_through_base_footprint_matches_the_published_chain(tmp_path: Path, ros: int) -> None:
    with open_log(_tf_log(tmp_path, ros)) as log:
        track = load_tf_odometry(log, "odom", "base_link")
    assert track.topic == "/tf" and (track.frame_id, track.child_frame_id) == ("odom", "base_link")
    np.testing.assert_array_equal(track.stamps_ns, T0 + np.arange(N) * STEP)
    for k in (0, 7, N - 1):
        xyz, q = _odom_pose(k)
        T = T_from_xyz_quat(xyz, q) @ T_from_xyz_quat((0, 0, FOOT_Z), (0, 0, 0, 1))
        np.testing.assert_allclose(track.positions_xyz[k], T[:3, 3], atol=1e-9)
        R = Rotation.from_quat(track.quats_xyzw[k]).as_matrix()
        np.testing.assert_allclose(R, T[:3, :3], atol=1e-9)
    # twist from successive poses: 0.04 rad per 0.1 s about z, along a chord of the 1.25 m arc
    np.testing.assert_allclose(track.angular_xyz, np.tile([0, 0, 0.4], (N, 1)), atol=1e-9)
    chord_mps = 2 * np.sin(0.02) / 0.8 / 0.1
    np.testing.assert_allclose(track.linear_xyz[:, 0], chord_mps * np.cos(0.02), atol=1e-9)
    np.testing.assert_allclose(track.linear_xyz[:, 1], chord_mps * np.sin(0.02), atol=1e-9)


@pytest.mark.parametrize("ros", [1, 2])
def test_discover_takes_tf_odometry_when_no_topic_and_solve_reads_it(tmp_path: Path, ros: int) -> None:
    cfg = config_from_dict({})
    with open_log(_tf_log(tmp_path, ros)) as log:
        setup = discover(log, cfg)
        odom = load_wheel_odometry(log, setup, cfg)
    assert setup.odom_tf_frames == ("odom", "base_link") and setup.odom_topic == "/tf"
    assert any("odometry from TF odom -> base_link" in n and "no nav_msgs/Odometry" in n for n in setup.notes)
    assert setup.floor is not None and setup.floor.z_base_m == pytest.approx(-FOOT_Z)
    assert len(odom.stamps_ns) == N
    xyz, _ = _odom_pose(N - 1)
    np.testing.assert_allclose(odom.T_odom_base[-1][:2, 3], xyz[:2], atol=1e-9)
    # the lidar's mounting on /tf is constant: it is the guess, and said so
    (lidar,) = setup.sensors
    assert lidar.guess_source == "tf"
    np.testing.assert_allclose(lidar.T_base_sensor_init, T_from_xyz_quat(LIDAR_XYZ, LIDAR_Q), atol=1e-9)
    assert any("mounting read from /tf (base_link -> lidar)" in n for n in setup.notes)
    # solve's discovery leaves the LaserScan topics out, with a note naming them
    assert any("/base_scan, /scan (laser2d) left out" in n for n in setup.notes)


def test_odometry_source_config_forces_or_forbids_tf(tmp_path: Path) -> None:
    path = _tf_log(tmp_path, 2, odom_topic=True)
    with open_log(path) as log:
        auto = discover(log, config_from_dict({}))
        forced = discover(log, config_from_dict({"robot": {"odometry": {"source": "tf"}}}))
    assert auto.odom_topic == "/odom" and auto.odom_tf_frames is None
    assert forced.odom_tf_frames == ("odom", "base_link")
    assert any("robot.odometry.source: tf" in n for n in forced.notes)
    with (
        open_log(_tf_log(tmp_path / "b", 2)) as log,
        pytest.raises(LogError, match="no nav_msgs/Odometry topic"),
    ):
        discover(log, config_from_dict({"robot": {"odometry": {"source": "topic"}}}))
    with pytest.raises(ConfigError, match=r"unknown key 'robot\.odometry\.sourc'"):
        config_from_dict({"robot": {"odometry": {"sourc": "tf"}}})


def test_missing_tf_odometry_is_refused_in_one_line(tmp_path: Path) -> None:
    path = _tf_log(tmp_path, 2)
    cfg = config_from_dict({"robot": {"odom_frame": "world"}})
    with open_log(path) as log, pytest.raises(LogError, match=r"no TF odometry world -> base_link") as err:
        discover(log, cfg)
    assert "\n" not in str(err.value) and "record /odom" in str(err.value)


def test_mounting_that_moves_on_tf_is_refused(tmp_path: Path) -> None:
    with (
        open_log(_tf_log(tmp_path, 2, lidar_moves=True)) as log,
        pytest.raises(LogError, match=r"base_link -> lidar on /tf .*moves during the log by up to 290\.0 mm"),
    ):
        discover(log, config_from_dict({}))


@pytest.mark.parametrize("ros", [1, 2])
def test_laser2d_sensors_on_request_chain_and_base_frame(tmp_path: Path, ros: int) -> None:
    with open_log(_tf_log(tmp_path, ros, cloud=False)) as log:
        setup = discover(log, config_from_dict({}), include_laser2d=True)
    by_topic = {s.topic: s for s in setup.sensors}
    assert set(by_topic) == {"/scan", "/base_scan"}
    assert {s.type for s in setup.sensors} == {SensorType.LASER2D}
    # two links below the base: the composed guess, the first link below base is the joint to edit
    neato = by_topic["/scan"]
    T_base_laser = T_from_xyz_quat(LASER_XYZ, LASER_Q)
    T_laser_neato = T_from_xyz_quat(NEATO_XYZ, NEATO_Q)
    np.testing.assert_allclose(neato.T_base_sensor_init, T_base_laser @ T_laser_neato, atol=1e-12)
    assert neato.guess_source == "tf_static" and neato.mount_joint == ("base_link", "base_laser")
    np.testing.assert_allclose(neato.T_mountchild_sensor, T_laser_neato, atol=1e-12)
    np.testing.assert_array_equal(neato.T_mountparent_base, np.eye(4))  # the joint hangs off the base
    assert (neato.output_frame_id, neato.driver_frame_is_base) == ("neato_laser", False)
    assert any("through the joint base_link -> base_laser" in n for n in neato.notes)
    # stamped in base_link: identity, wide prior, a frame of its own, never base_link -> base_link
    base = by_topic["/base_scan"]
    assert base.name == "laser"  # /base_scan in base_link: neither topic nor frame names a device
    np.testing.assert_array_equal(base.T_base_sensor_init, np.eye(4))
    assert base.guess_source == "identity" and base.driver_frame_is_base
    assert (base.prior_sigma_translation_m, base.prior_sigma_rotation_rad) == (
        UNKNOWN_MOUNT_SIGMA_M,
        UNKNOWN_MOUNT_SIGMA_RAD,
    )
    assert base.output_frame_id == f"{base.name}_link" and base.mount_joint == (
        "base_link",
        base.output_frame_id,
    )
    assert base.mount_joint[0] != base.mount_joint[1]
    assert any(f"outputs name its frame {base.output_frame_id}" in n for n in setup.notes)


def test_laser_only_log_is_refused_by_solve_discovery_naming_the_scans(tmp_path: Path) -> None:
    with open_log(_tf_log(tmp_path, 2, cloud=False)) as log, pytest.raises(LogError) as err:
        discover(log, config_from_dict({}))
    msg = str(err.value)
    assert "no sensor_msgs/PointCloud2 topic" in msg
    assert (
        "found LaserScan topics /base_scan (laser2d, frame base_link), /scan (laser2d, frame neato_laser)"
        in msg
    )
    assert "2D lasers were not asked for" in msg and "\n" not in msg


def test_configured_laser2d_sensor_is_refused_unless_asked(tmp_path: Path) -> None:
    cfg = config_from_dict({"sensors": [{"name": "neato", "topic": "/scan", "type": "laser2d"}]})
    path = _tf_log(tmp_path, 2)
    with open_log(path) as log:
        with pytest.raises(
            ConfigError, match=r"sensor neato \(/scan\) is a laser2d sensor, but 2D lasers were not asked"
        ):
            discover(log, cfg)
        (neato,) = discover(log, cfg, include_laser2d=True).sensors
    assert neato.type is SensorType.LASER2D and neato.mount_joint == ("base_link", "base_laser")
    # a configured prior is kept, also for a sensor stamped in the base frame
    cfg = config_from_dict(
        {
            "sensors": [
                {
                    "name": "b",
                    "topic": "/base_scan",
                    "type": "laser2d",
                    "prior_sigma": {"translation_m": 0.05},
                }
            ]
        }
    )
    with open_log(path) as log:
        (b,) = discover(log, cfg, include_laser2d=True).sensors
    assert b.prior_sigma_translation_m == 0.05 and b.guess_source == "identity"


def _need_real() -> None:
    if not REAL.is_file():
        pytest.skip(f"shared real log not found at {REAL}")


def test_real_log_discovery_finds_what_the_manifest_says() -> None:
    """zaki0929 expt08: /odom (odom -> base_link), /scan in base_link, /tf legacy tf/tfMessage."""
    _need_real()
    with open_log(REAL) as log:
        with pytest.raises(LogError, match=r"found LaserScan topic /scan \(laser2d, frame base_link\)"):
            discover(log, config_from_dict({}))
        setup = discover(log, config_from_dict({}), include_laser2d=True)
        tf_cfg = config_from_dict({"robot": {"odometry": {"source": "tf"}}})
        tf_setup = discover(log, tf_cfg, include_laser2d=True)
        from_tf = load_wheel_odometry(log, tf_setup, tf_cfg)
        odom = load_odometry(log, "/odom")
    assert setup.odom_topic == "/odom" and setup.base_frame == "base_link"
    (laser,) = setup.sensors
    assert (laser.name, laser.topic, laser.frame_id, laser.type) == (
        "laser",
        "/scan",
        "base_link",
        SensorType.LASER2D,
    )
    assert laser.guess_source == "identity" and laser.output_frame_id == "laser_link"
    assert tf_setup.odom_tf_frames == ("odom", "base_link") and tf_setup.odom_topic == "/tf"
    assert len(from_tf.stamps_ns) == 861  # the /tf messages
    path_m = np.linalg.norm(np.diff(from_tf.T_odom_base[:, :3, 3], axis=0), axis=1).sum()
    odom_path_m = np.linalg.norm(np.diff(odom.positions_xyz, axis=0), axis=1).sum()
    assert path_m == pytest.approx(14.2, abs=0.1) and path_m == pytest.approx(odom_path_m, abs=0.1)
