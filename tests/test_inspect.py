"""inspect_logs: per-topic summary from indexes, bounded sampling, the TF tree, what is missing."""

from __future__ import annotations

import json
from pathlib import Path

import io_bagfactory as F  # noqa: N812 (the factory, F.Msg, F.write_ros1 ...)
import numpy as np
import pytest

from calibtool.errors import LogError
from calibtool.pipeline.inspect import inspect_logs

BAGS = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "bags"
T0 = 1_700_000_000_000_000_000
STEP = 100_000_000


XYZ = np.dtype({"names": ["x", "y", "z"], "formats": ["<f4"] * 3, "offsets": [0, 4, 8], "itemsize": 16})


def clouds(ts: object, topic: str, frame: str, n: int, sizes: list[int]) -> list[object]:
    out = []
    for k in range(n):
        pts = np.zeros(sizes[k % len(sizes)], XYZ)
        pts["x"] = 1.0
        out.append(F.Msg(topic, F.PC2, T0 + k * STEP, F.pointcloud2(ts, T0 + k * STEP, frame, pts)))
    return out


def complete_log(tmp_path: Path, storage: str = "mcap") -> Path:
    """Odometry driving 1 m steps while turning 0.1 rad per step, a lidar attached by tf_static."""
    ts = F.store(2)
    msgs = clouds(ts, "/lidar/points", "lidar", 50, [100, 120, 80])
    for i in range(11):
        yaw = 0.1 * i
        msgs.append(
            F.Msg(
                "/odom",
                F.ODOM,
                T0 + i * STEP,
                F.odometry(ts, T0 + i * STEP, [i, 0, 0], [0, 0, np.sin(yaw / 2), np.cos(yaw / 2)]),
            )
        )
        msgs.append(
            F.Msg(
                "/tf",
                F.TF2,
                T0 + i * STEP,
                F.tf_message(ts, [(T0 + i * STEP, "odom", "base_link", [i, 0, 0], [0, 0, 0, 1])]),
            )
        )
    msgs.append(
        F.Msg(
            "/tf_static",
            F.TF2,
            T0,
            F.tf_message(ts, [(T0, "base_link", "lidar", [0.1, 0, 0.3], [0, 0, 0, 1])]),
        )
    )
    msgs.sort(key=lambda m: m.stamp_ns)
    return F.write_rosbag2(tmp_path / "complete", msgs, ts, storage)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_complete_log_needs_nothing(tmp_path: Path, storage: str) -> None:
    report = inspect_logs(complete_log(tmp_path, storage))
    assert report.missing == ()
    topics = {t.topic: t for t in report.topics}
    cloud = topics["/lidar/points"]
    assert cloud.count == 50 and cloud.frame_id == "lidar"
    assert cloud.rate_hz == pytest.approx(10.0)
    assert cloud.cloud is not None and cloud.cloud.sampled == 5
    assert (cloud.cloud.points_min, cloud.cloud.points_median, cloud.cloud.points_max) == (80, 100, 120)
    assert cloud.cloud.fields == "x:f4@0 y:f4@4 z:f4@8" and not cloud.cloud.organized
    odom = topics["/odom"]
    assert odom.motion is not None and odom.frame_id == "odom"
    assert odom.motion.distance_m == pytest.approx(10.0) and odom.motion.rotation_rad == pytest.approx(1.0)
    edges = {(e.parent, e.child): e for e in report.tf_edges}
    assert edges[("base_link", "lidar")].is_static and edges[("odom", "base_link")].count == 11
    assert report.duration_s == pytest.approx(4.9)
    data = json.loads(json.dumps(report.to_dict()))
    assert data["topics"][0]["topic"] == "/lidar/points" and data["missing"] == []
    text = report.to_text()
    assert "/lidar/points" in text and "80/100/120 pts" in text and "nothing" in text


def test_what_is_missing_is_named(tmp_path: Path) -> None:
    ts = F.store(1)
    msgs = clouds(ts, "/kinect/points", "kinect_depth", 3, [10])
    msgs.append(
        F.Msg(
            "/tf_static", F.TF2, T0, F.tf_message(ts, [(T0, "base_link", "laser", [0, 0, 0], [0, 0, 0, 1])])
        )
    )
    report = inspect_logs(F.write_ros1(tmp_path / "partial.bag", msgs, ts))
    assert report.missing == (
        "no nav_msgs/Odometry or sensor_msgs/JointState topic",
        "no tf_static for frame kinect_depth (cloud frame of /kinect/points)",
    )
    columns, rows = report.topic_table()
    assert columns[0] == "topic" and [r[0] for r in rows] == ["/kinect/points", "/tf_static"]


def test_no_clouds_no_tf(tmp_path: Path) -> None:
    ts = F.store(2)
    msgs = [
        F.Msg("/joint_states", F.JOINTS, T0 + i, F.joint_state(ts, T0 + i, ["l", "r"], [i, i]))
        for i in range(3)
    ]
    report = inspect_logs(F.write_rosbag2(tmp_path / "joints", msgs, ts))
    assert report.missing == ("no PointCloud2 or LaserScan topic", "no base_link frame in TF")
    assert report.topics[0].joints == ("l", "r")


