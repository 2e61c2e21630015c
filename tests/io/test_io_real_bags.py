"""Every third-party log in ../shared/data/bags reads with MANIFEST.md's counts, or is refused clearly."""

from __future__ import annotations

import re
import struct
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from calibtool.errors import LogError
from calibtool.io import load_odometry, open_log
from calibtool.io.decode import DECODED_TYPES
from calibtool.model import PointCloud

BAGS = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "bags"
MANIFEST = BAGS / "MANIFEST.md"

#: Files calibtool must refuse, with what the one-line error must say.
REFUSED = {
    "lichtblick__example_logs.mcap": r"no ROS message channels in .*\(profile '', encodings json\)",
    "rosbag.js__empty-file.bag": r"expected a ROS 1 \.bag.*found an empty file \(0 bytes\); fix:",
}
#: Files read as empty logs, with the skipped channel a warning must name.
READ_AS_EMPTY = {"ros2_rosbag2__only_services.mcap": "/add_two_ints/_service_event"}


def _manifest() -> dict[str, dict[str, tuple[str, int]]]:
    """name -> {topic: (type, count summed over connections)} from MANIFEST.md."""
    entries: dict[str, dict[str, tuple[str, int]]] = {}
    for block in MANIFEST.read_text().split("\n## ")[1:]:
        name = block.split("\n", 1)[0].split()[0]  # "NAME" or "NAME — a note"
        counts: Counter[str] = Counter()
        types: dict[str, str] = {}
        for m in re.finditer(r"`([^`\s]+)` `([^`]+/msg/[^`]+)`: (\d+)\b", block):
            counts[m[1]] += int(m[3])
            types[m[1]] = m[2]
        entries[name] = {t: (types[t], n) for t, n in counts.items()}
    return entries


def _need_bags() -> None:
    if not MANIFEST.is_file():
        pytest.skip(f"third-party bags not found at {BAGS} (shared data not mounted)")


ENTRIES = _manifest() if MANIFEST.is_file() else {}
NAMES = sorted(ENTRIES) or ["<bags missing>"]


def test_manifest_lists_every_file() -> None:
    _need_bags()
    on_disk = {p.name for p in BAGS.iterdir() if p.name != "MANIFEST.md"}
    assert on_disk == set(ENTRIES)


@pytest.mark.parametrize("name", NAMES)
def test_reads_with_manifest_counts_or_refuses(name: str) -> None:
    _need_bags()
    path = BAGS / name
    if name in REFUSED:
        with pytest.raises(LogError, match=REFUSED[name]) as info:
            open_log(path)
        assert "\n" not in str(info.value)
        return
    with open_log(path) as log:
        if name in READ_AS_EMPTY:
            assert log.topics == {}
            assert any(READ_AS_EMPTY[name] in w for w in log.warnings)
            return
        got = {t: (i.msgtype, i.count) for t, i in log.topics.items()}
        assert got == ENTRIES[name]
        decodable = sum(i.count for i in log.topics.values() if i.msgtype in DECODED_TYPES)
        assert sum(1 for _ in log.messages()) == decodable
        assert not [w for w in log.warnings if "deserialized" in w]


def test_ros_numpy_unaligned_rgb_cloud_decodes_100_points() -> None:
    _need_bags()
    with open_log(BAGS / "ros_numpy__test.bag") as log:
        (cloud,) = list(log.messages(topics=["/pointcloud"]))
        raw = log.first_message("/pointcloud")
    assert isinstance(cloud, PointCloud)
    assert cloud.points_xyz.shape == (100, 3) and cloud.n_raw == 100
    assert [f.name for f in cloud.fields] == ["x", "y", "z", "r", "g", "b"] and raw.point_step == 15
    data = bytes(raw.data)
    expected = np.array([struct.unpack_from("<3f", data, 15 * i) for i in range(100)], np.float32)
    np.testing.assert_array_equal(cloud.points_xyz, expected)


def test_rosbag_js_legacy_tf_on_two_connections() -> None:
    _need_bags()
    with open_log(BAGS / "rosbag.js__example.bag") as log:
        assert log.topics["/tf"].extra["connections"] == 2
        tf = log.load_tf()
    edges = {(e.parent, e.child): e for e in tf.edges()}
    assert {("world", "turtle1"), ("world", "turtle2"), ("turtle1", "carrot")} <= set(edges)
    assert edges[("world", "turtle1")].count == 1344 and not edges[("world", "turtle1")].is_static
    assert edges[("turtle1", "carrot")].is_static
    t = (edges[("world", "turtle2")].start_ns + edges[("world", "turtle2")].end_ns) // 2
    T_world_carrot = tf.lookup("world", "carrot", t)
    T_turtle2_carrot = tf.lookup("turtle2", "carrot", t)
    np.testing.assert_allclose(tf.lookup("world", "turtle2", t) @ T_turtle2_carrot, T_world_carrot, atol=1e-9)


def test_robot_localization_bz2_odometry() -> None:
    _need_bags()
    with open_log(BAGS / "robot_localization__test2.bag") as log:
        track = load_odometry(log, "/jackal_velocity_controller/odom")
    assert len(track.stamps_ns) == 3060 and track.positions_xyz.shape == (3060, 3)
    assert np.all(np.diff(track.stamps_ns) >= 0)
    assert (track.frame_id, track.child_frame_id) == ("odom", "base_link")


def test_split_sqlite3_bag_is_read_in_time_order() -> None:
    _need_bags()
    with open_log(BAGS / "ros2_rosbag2__sqlite3_wbag") as log:
        source = log._sources[0]
        keys = [ch.key for ch in source.channels]
        stamps = [m[0] for m in source.messages(keys)]
        files = {k >> 32 for k in keys}
    assert len(stamps) == 6074 and stamps == sorted(stamps) and len(files) == 5
