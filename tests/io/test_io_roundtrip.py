"""Round trips: logs written by rosbags' writers in every container come back exactly."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from io_bagfactory import (
    CLOUD_LAYOUTS,
    IMU,
    JOINTS,
    LEGACY_TF,
    ODOM,
    PC2,
    STRING,
    TF2,
    Msg,
    imu,
    joint_state,
    odometry,
    pointcloud2,
    store,
    string,
    tf_message,
    write_ros1,
    write_rosbag2,
)

from calibtool.io import load_imu, load_joint_states, load_odometry, open_log
from calibtool.model import Imu, JointState, Odometry, PointCloud

T0 = 1_700_000_000_000_000_000
STEP = 100_000_000
RNG_SEED = 7

LAYOUTS = CLOUD_LAYOUTS


def make_points(name: str, n: int, stamp_ns: int, rng: np.random.Generator) -> np.ndarray:
    """Random points of a layout, with per-point times matching the layout's convention."""
    pts = np.zeros(n, dtype=LAYOUTS[name])
    for axis in "xyz":
        pts[axis] = rng.uniform(-20, 20, n)
    offsets_ns = np.sort(rng.integers(0, 100_000_000, n))
    if "intensity" in pts.dtype.names:
        pts["intensity"] = rng.integers(0, 255, n)
    if name.startswith("velodyne"):
        pts["time"] = offsets_ns / 1e9
    elif name.startswith("ouster"):
        pts["t"] = offsets_ns
    elif name.startswith("sec_nsec"):
        absolute = stamp_ns + offsets_ns
        pts["time_sec"], pts["time_nsec"] = absolute // 10**9, absolute % 10**9
    elif name.startswith("f64"):
        pts["timestamp"] = (stamp_ns + offsets_ns) / 1e9
    elif name.startswith("bigendian"):
        pts["offset_time"] = offsets_ns
    return pts


def expected_stamps(name: str, pts: np.ndarray, stamp_ns: int) -> np.ndarray | None:
    """The absolute per-point times the decoder must produce for ``make_points``' data."""
    if name.startswith("velodyne"):
        return stamp_ns + np.rint(pts["time"].astype(np.float64) * 1e9).astype(np.int64)
    if name.startswith(("ouster", "bigendian")):
        field = "t" if name.startswith("ouster") else "offset_time"
        return stamp_ns + pts[field].astype(np.int64)
    if name.startswith("sec_nsec"):
        return pts["time_sec"].astype(np.int64) * 10**9 + pts["time_nsec"].astype(np.int64)
    if name.startswith("f64"):
        s = pts["timestamp"]
        return np.floor(s).astype(np.int64) * 10**9 + np.rint((s - np.floor(s)) * 1e9).astype(np.int64)
    return None


def build(ros: int) -> tuple[list[Msg], dict[str, object]]:
    """Messages of every decoded type, and the ground truth to compare with."""
    ts = store(ros)
    rng = np.random.default_rng(RNG_SEED)
    msgs: list[Msg] = []
    truth: dict[str, object] = {}
    for k, name in enumerate(LAYOUTS):
        stamp = T0 + k * STEP
        pts = make_points(name, 50 + k, stamp, rng)
        msgs.append(Msg(f"/cloud/{name}", PC2, stamp + 1000, pointcloud2(ts, stamp, f"lidar_{k}", pts)))
        truth[f"/cloud/{name}"] = (pts, stamp)
    odoms = []
    for i in range(5):
        xyz, q = rng.normal(size=3), rng.normal(size=4)
        q /= np.linalg.norm(q)
        odoms.append((T0 + i * STEP, xyz, q, rng.normal(size=3), rng.normal(size=3)))
        msgs.append(
            Msg(
                "/odom",
                ODOM,
                T0 + i * STEP + 5,
                odometry(ts, T0 + i * STEP, xyz, q, odoms[-1][3], odoms[-1][4], seed=i),
            )
        )
    truth["/odom"] = odoms
    joints = [(T0 + i * STEP, rng.normal(size=2), rng.normal(size=2)) for i in range(4)]
    for s, p, v in joints:
        msgs.append(Msg("/joint_states", JOINTS, s, joint_state(ts, s, ["left_wheel", "right_wheel"], p, v)))
    truth["/joint_states"] = joints
    imus = [
        (T0 + i * STEP, np.array([0, 0, 0.0, 1]), rng.normal(size=3), rng.normal(size=3)) for i in range(3)
    ]
    for s, q, g, a in imus:
        msgs.append(Msg("/imu", IMU, s, imu(ts, s, q, g, a)))
    truth["/imu"] = imus
    static = (T0, "base_link", "lidar_0", [0.1, 0.2, 0.3], [0, 0, np.sin(0.25), np.cos(0.25)])
    msgs.append(Msg("/tf_static", TF2, T0, tf_message(ts, [static])))
    dynamic = [(T0 + i * STEP, "odom", "base_link", [i * 1.0, 0, 0], [0, 0, 0, 1]) for i in range(5)]
    for d in dynamic:
        msgs.append(Msg("/tf", TF2, d[0], tf_message(ts, [d])))
    truth["tf"] = (static, dynamic)
    msgs.append(Msg("/chatter", STRING, T0, string(ts, "not decoded")))
    return msgs, truth


