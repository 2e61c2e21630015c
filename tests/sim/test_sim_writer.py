"""calibtool.io.writer.LogWriter: round trips through rosbags for every format, refusals, atomicity."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from calibtool.errors import OutputError
from calibtool.io.writer import LogWriter
from calibtool.model import TransformStamped

FORMATS = [("mcap", "log"), ("db3", "log"), ("bag", "log.bag")]
T0 = 1_700_000_000_000_000_000


def _write_all(path: Path, fmt: str, **kw: Any) -> dict[str, Any]:
    rng = np.random.default_rng(0)
    lidar = rng.normal(size=(50, 3)).astype(np.float32)
    t_off = np.arange(50, dtype=np.uint32) * 1000
    inten = rng.uniform(0, 255, 50).astype(np.float32)
    depth = rng.normal(size=(12, 3)).astype(np.float32)
    depth[[1, 5, 7]] = np.nan
    with LogWriter(path, fmt, **kw) as w:  # type: ignore[arg-type]
        w.write_tf(
            [
                TransformStamped(
                    T0, "base_link", "lidar", np.array([1.0, 2, 3]), np.array([0, 0, 0.6, 0.8]), True
                ),
                TransformStamped(
                    T0,
                    "base_link",
                    "cam_optical",
                    np.array([0.3, 0, 0.8]),
                    np.array([0.5, -0.5, 0.5, -0.5]),
                    True,
                ),
            ],
            static=True,
        )
        w.write_pointcloud(
            "/lidar",
            T0 + 10,
            "lidar",
            lidar,
            point_time_offsets_ns=t_off,
            intensity=inten,
            log_time_ns=T0 + 100,
        )
        w.write_pointcloud("/depth", T0 + 200, "cam_optical", depth, organized_hw=(3, 4))
        w.write_odometry(
            "/odom",
            T0 + 300,
            "odom",
            "base_link",
            [1.0, 2.0, 0.0],
            [0, 0, 0.6, 0.8],
            [0.5, 0, 0],
            [0, 0, 0.1],
            pose_cov=np.diag([1, 2, 3, 4, 5, 6.0]),
        )
        w.write_joint_state(
            "/joint_states", T0 + 300, ["left_wheel_joint", "right_wheel_joint"], [1.5, -2.5], [0.1, 0.2]
        )
        w.write_tf(
            [
                TransformStamped(
                    T0 + 300, "odom", "base_link", np.array([1.0, 2, 0]), np.array([0, 0, 0.6, 0.8]), False
                )
            ],
            static=False,
        )
        w.write_imu("/imu", T0 + 400, "imu_link", [0, 0, 0, 1], [0, 0, 0.2], [0, 0, 9.81])
        counts = dict(w.message_counts)
    return {"lidar": lidar, "t_off": t_off, "inten": inten, "depth": depth, "counts": counts}


def _decode(msg: Any) -> Any:
    kinds = {7: "<f4", 6: "<u4"}
    dt = np.dtype(
        {
            "names": [f.name for f in msg.fields],
            "formats": [kinds[f.datatype] for f in msg.fields],
            "offsets": [f.offset for f in msg.fields],
            "itemsize": msg.point_step,
        }
    )
    return np.frombuffer(np.asarray(msg.data, np.uint8).tobytes(), dt)


@pytest.mark.parametrize(("fmt", "name"), FORMATS)
def test_round_trip_through_rosbags(tmp_path: Path, fmt: str, name: str) -> None:
    from rosbags.highlevel import AnyReader

    path = tmp_path / name
    data = _write_all(path, fmt)
    assert data["counts"] == {
        "/tf_static": 1,
        "/lidar": 1,
        "/depth": 1,
        "/odom": 1,
        "/joint_states": 1,
        "/tf": 1,
        "/imu": 1,
    }
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "temporary output left behind"
    got: dict[str, tuple[int, Any]] = {}
    with AnyReader([path]) as r:
        types = {c.topic: c.msgtype for c in r.connections}
        for c, t, raw in r.messages():
            got[c.topic] = (t, r.deserialize(raw, c.msgtype))
    assert types["/tf_static"] == "tf2_msgs/msg/TFMessage"
    assert types["/odom"] == "nav_msgs/msg/Odometry"
    assert types["/joint_states"] == "sensor_msgs/msg/JointState"
    assert types["/lidar"] == "sensor_msgs/msg/PointCloud2"

    t, m = got["/lidar"]
    assert t == T0 + 100
    assert m.header.frame_id == "lidar"
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (1_700_000_000, 10)
    assert [f.name for f in m.fields] == ["x", "y", "z", "intensity", "t"]
    assert (m.height, m.width, m.is_dense, m.point_step) == (1, 50, True, 20)
    rec = _decode(m)
    assert np.array_equal(np.column_stack([rec["x"], rec["y"], rec["z"]]), data["lidar"])
    assert np.array_equal(rec["t"], data["t_off"])
    assert np.array_equal(rec["intensity"], data["inten"])

    _, m = got["/depth"]
    assert (m.height, m.width, m.is_dense, m.row_step) == (3, 4, False, 48)
    xyz = np.column_stack([_decode(m)[k] for k in "xyz"])
    assert np.array_equal(np.isnan(xyz), np.isnan(data["depth"]))
    assert np.array_equal(xyz[~np.isnan(xyz)], data["depth"][~np.isnan(data["depth"])])

    _, m = got["/odom"]
    assert (m.header.frame_id, m.child_frame_id) == ("odom", "base_link")
    assert (m.pose.pose.position.x, m.pose.pose.position.y) == (1.0, 2.0)
    assert (m.pose.pose.orientation.z, m.pose.pose.orientation.w) == (0.6, 0.8)
    assert (m.twist.twist.linear.x, m.twist.twist.angular.z) == (0.5, 0.1)
    assert np.array_equal(m.pose.covariance.reshape(6, 6), np.diag([1, 2, 3, 4, 5, 6.0]))

    _, m = got["/joint_states"]
    assert list(m.name) == ["left_wheel_joint", "right_wheel_joint"]
    assert np.array_equal(m.position, [1.5, -2.5])
    assert np.array_equal(m.velocity, [0.1, 0.2])

    _, m = got["/tf_static"]
    assert [(x.header.frame_id, x.child_frame_id) for x in m.transforms] == [
        ("base_link", "lidar"),
        ("base_link", "cam_optical"),
    ]
    assert m.transforms[0].transform.translation.z == 3.0
    _, m = got["/tf"]
    assert m.transforms[0].header.stamp.nanosec == 300
    _, m = got["/imu"]
    assert m.linear_acceleration.z == 9.81


def test_tf_static_is_latched(tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import QosDurability

    _write_all(tmp_path / "a", "mcap")
    _write_all(tmp_path / "b.bag", "bag")
    with AnyReader([tmp_path / "a"]) as r:
        conn = next(c for c in r.connections if c.topic == "/tf_static")
        assert conn.ext.offered_qos_profiles[0].durability == QosDurability.TRANSIENT_LOCAL
        conn = next(c for c in r.connections if c.topic == "/tf")
        assert conn.ext.offered_qos_profiles[0].durability == QosDurability.VOLATILE
    with AnyReader([tmp_path / "b.bag"]) as r:
        conn = next(c for c in r.connections if c.topic == "/tf_static")
        assert conn.ext.latching == 1


def test_refuses_existing_output_unless_overwrite(tmp_path: Path) -> None:
    _write_all(tmp_path / "log", "mcap")
    with pytest.raises(OutputError, match=r"log exists already; pass overwrite \(--force\)"):
        LogWriter(tmp_path / "log", "mcap")
    before = (tmp_path / "log" / "log.mcap").read_bytes()
    _write_all(tmp_path / "log", "mcap", compression=None, overwrite=True)
    after = (tmp_path / "log" / "log.mcap").read_bytes()
    assert before != after  # replaced (uncompressed this time)
    assert len(after) > len(before)


def test_overwrite_never_deletes_a_non_log_directory(tmp_path: Path) -> None:
    d = tmp_path / "results"
    d.mkdir()
    (d / "important.txt").write_text("keep me")
    with pytest.raises(OutputError, match=r"not a rosbag2 log .*refusing"):
        LogWriter(d, "mcap", overwrite=True)
    assert (d / "important.txt").read_text() == "keep me"


def test_error_inside_leaves_nothing(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError, match="boom"), LogWriter(tmp_path / "log", "mcap") as w:
        w.write_odometry("/odom", T0, "odom", "base_link", [0, 0, 0], [0, 0, 0, 1], [0, 0, 0], [0, 0, 0])
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_messages_must_be_in_time_order(tmp_path: Path) -> None:
    with (
        pytest.raises(
            OutputError, match=r"messages must be written in time order: /b at .* after a message at"
        ),
        LogWriter(tmp_path / "x.bag", "bag") as w,
    ):
        w.write_joint_state("/a", T0 + 10, ["j"], [0.0])
        w.write_joint_state("/b", T0 + 5, ["j"], [0.0])
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("path", "fmt", "kw", "match"),
    [
        (
            "x.bag",
            "bag",
            {"compression": "zstd"},
            r"compression 'zstd' is not available for bag logs; use one of lz4, bz2, None",
        ),
        ("x", "mcap", {"compression": "lz4"}, r"compression 'lz4' is not available for mcap logs"),
        ("x", "bag", {}, r"a ROS 1 log must be a file ending in \.bag"),
        ("x.mcap", "mcap", {}, r"a rosbag2 log is a directory; pass .*x instead of .*x\.mcap"),
        ("x", "zip", {}, r"log format must be one of mcap, bag, db3"),
        (
            "x",
            "db3",
            {"compression_level": 9},
            r"compression_level applies to zstd-compressed mcap logs only",
        ),
        ("x", "mcap", {"compression_level": 30}, r"zstd compression_level must be in 1\.\.22"),
        ("missing/x", "mcap", {}, r"output directory .*missing does not exist"),
    ],
)
def test_bad_writer_arguments(tmp_path: Path, path: str, fmt: str, kw: dict[str, Any], match: str) -> None:
    with pytest.raises(OutputError, match=match):
        LogWriter(tmp_path / path, fmt, **kw)  # type: ignore[arg-type]


def test_bad_message_arguments(tmp_path: Path) -> None:
    with LogWriter(tmp_path / "x", "mcap") as w:
        with pytest.raises(OutputError, match=r"organized_hw \(2, 2\) does not match 3 points"):
            w.write_pointcloud("/p", T0, "f", np.zeros((3, 3)), organized_hw=(2, 2))
        with pytest.raises(OutputError, match=r"intensity has 2 values for 3 points"):
            w.write_pointcloud("/p", T0, "f", np.zeros((3, 3)), intensity=[1, 2])
        with pytest.raises(OutputError, match=r"joint_state needs one position per name"):
            w.write_joint_state("/j", T0, ["a", "b"], [1.0])
        w.write_joint_state("/j", T0, ["a"], [1.0])
        with pytest.raises(OutputError, match=r"topic /j already carries sensor_msgs/msg/JointState"):
            w.write_imu("/j", T0, "f", [0, 0, 0, 1], [0, 0, 0], [0, 0, 0])


def test_compression_level_changes_the_file(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    pts = np.round(rng.normal(size=(20000, 3)) * 1024) / 1024
    sizes = {}
    for level in (1, 19):
        path = tmp_path / f"l{level}"
        with LogWriter(path, "mcap", compression_level=level) as w:
            for k in range(5):
                w.write_pointcloud("/p", T0 + k, "f", pts + k)
        sizes[level] = (path / f"l{level}.mcap").stat().st_size
    assert sizes[19] < 0.95 * sizes[1]


def _scan_args(n: int) -> dict[str, Any]:
    inc = np.deg2rad(0.25)
    return {
        "angle_min_rad": -inc * (n - 1) / 2,
        "angle_max_rad": inc * (n - 1) / 2,
        "angle_increment_rad": inc,
        "time_increment_s": 1.0 / 40 / 1440,
        "scan_time_s": 1.0 / 40,
        "range_min_m": 0.1,
        "range_max_m": 30.0,
    }


@pytest.mark.parametrize(("fmt", "name"), FORMATS)
def test_laser_scan_round_trip_through_rosbags(tmp_path: Path, fmt: str, name: str) -> None:
    from rosbags.highlevel import AnyReader

    rng = np.random.default_rng(3)
    ranges = rng.uniform(0.1, 30.0, 1081).astype(np.float32)
    ranges[[0, 7]] = np.inf
    ranges[9] = -np.inf
    ranges[11] = np.nan
    inten = rng.uniform(0, 255, 1081).astype(np.float32)
    args = _scan_args(1081)
    with LogWriter(tmp_path / name, fmt) as w:  # type: ignore[arg-type]
        w.write_laser_scan(
            "/scan", T0 + 5, "laser", **args, ranges_m=ranges, intensities=inten, log_time_ns=T0 + 9
        )
        w.write_laser_scan("/scan", T0 + 25_000_005, "laser", **args, ranges_m=ranges)
    with AnyReader([tmp_path / name]) as r:
        (conn,) = r.connections
        assert conn.msgtype == "sensor_msgs/msg/LaserScan"
        got = [(t, r.deserialize(raw, conn.msgtype)) for _, t, raw in r.messages()]
    (t1, m1), (_, m2) = got
    assert t1 == T0 + 9 and m1.header.frame_id == "laser"
    assert (m1.header.stamp.sec, m1.header.stamp.nanosec) == (1_700_000_000, 5)
    for key, field in [
        ("angle_min_rad", "angle_min"),
        ("angle_max_rad", "angle_max"),
        ("angle_increment_rad", "angle_increment"),
        ("time_increment_s", "time_increment"),
        ("scan_time_s", "scan_time"),
        ("range_min_m", "range_min"),
        ("range_max_m", "range_max"),
    ]:
        assert getattr(m1, field) == np.float32(args[key])  # float32 fields
    assert np.array_equal(m1.ranges, ranges, equal_nan=True)
    assert np.array_equal(m1.intensities, inten)
    assert len(m2.intensities) == 0 and len(m2.ranges) == 1081


def test_bad_laser_scan_arguments(tmp_path: Path) -> None:
    with LogWriter(tmp_path / "x", "mcap") as w:
        with pytest.raises(OutputError, match=r"give 5 beams, ranges_m has 4; give one range per beam"):
            w.write_laser_scan("/scan", T0, "laser", **_scan_args(5), ranges_m=np.ones(4))
        with pytest.raises(OutputError, match=r"intensities has 3 values for 5 beams"):
            w.write_laser_scan(
                "/scan", T0, "laser", **_scan_args(5), ranges_m=np.ones(5), intensities=[1, 2, 3]
            )
        with pytest.raises(OutputError, match=r"angle_increment_rad must be finite and non-zero, got 0"):
            w.write_laser_scan(
                "/scan", T0, "laser", **{**_scan_args(5), "angle_increment_rad": 0.0}, ranges_m=np.ones(5)
            )
