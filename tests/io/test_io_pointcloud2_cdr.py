"""Direct CDR parse of PointCloud2: identical to rosbags' deserializer, or a fallback to it."""

from __future__ import annotations

import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from io_bagfactory import CLOUD_LAYOUTS, PC2, Msg, pointcloud2, store, write_rosbag2
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

import calibtool.io.log as log_module
from calibtool.io import open_log
from calibtool.io.pointcloud2 import pointcloud_from_msg
from calibtool.io.pointcloud2_cdr import has_standard_pointcloud2, parse_pointcloud2_cdr
from calibtool.model import PointCloud

STAMP = 1_700_000_000_123_456_789
TS = store(2)

LAYOUTS: dict[str, np.dtype] = {
    "xyz_i_ring_time_32b": CLOUD_LAYOUTS["velodyne_32b_time_f32"],
    "rgb_15b_unaligned": CLOUD_LAYOUTS["rgb_15b_unaligned"],
    "f64_xyz_abs_timestamp": CLOUD_LAYOUTS["f64_xyz_abs_timestamp_s"],
    "bigendian_t_u32": np.dtype(
        {
            "names": ["x", "y", "z", "intensity", "t"],
            "formats": [">f4", ">f4", ">f4", ">f4", ">u4"],
            "offsets": [0, 4, 8, 12, 16],
            "itemsize": 20,
        }
    ),
    "sec_nsec": np.dtype(
        {
            "names": ["x", "y", "z", "time_sec", "time_nsec"],
            "formats": ["<f4", "<f4", "<f4", "<u4", "<u4"],
            "offsets": [0, 4, 8, 12, 16],
            "itemsize": 20,
        }
    ),
}


def make_cloud(name: str, n: int, rng: np.random.Generator, nan_fraction: float = 0.1) -> np.ndarray:
    pts = np.zeros(n, LAYOUTS[name])
    for axis in "xyz":
        pts[axis] = rng.uniform(-20, 20, n)
    if n:
        pts["x"][rng.random(n) < nan_fraction] = np.nan
        pts["z"][rng.random(n) < nan_fraction / 2] = np.inf
    names = pts.dtype.names or ()
    if "intensity" in names:
        pts["intensity"] = rng.integers(0, 255, n)
    if "time" in names:
        pts["time"] = np.sort(rng.uniform(0, 0.1, n))
    if "t" in names:
        pts["t"] = rng.integers(0, 100_000_000, n)
    if "timestamp" in names:
        pts["timestamp"] = STAMP / 1e9 + rng.uniform(0, 0.1, n)
    if "time_sec" in names:
        pts["time_sec"], pts["time_nsec"] = STAMP // 10**9, rng.integers(0, 10**9, n)
    return pts


def serialized(msg: Any, little_endian: bool = True) -> bytes:
    return bytes(TS.serialize_cdr(msg, PC2, little_endian=little_endian))


def assert_same_message(parsed: Any, ref: Any) -> None:
    assert parsed is not None
    assert (parsed.header.stamp.sec, parsed.header.stamp.nanosec) == (
        ref.header.stamp.sec,
        ref.header.stamp.nanosec,
    )
    assert parsed.header.frame_id == ref.header.frame_id
    assert (parsed.height, parsed.width, parsed.point_step, parsed.row_step) == (
        ref.height,
        ref.width,
        ref.point_step,
        ref.row_step,
    )
    assert (parsed.is_bigendian, parsed.is_dense) == (ref.is_bigendian, ref.is_dense)
    assert [(f.name, f.offset, f.datatype, f.count) for f in parsed.fields] == [
        (f.name, f.offset, f.datatype, f.count) for f in ref.fields
    ]
    assert bytes(parsed.data) == ref.data.tobytes()