CONTAINERS = [
    ("ros1", None),
    ("ros1", "bz2"),
    ("ros1", "lz4"),
    ("sqlite3", None),
    ("sqlite3", "file"),
    ("sqlite3", "message"),
    ("mcap", None),
    ("mcap", "storage"),
    ("mcap", "file"),
    ("mcap", "message"),
    ("bare-db3", None),
    ("bare-mcap", None),
]


def write(tmp_path: Path, container: str, compression: str | None) -> Path:
    ros = 1 if container == "ros1" else 2
    msgs, _ = build(ros)
    if container == "ros1":
        return write_ros1(tmp_path / "log.bag", msgs, store(1), compression)
    storage = container.removeprefix("bare-")
    bag = write_rosbag2(tmp_path / "log", msgs, store(2), storage, compression)
    if container.startswith("bare-"):
        return next(bag.glob(f"*.{storage.replace('sqlite3', 'db3')}"))
    return bag


@pytest.mark.parametrize(("container", "compression"), CONTAINERS)
def test_every_type_round_trips(tmp_path: Path, container: str, compression: str | None) -> None:
    path = write(tmp_path, container, compression)
    _, truth = build(1 if container == "ros1" else 2)
    with open_log(path) as log:
        assert log.topics["/odom"].count == 5 and log.topics["/chatter"].count == 1
        records = list(log.messages())
        _check_clouds([r for r in records if isinstance(r, PointCloud)], truth)
        _check_odometry([r for r in records if isinstance(r, Odometry)], truth["/odom"])
        _check_small(log, truth)
        tf = log.load_tf()
        assert not log.warnings
    static, _ = truth["tf"]
    np.testing.assert_allclose(tf.lookup("base_link", "lidar_0")[:3, 3], static[3], atol=0)
    T = tf.lookup("odom", "base_link", T0 + STEP + STEP // 2)
    np.testing.assert_allclose(T[:3, 3], [1.5, 0, 0], atol=1e-12)
    assert len([r for r in records if isinstance(r, list)]) == 6


def _check_clouds(clouds: list[PointCloud], truth: dict[str, object]) -> None:
    assert len(clouds) == len(LAYOUTS)
    for cloud in clouds:
        name = cloud.topic.removeprefix("/cloud/")
        pts, stamp = truth[cloud.topic]  # type: ignore[misc]
        assert cloud.stamp_ns == stamp and cloud.n_raw == len(pts) and cloud.height == 1
        xyz = np.stack([pts[a] for a in "xyz"], axis=1).astype(np.float32)
        np.testing.assert_array_equal(cloud.points_xyz, xyz)
        want = expected_stamps(name, pts, stamp)
        if want is None:
            assert cloud.point_stamps_ns is None
        else:
            np.testing.assert_array_equal(cloud.point_stamps_ns, want)
        if "intensity" in pts.dtype.names:
            np.testing.assert_array_equal(cloud.intensity, pts["intensity"].astype(np.float32))
        else:
            assert cloud.intensity is None


def _check_odometry(odoms: list[Odometry], truth: object) -> None:
    assert len(odoms) == 5
    for rec, (s, xyz, q, lin, ang) in zip(odoms, truth, strict=True):  # type: ignore[call-overload]
        assert rec.stamp_ns == s and (rec.frame_id, rec.child_frame_id) == ("odom", "base_link")
        np.testing.assert_array_equal(rec.position_xyz, xyz)
        np.testing.assert_array_equal(rec.quat_xyzw, q)
        np.testing.assert_array_equal(rec.linear_xyz, lin)
        np.testing.assert_array_equal(rec.angular_xyz, ang)
        assert rec.pose_cov.shape == (6, 6) and rec.twist_cov.shape == (6, 6)
    seed0 = np.random.default_rng(0)
    np.testing.assert_array_equal(odoms[0].pose_cov, seed0.normal(size=36).reshape(6, 6))


def _check_small(log: object, truth: dict[str, object]) -> None:
    track = load_odometry(log, "/odom")  # type: ignore[arg-type]
    np.testing.assert_array_equal(track.stamps_ns, [o[0] for o in truth["/odom"]])  # type: ignore[attr-defined]
    joints = load_joint_states(log, "/joint_states")  # type: ignore[arg-type]
    assert joints.names == ("left_wheel", "right_wheel")
    np.testing.assert_array_equal(joints.position, [j[1] for j in truth["/joint_states"]])  # type: ignore[attr-defined]
    np.testing.assert_array_equal(joints.velocity, [j[2] for j in truth["/joint_states"]])  # type: ignore[attr-defined]
    imu_track = load_imu(log, "/imu")  # type: ignore[arg-type]
    np.testing.assert_array_equal(imu_track.angular_velocity_xyz, [i[2] for i in truth["/imu"]])  # type: ignore[attr-defined]
    np.testing.assert_array_equal(imu_track.linear_acceleration_xyz, [i[3] for i in truth["/imu"]])  # type: ignore[attr-defined]
    recs = list(log.messages(types=["sensor_msgs/JointState", "sensor_msgs/Imu"]))  # type: ignore[attr-defined]
    assert {type(r) for r in recs} == {JointState, Imu} and len(recs) == 7


def test_bare_db3_without_definitions_uses_humble(tmp_path: Path) -> None:
    bag = write_rosbag2(tmp_path / "log", build(2)[0], store(2))
    db3 = tmp_path / "old.db3"
    shutil.copy(next(bag.glob("*.db3")), db3)
    with sqlite3.connect(db3) as db:
        db.execute("DELETE FROM message_definitions")
        db.execute(
            "INSERT INTO topics (name, type, serialization_format, offered_qos_profiles,"
            " type_description_hash) VALUES ('/thing', 'my_pkg/msg/Thing', 'cdr', '', '')"
        )
    with open_log(db3) as log:
        assert log.topics["/odom"].count == 5 and "/thing" not in log.topics
        assert any("/thing (my_pkg/msg/Thing)" in w and "has no definition" in w for w in log.warnings)
        assert len([r for r in log.messages(topics=["/odom"]) if isinstance(r, Odometry)]) == 5


def test_legacy_tf_message_in_ros1(tmp_path: Path) -> None:
    ts = store(1)
    msgs = [
        Msg(
            "/tf",
            LEGACY_TF,
            T0 + i,
            tf_message(ts, [(T0 + i, "/world", "/turtle1", [i, 0, 0], [0, 0, 0, 1])], LEGACY_TF),
        )
        for i in range(3)
    ]
    with open_log(write_ros1(tmp_path / "tf.bag", msgs, ts)) as log:
        assert log.topics["/tf"].msgtype == LEGACY_TF
        tf = log.load_tf()
    assert [(e.parent, e.child, e.count) for e in tf.edges()] == [("world", "turtle1", 3)]


def test_ros1_unsorted_chunks_come_out_in_time_order(tmp_path: Path) -> None:
    ts = store(1)
    rng = np.random.default_rng(3)
    stamps = rng.permutation(40) * 1000 + T0
    msgs = [
        Msg("/odom" if i % 2 else "/odom2", ODOM, int(s), odometry(ts, int(s), [i, 0, 0], [0, 0, 0, 1]))
        for i, s in enumerate(stamps)
    ]
    path = write_ros1(tmp_path / "unsorted.bag", msgs, ts, "lz4", chunk_threshold=1500)
    with open_log(path) as log:
        got = [r.stamp_ns for r in log.messages()]
    assert got == sorted(int(s) for s in stamps)


def test_several_files_merge_in_time_order_deterministically(tmp_path: Path) -> None:
    ts1, ts2 = store(1), store(2)
    a = [Msg("/odom", ODOM, T0 + 2 * i, odometry(ts1, T0 + 2 * i, [1, 0, 0], [0, 0, 0, 1])) for i in range(5)]
    b = [
        Msg("/odom", ODOM, T0 + 2 * i + (i % 2), odometry(ts2, T0 + 2 * i + (i % 2), [2, 0, 0], [0, 0, 0, 1]))
        for i in range(5)
    ]
    paths = [write_ros1(tmp_path / "a.bag", a, ts1), write_rosbag2(tmp_path / "b", b, ts2, "mcap")]
    runs = []
    for _ in range(2):
        with open_log(paths) as log:
            assert log.topics["/odom"].count == 10 and log.topics["/odom"].extra["connections"] == 2
            runs.append([(r.stamp_ns, r.position_xyz[0]) for r in log.messages()])
    assert runs[0] == runs[1]
    assert [s for s, _ in runs[0]] == sorted(s for s, _ in runs[0])
    ties = [x for s, x in runs[0] if s == T0]
    assert ties == [1.0, 2.0]


def test_split_rosbag2_directory_merges_files(tmp_path: Path) -> None:
    ts = store(2)
    first = write_rosbag2(
        tmp_path / "p0",
        [Msg("/odom", ODOM, T0 + 2 * i, odometry(ts, T0 + 2 * i, [i, 0, 0], [0, 0, 0, 1])) for i in range(4)],
        ts,
    )
    second = write_rosbag2(
        tmp_path / "p1",
        [
            Msg("/odom", ODOM, T0 + 2 * i + 1, odometry(ts, T0 + 2 * i + 1, [i + 0.5, 0, 0], [0, 0, 0, 1]))
            for i in range(4)
        ],
        ts,
    )
    shutil.move(next(second.glob("*.db3")), first / "part_1.db3")
    meta = (first / "metadata.yaml").read_text()
    (first / "metadata.yaml").write_text(meta.replace("- p0.db3", "- p0.db3\n  - part_1.db3"))
    with open_log(first) as log:
        assert log.topics["/odom"].count == 8
        xs = [r.position_xyz[0] for r in log.messages()]
    assert xs == [0, 0.5, 1, 1.5, 2, 2.5, 3, 3.5]
