"""simulate(): every format is a real log (rosbags reads it; calibtool.io.open_log too when present),
runs are deterministic for a seed, outputs are refused or replaced as asked."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from calibtool.errors import OutputError
from calibtool.pipeline.simulate import simulate
from calibtool.sim.truth import load_truth

EXPECTED_TOPICS = {
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/odom": "nav_msgs/msg/Odometry",
    "/joint_states": "sensor_msgs/msg/JointState",
    "/re05/points": "sensor_msgs/msg/PointCloud2",
    "/kinect/depth/points": "sensor_msgs/msg/PointCloud2",
    "/xtion/depth/points": "sensor_msgs/msg/PointCloud2",
}


def _digest(path: Path) -> dict[str, str]:
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


def _run(
    out: Path,
    fmt: str,
    seed: int,
    room: dict[str, Any],
    sensors: dict[str, Any],
    motion: dict[str, Any],
    **kw: Any,
) -> Any:
    return simulate(
        room, "jeeves", motion, out, fmt=fmt, seed=seed, robot_overrides=sensors, duration_s=1.5, **kw
    )


@pytest.mark.parametrize("fmt", ["mcap", "db3", "bag"])
def test_every_format_is_read_by_rosbags(
    tmp_path: Path,
    fmt: str,
    small_room: dict[str, Any],
    light_sensors: dict[str, Any],
    short_motion: dict[str, Any],
) -> None:
    from rosbags.highlevel import AnyReader

    s = _run(tmp_path / "log", fmt, 1, small_room, light_sensors, short_motion)
    assert s.log_path == (tmp_path / "log.bag" if fmt == "bag" else tmp_path / "log")
    assert s.truth_path.name == s.log_path.name + ".truth.yaml" and s.truth_path.is_file()
    assert s.trajectory_path.is_file()
    if fmt != "bag":
        assert (s.log_path / f"log.{fmt}").is_file() and (s.log_path / "metadata.yaml").is_file()
    with AnyReader([s.log_path]) as r:
        assert {c.topic: c.msgtype for c in r.connections} == EXPECTED_TOPICS
        counts = {c.topic: c.msgcount for c in r.connections}
        last = -1
        frames = set()
        for c, t, raw in r.messages():
            assert t >= last
            last = t
            msg = r.deserialize(raw, c.msgtype)
            if hasattr(msg, "header"):
                assert msg.header.frame_id or c.topic == "/joint_states"
                frames.add(msg.header.frame_id)
    assert counts == s.message_counts
    assert counts["/odom"] == 76  # 1.5 s at 50 Hz, both ends
    assert counts["/re05/points"] == 15  # sweeps starting at 0.0 .. 1.4 s end by 1.5 s
    assert counts["/kinect/depth/points"] == 8
    assert {"re05_link", "kinect_depth_optical_frame", "xtion_depth_optical_frame", "odom"} <= frames


@pytest.mark.parametrize("fmt", ["mcap", "bag", "db3"])
def test_read_by_calibtool_reader(
    tmp_path: Path,
    fmt: str,
    small_room: dict[str, Any],
    light_sensors: dict[str, Any],
    short_motion: dict[str, Any],
    clouds_of: Any,
) -> None:
    try:
        from calibtool.io import open_log
    except ImportError:
        pytest.skip("calibtool.io.open_log is not available yet")
    from calibtool.model import PointCloud

    s = _run(tmp_path / "log", fmt, 1, small_room, light_sensors, short_motion)
    truth = load_truth(s.truth_path)
    expected = clouds_of(s.log_path)  # decoded with rosbags directly
    with open_log([s.log_path]) as log:
        assert {t: i.msgtype for t, i in log.topics.items()} == EXPECTED_TOPICS
        assert log.warnings == []
        got = [r for r in log.messages(types=["sensor_msgs/msg/PointCloud2"]) if isinstance(r, PointCloud)]
        tf = log.load_tf()
    assert len(got) == len(expected)
    for rec, ref in zip(got, expected, strict=True):
        ok = np.isfinite(ref.xyz[:, 0])
        assert rec.frame_id == ref.frame_id and rec.stamp_ns == ref.stamp_ns
        assert np.array_equal(rec.points_xyz.astype(np.float64), ref.xyz[ok])
        if rec.frame_id == "re05_link":
            assert rec.point_stamps_ns is not None
            assert np.array_equal(rec.point_stamps_ns, ref.point_stamps_ns[ok])
    for e in truth["nominal"].values():
        T = tf.lookup("base_link", e["frame_id"])
        assert np.allclose(T[:3, 3], e["translation_m"], atol=1e-12)


@pytest.mark.parametrize("fmt", ["mcap", "bag", "db3"])
def test_same_seed_same_bytes(
    tmp_path: Path,
    fmt: str,
    small_room: dict[str, Any],
    light_sensors: dict[str, Any],
    short_motion: dict[str, Any],
) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a = _run(tmp_path / "a" / "log", fmt, 5, small_room, light_sensors, short_motion)
    b = _run(tmp_path / "b" / "log", fmt, 5, small_room, light_sensors, short_motion)
    assert _digest(a.log_path) == _digest(b.log_path)
    assert a.truth_path.read_bytes() == b.truth_path.read_bytes()
    assert a.trajectory_path.read_bytes() == b.trajectory_path.read_bytes()


def test_different_seed_differs(
    tmp_path: Path,
    small_room: dict[str, Any],
    light_sensors: dict[str, Any],
    short_motion: dict[str, Any],
    clouds_of: Any,
) -> None:
    a = _run(tmp_path / "a", "mcap", 5, small_room, light_sensors, short_motion)
    b = _run(tmp_path / "b", "mcap", 6, small_room, light_sensors, short_motion)
    ca, cb = clouds_of(a.log_path), clouds_of(b.log_path)
    assert len(ca) == len(cb)
    first_a, first_b = ca[0].xyz, cb[0].xyz
    assert first_a.shape != first_b.shape or not np.array_equal(first_a, first_b, equal_nan=True)
    ta, tb = load_truth(a.truth_path), load_truth(b.truth_path)
    assert ta["sensors"] == tb["sensors"]  # the truth is the robot's, not the seed's
    assert ta["nominal"]["re05"] != tb["nominal"]["re05"]
    assert a.trajectory_path.read_bytes() == b.trajectory_path.read_bytes()  # same motion, same truth


def test_refuses_existing_outputs(
    tmp_path: Path, small_room: dict[str, Any], light_sensors: dict[str, Any], short_motion: dict[str, Any]
) -> None:
    s = _run(tmp_path / "log", "mcap", 1, small_room, light_sensors, short_motion)
    before = _digest(s.log_path)
    with pytest.raises(OutputError, match=r"log exists already; pass overwrite \(--force\)"):
        _run(tmp_path / "log", "mcap", 2, small_room, light_sensors, short_motion)
    assert _digest(s.log_path) == before
    # a stray truth file alone also blocks
    (tmp_path / "other.truth.yaml").write_text("x")
    with pytest.raises(OutputError, match=r"other\.truth\.yaml exists already"):
        _run(tmp_path / "other", "mcap", 2, small_room, light_sensors, short_motion)
    s2 = _run(tmp_path / "log", "mcap", 2, small_room, light_sensors, short_motion, force=True)
    assert _digest(s2.log_path) != before
    assert load_truth(s2.truth_path)["seed"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "log",
        "log.trajectory.tum",
        "log.truth.yaml",
        "other.truth.yaml",
    ]


def test_progress_and_summary(
    tmp_path: Path, small_room: dict[str, Any], light_sensors: dict[str, Any], short_motion: dict[str, Any]
) -> None:
    seen: list[float] = []
    s = _run(tmp_path / "log", "mcap", 1, small_room, light_sensors, short_motion, progress=seen.append)
    assert seen and seen[-1] == 1.0
    assert all(0 <= f <= 1 for f in seen) and seen == sorted(seen)
    assert len(seen) > 10
    assert s.duration_s == pytest.approx(1.5)
    assert s.size_bytes > 10_000 and s.wall_time_s > 0 and s.realtime_factor > 1
    assert set(s.points_per_sensor) == {"re05", "kinect", "xtion"} and min(s.points_per_sensor.values()) > 0


def test_pipelined_ray_casting_matches_a_serial_run(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    small_room: dict[str, Any],
    light_sensors: dict[str, Any],
    short_motion: dict[str, Any],
) -> None:
    import calibtool.sim.engine as engine

    (tmp_path / "pipe").mkdir()
    (tmp_path / "serial").mkdir()
    a = _run(tmp_path / "pipe" / "log", "mcap", 9, small_room, light_sensors, short_motion)

    def serial(setup: Any, events: list[tuple[str, int]]) -> Any:
        for name, stamp in events:
            yield setup.sensors[name].measure(stamp, setup.world, setup.world_poses)

    monkeypatch.setattr(engine, "_measured_in_order", serial)
    b = _run(tmp_path / "serial" / "log", "mcap", 9, small_room, light_sensors, short_motion)
    assert _digest(a.log_path) == _digest(b.log_path)