def assert_same_cloud(a: PointCloud, b: PointCloud) -> None:
    assert (a.topic, a.frame_id, a.stamp_ns, a.height, a.width, a.n_raw, a.fields) == (
        b.topic,
        b.frame_id,
        b.stamp_ns,
        b.height,
        b.width,
        b.n_raw,
        b.fields,
    )
    for name in ("points_xyz", "point_stamps_ns", "intensity"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            assert x.dtype == y.dtype and x.shape == y.shape, name
            np.testing.assert_array_equal(x, y, err_msg=name)


def cases() -> list[tuple[str, Any]]:
    """(id, message): every layout, organized clouds with row padding, empty clouds, frame ids of
    every length modulo 4 (each gives other alignment padding), multi-count fields."""
    rng = np.random.default_rng(11)
    out = []
    for name in LAYOUTS:
        for frame in ("", "l", "li", "lid", "lidar", "/os_sensor/lidar_frame_ü"):
            out.append(
                (f"{name}-frame{len(frame)}", pointcloud2(TS, STAMP, frame, make_cloud(name, 37, rng)))
            )
        pts = make_cloud(name, 4 * 9, rng, nan_fraction=0.3)
        out.append((f"{name}-organized", pointcloud2(TS, STAMP, "cam", pts, height=4, row_padding=5)))
        out.append((f"{name}-empty", pointcloud2(TS, STAMP, "cam", make_cloud(name, 0, rng))))
    pts = make_cloud("xyz_i_ring_time_32b", 10, rng)
    counted = [("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1), ("pad", 12, 2, 4), ("time", 24, 7, 1)]
    out.append(("count-4-field", pointcloud2(TS, STAMP, "l", pts, fields=counted, is_dense=False)))
    out.append(("no-fields", pointcloud2(TS, STAMP, "l", pts, fields=[])))
    return out


CASES = cases()


@pytest.mark.parametrize("msg", [m for _, m in CASES], ids=[i for i, _ in CASES])
def test_parse_matches_rosbags(msg: Any) -> None:
    raw = serialized(msg)
    ref = TS.deserialize_cdr(raw, PC2)
    parsed = parse_pointcloud2_cdr(memoryview(raw))
    assert_same_message(parsed, ref)
    assert parse_pointcloud2_cdr(raw) == parsed  # bytes in, same result
    if {"x", "y", "z"} <= {f.name for f in ref.fields}:
        assert_same_cloud(
            pointcloud_from_msg(parsed, "/p", STAMP, "f"), pointcloud_from_msg(ref, "/p", STAMP, "f")
        )


def test_alternating_field_lists_and_positions() -> None:
    """The remembered field list is only reused for the same bytes at an aligned position."""
    rng = np.random.default_rng(3)
    msgs = [
        pointcloud2(TS, STAMP, frame, make_cloud(name, 5, rng))
        for frame in ("a", "abcde", "")
        for name in ("xyz_i_ring_time_32b", "sec_nsec", "xyz_i_ring_time_32b")
    ]
    for msg in msgs * 2:
        raw = serialized(msg)
        assert_same_message(parse_pointcloud2_cdr(raw), TS.deserialize_cdr(raw, PC2))


def test_big_endian_cdr_is_left_to_rosbags() -> None:
    msg = pointcloud2(TS, STAMP, "lidar", make_cloud("xyz_i_ring_time_32b", 8, np.random.default_rng(0)))
    raw = serialized(msg, little_endian=False)
    assert raw[:2] == b"\x00\x00"
    assert parse_pointcloud2_cdr(raw) is None
    assert TS.deserialize_cdr(raw, PC2).width == 8


def rosbags_or_error(raw: bytes) -> Any:
    try:
        return TS.deserialize_cdr(raw, PC2)
    except SerdeError as err:
        return err


def test_damaged_buffers_give_none_where_rosbags_fails() -> None:
    """Every truncation, trailing garbage, bad terminators and encodings: never a different message."""
    msg = pointcloud2(TS, STAMP, "lidar", make_cloud("xyz_i_ring_time_32b", 3, np.random.default_rng(5)))
    good = serialized(msg)
    frame_at = 4 + 8 + 4  # encapsulation, stamp, frame_id length
    damaged = [good[:n] for n in range(len(good))]
    damaged += [good + b"\x00" * 3, good + b"\x00" * 4, good + b"\x01" * 9]
    damaged.append(good[: frame_at + 5] + b"X" + good[frame_at + 6 :])  # frame_id terminator
    damaged.append(good[:frame_at] + b"\xff\xfe" + good[frame_at + 2 :])  # not UTF-8
    damaged.append(b"\x01\x01" + good[2:])  # unknown encapsulation
    lengths = good[: frame_at - 4] + (10**6).to_bytes(4, "little") + good[frame_at:]
    damaged.append(lengths)  # frame_id length beyond the buffer
    for raw in damaged:
        ref = rosbags_or_error(raw)
        parsed = parse_pointcloud2_cdr(raw)
        if isinstance(ref, SerdeError):
            assert parsed is None, raw
        elif parsed is not None:
            assert_same_message(parsed, ref)


def test_standard_definition_check() -> None:
    assert has_standard_pointcloud2(get_typestore(Stores.ROS2_HUMBLE))
    assert not has_standard_pointcloud2(get_typestore(Stores.ROS1_NOETIC))  # header has seq
    assert not has_standard_pointcloud2(get_typestore(Stores.EMPTY))
    custom = get_typestore(Stores.EMPTY)
    custom.register(
        get_types_from_msg(
            "std_msgs/Header header\nuint32 height\nuint32 width\nuint8[] data\nbool is_dense", PC2
        )
    )
    custom.register(
        get_types_from_msg("builtin_interfaces/Time stamp\nstring frame_id", "std_msgs/msg/Header")
    )
    custom.register(get_types_from_msg("int32 sec\nuint32 nanosec", "builtin_interfaces/msg/Time"))
    assert not has_standard_pointcloud2(custom)


def read_clouds(path: Path) -> list[PointCloud]:
    with open_log(path) as log:
        return [r for r in log.messages() if isinstance(r, PointCloud)]


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_log_records_match_rosbags_path(
    tmp_path: Path, storage: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Whole logs: the direct parse and rosbags' deserializer give identical records."""
    rng = np.random.default_rng(8)
    msgs = []
    for k, name in enumerate(LAYOUTS):
        pts = make_cloud(name, 40 + k, rng)
        msgs.append(Msg(f"/cloud/{k}", PC2, STAMP + k, pointcloud2(TS, STAMP + k, f"/frame{k}", pts)))
    zero_stamp = pointcloud2(TS, 0, "lidar", make_cloud("xyz_i_ring_time_32b", 6, rng))
    msgs.append(Msg("/cloud/zero", PC2, STAMP + 99, zero_stamp))
    path = write_rosbag2(tmp_path / "log", msgs, TS, storage)
    with open_log(path) as log:
        fast = [r for r in log.messages() if isinstance(r, PointCloud)]
        fast_warnings = log.warnings
    monkeypatch.setattr(log_module, "parse_pointcloud2_cdr", lambda raw: None)
    with open_log(path) as log:
        slow = [r for r in log.messages() if isinstance(r, PointCloud)]
        assert log.warnings == fast_warnings
    assert len(fast) == len(slow) == len(msgs)
    for a, b in zip(fast, slow, strict=True):
        assert_same_cloud(a, b)
    assert fast[-1].stamp_ns == STAMP + 99  # zero header stamp: log time, as on the rosbags path


def test_damaged_message_in_a_log_is_skipped_and_counted(tmp_path: Path) -> None:
    """A message the direct parse refuses goes to rosbags, whose error is counted as before."""
    rng = np.random.default_rng(1)
    msgs = [
        Msg("/points", PC2, STAMP + k, pointcloud2(TS, STAMP + k, "lidar", make_cloud("sec_nsec", 4, rng)))
        for k in range(3)
    ]
    bag = write_rosbag2(tmp_path / "b", msgs, TS)
    db3 = next(bag.glob("*.db3"))
    with sqlite3.connect(db3) as db:
        (data,) = db.execute("SELECT data FROM messages WHERE timestamp=?", (STAMP + 1,)).fetchone()
        db.execute("UPDATE messages SET data=? WHERE timestamp=?", (data[:-30], STAMP + 1))
    with open_log(db3) as log:
        assert [r.stamp_ns for r in log.messages()] == [STAMP, STAMP + 2]  # type: ignore[union-attr]
        assert any("/points: 1 message(s) could not be deserialized" in w for w in log.warnings)