def test_standing_still_is_reported(tmp_path: Path) -> None:
    ts = F.store(2)
    msgs = [F.Msg("/odom", F.ODOM, T0 + i, F.odometry(ts, T0 + i, [0, 0, 0], [0, 0, 0, 1])) for i in range(5)]
    report = inspect_logs(F.write_rosbag2(tmp_path / "still", msgs, ts))
    assert "no motion: the odometry moves less than 5 cm and 0.05 rad" in report.missing


def test_real_bag_tf_tree_and_warnings() -> None:
    if not (BAGS / "MANIFEST.md").is_file():
        pytest.skip(f"third-party bags not found at {BAGS}")
    report = inspect_logs(BAGS / "rosbag.js__example.bag")
    kinds = {(e.parent, e.child): (e.is_static, e.count) for e in report.tf_edges}
    assert kinds[("world", "turtle1")] == (False, 1344) and kinds[("turtle1", "carrot")] == (True, 1)
    assert "no base_link frame in TF" in report.missing
    services = inspect_logs(BAGS / "ros2_rosbag2__only_services.mcap")
    assert services.topics == () and any("/add_two_ints/_service_event" in w for w in services.warnings)


def test_unreadable_log_raises(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="nothing at that path"):
        inspect_logs(tmp_path / "missing.mcap")


def test_cut_short_log_shows_what_was_lost(tmp_path: Path) -> None:
    bag = complete_log(tmp_path)
    mcap = next(bag.glob("*.mcap"))
    data = mcap.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])  # one chunk: nothing intact, refused in one line
    with pytest.raises(LogError, match=r"no intact message"):
        inspect_logs(cut)
    big = F.write_rosbag2(tmp_path / "big", _many_chunks(), F.store(2), "mcap")
    data = next(big.glob("*.mcap")).read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    report = inspect_logs(cut)
    (loss,) = report.losses
    assert loss.cut_short and {t.topic for t in loss.topics} == {"/lidar/points"}
    assert report.loss_lines[0] in report.warnings and f"{cut}: cut short at byte" in report.loss_lines[0]
    text = report.to_text()
    assert "lost data (damaged regions skipped):" in text and text.count(report.loss_lines[0]) == 1
    data_json = json.loads(json.dumps(report.to_dict()))
    assert data_json["losses"][0]["topics"] == [{"topic": "/lidar/points", "messages": None}]
    assert data_json["losses"][0]["cut_short"] is True
    assert report.topics[0].count < 400


def _many_chunks() -> list[object]:
    """400 clouds of 2000 points: many MCAP chunks."""
    return clouds(F.store(2), "/lidar/points", "lidar", 400, [2000])


def test_inspect_says_where_heights_are_measured_from(tmp_path) -> None:
    """base_footprint below base_link in /tf_static: heights from it; without: the assumption."""
    from calibtool.pipeline.inspect import inspect_logs

    sample = Path(__file__).resolve().parents[1] / "sample_logs" / "jeeves_room_fig8"
    report = inspect_logs(sample)
    assert report.floor["source"] == "assumed" and "assuming base_link lies on it" in report.to_text()
    assert report.to_dict()["floor"]["z_base_m"] == 0.0


def test_laserscan_topics_are_summarized_and_tf_odometry_counts(tmp_path: Path) -> None:
    ts = F.store(1)
    msgs = []
    for k in range(6):
        t = T0 + k * STEP
        ranges = [1.0, np.nan, 2.0, 30.0] if k != 3 else [np.nan] * 4  # one scan without a valid beam
        scan = F.laser_scan(ts, t, "laser", ranges, angle_min=-0.5, angle_increment=0.25, range_max=20.0)
        msgs.append(F.Msg("/scan", F.SCAN, t, scan))
        edge = (t, "odom", "base_link", (0.1 * k, 0.0, 0.0), (0, 0, 0, 1))
        msgs.append(F.Msg("/tf", F.LEGACY_TF, t, F.tf_message(ts, [edge], F.LEGACY_TF)))
    path = F.write_ros1(tmp_path / "scan.bag", msgs, ts)
    report = inspect_logs(path)
    (scan,) = [t for t in report.topics if t.topic == "/scan"]
    assert scan.frame_id == "laser" and scan.scan is not None
    s = scan.scan
    assert (s.beams, s.angle_first_rad, s.angle_last_rad, s.range_max_m) == (4, -0.5, 0.25, 20.0)
    assert (s.sampled, s.valid_min, s.valid_max, s.intensities) == (5, 0, 2, False)
    _, rows = report.topic_table()
    (row,) = [r for r in rows if r[0] == "/scan"]
    assert "4 beams, -28.6 to 14.3 deg, 0.05-20 m" in row[-1]
    assert not any("PointCloud2" in m or "LaserScan" in m for m in report.missing)  # a laser is a sensor
    assert not any("Odometry" in m for m in report.missing)  # odom -> base_link on /tf is odometry
    assert json.dumps(report.to_dict())
