"""sensor_msgs/LaserScan decoding: beams to points, the drivers' corner cases, skips counted per reason."""

from __future__ import annotations

from pathlib import Path

import io_bagfactory as F  # noqa: N812
import numpy as np
import pytest

from calibtool.io import LASER_SCAN, ScanSkippedError, laserscan_from_msg, open_log
from calibtool.io.laserscan import (
    INTENSITIES_DROPPED,
    NO_BEAMS,
    NO_LOWER_LIMIT,
    NO_UPPER_LIMIT,
    NO_VALID_RANGE,
    ZERO_INCREMENT,
)
from calibtool.model import PointCloud

T0 = 1_700_000_000_000_000_000
STEP = 100_000_000
BAGS = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "bags"
REAL = BAGS / "zaki0929__bagfiles__2019-jan17-expt08.bag"


def _decode(msg: object, notes: dict[str, int] | None = None) -> PointCloud:
    from collections import Counter

    counter: Counter[str] = Counter()
    cloud = laserscan_from_msg(msg, "/scan", T0, "laser", counter)
    if notes is not None:
        notes.update(counter)
    return cloud


@pytest.mark.parametrize("ros", [1, 2])
def test_beams_become_points_in_the_scan_plane(ros: int) -> None:
    ts = F.store(ros)
    rng = np.random.default_rng(3)
    n = 360
    ranges = rng.uniform(0.5, 8.0, n)
    inc = 2 * np.pi / n
    msg = F.laser_scan(ts, T0, "laser", ranges, angle_min=-np.pi, angle_increment=inc, time_increment=2e-4)
    cloud = _decode(msg)
    angles = -np.pi + np.arange(n) * inc
    expected = np.stack([ranges * np.cos(angles), ranges * np.sin(angles), np.zeros(n)], axis=1)
    assert cloud.points_xyz.dtype == np.float32 and cloud.points_xyz.shape == (n, 3)
    np.testing.assert_allclose(cloud.points_xyz, expected, atol=1e-5)
    assert np.all(cloud.points_xyz[:, 2] == 0.0)
    assert (cloud.height, cloud.width, cloud.n_raw, cloud.frame_id) == (1, n, n, "laser")
    assert cloud.point_stamps_ns is not None
    np.testing.assert_array_equal(cloud.point_stamps_ns, T0 + np.round(np.arange(n) * 2e5).astype(np.int64))
    assert cloud.intensity is None


def test_invalid_beams_dropped_stamps_and_intensities_follow_the_kept_ones() -> None:
    ts = F.store(2)
    ranges = [1.0, np.nan, np.inf, -np.inf, 0.01, 11.0, 2.0, 10.0, 0.05]
    intens = np.arange(len(ranges), dtype=float) * 10
    msg = F.laser_scan(
        ts, T0, "laser", ranges, angle_min=0.0, angle_increment=0.1, intensities=intens, time_increment=1e-3
    )
    cloud = _decode(msg)
    kept = np.array([0, 6, 7, 8])  # inside [0.05, 10] inclusive
    r = np.linalg.norm(cloud.points_xyz, axis=1)
    np.testing.assert_allclose(r, np.asarray(ranges)[kept], rtol=1e-6)
    np.testing.assert_allclose(
        np.arctan2(cloud.points_xyz[:, 1], cloud.points_xyz[:, 0]), kept * 0.1, atol=1e-6
    )
    assert cloud.intensity is not None
    np.testing.assert_array_equal(cloud.intensity, intens[kept].astype(np.float32))
    assert cloud.point_stamps_ns is not None
    np.testing.assert_array_equal(cloud.point_stamps_ns, T0 + kept * 1_000_000)
    assert cloud.n_raw == len(ranges)


def test_negative_increment_sweeps_clockwise() -> None:
    ts = F.store(1)
    msg = F.laser_scan(ts, T0, "laser", [1.0, 1.0, 1.0], angle_min=np.pi / 2, angle_increment=-np.pi / 2)
    cloud = _decode(msg)
    # beams at +90, 0, -90 deg: +y, +x, -y
    np.testing.assert_allclose(cloud.points_xyz, [[0, 1, 0], [1, 0, 0], [0, -1, 0]], atol=1e-6)


@pytest.mark.parametrize(
    ("ranges", "kwargs", "reason"),
    [
        ([], {}, NO_BEAMS),
        ([1.0, 2.0], {"angle_increment": 0.0}, ZERO_INCREMENT),
        ([1.0, 2.0], {"angle_increment": float("nan")}, ZERO_INCREMENT),
        ([np.nan, np.inf, 0.0, 20.0], {}, NO_VALID_RANGE),
    ],
)
def test_scans_without_a_point_are_refused_with_their_reason(
    ranges: list[float], kwargs: dict[str, float], reason: str
) -> None:
    ts = F.store(2)
    with pytest.raises(ScanSkippedError, match="scan on /scan skipped") as err:
        _decode(F.laser_scan(ts, T0, "laser", ranges, **kwargs))
    assert err.value.reason == reason


@pytest.mark.parametrize("range_max", [0.0, float("nan"), 0.01])
def test_range_max_unset_means_no_upper_limit(range_max: float) -> None:
    ts = F.store(2)
    notes: dict[str, int] = {}
    cloud = _decode(F.laser_scan(ts, T0, "laser", [1.0, 50.0, 0.01], range_max=range_max), notes)
    np.testing.assert_allclose(np.linalg.norm(cloud.points_xyz, axis=1), [1.0, 50.0], rtol=1e-6)
    assert notes == {NO_UPPER_LIMIT: 1}


def test_range_min_negative_means_zero_and_wrong_intensity_length_is_dropped() -> None:
    ts = F.store(2)
    notes: dict[str, int] = {}
    cloud = _decode(
        F.laser_scan(ts, T0, "laser", [0.0, 1.0], range_min=-1.0, intensities=[5.0, 6.0, 7.0]), notes
    )
    assert len(cloud.points_xyz) == 2
    assert cloud.intensity is None
    assert notes == {NO_LOWER_LIMIT: 1, INTENSITIES_DROPPED: 1}


def test_zero_time_increment_gives_no_beam_stamps() -> None:
    ts = F.store(2)
    cloud = _decode(F.laser_scan(ts, T0, "laser", [1.0, 2.0], time_increment=0.0))
    assert cloud.point_stamps_ns is None


@pytest.mark.parametrize(("ros", "storage"), [(1, None), (2, "sqlite3"), (2, "mcap")])
def test_log_skips_and_counts_bad_scans_and_reads_the_rest(
    tmp_path: Path, ros: int, storage: str | None
) -> None:
    ts = F.store(ros)
    scans = [
        F.laser_scan(ts, T0, "/laser", [1.0] * 10),  # leading slash of ROS 1 tf frames dropped
        F.laser_scan(ts, T0 + STEP, "laser", [np.nan] * 10),
        F.laser_scan(ts, T0 + 2 * STEP, "laser", [1.0] * 5, angle_increment=0.0),
        F.laser_scan(ts, T0 + 3 * STEP, "laser", [2.0] * 20, range_max=0.0),  # beam count changes
        F.laser_scan(ts, T0 + 4 * STEP, "laser", [np.inf] * 3),
        F.laser_scan(ts, T0 + 5 * STEP, "laser", [3.0] * 7, angle_increment=-0.01, intensities=[1.0] * 7),
    ]
    msgs = [F.Msg("/scan", F.SCAN, T0 + k * STEP, m) for k, m in enumerate(scans)]
    path = (
        F.write_ros1(tmp_path / "s.bag", msgs, ts)
        if ros == 1
        else F.write_rosbag2(tmp_path / "s", msgs, ts, storage or "sqlite3")
    )
    with open_log(path) as log:
        assert log.topics["/scan"].msgtype == LASER_SCAN
        clouds = [c for c in log.messages(topics=["/scan"]) if isinstance(c, PointCloud)]
        assert [len(c.points_xyz) for c in clouds] == [10, 20, 7]
        assert [c.frame_id for c in clouds] == ["laser"] * 3
        assert clouds[2].intensity is not None and clouds[2].width == 7
        assert log.skipped == {"/scan": {NO_VALID_RANGE: 2, ZERO_INCREMENT: 1}}
        assert log.repaired == {"/scan": {NO_UPPER_LIMIT: 1}}
        lines = [w for w in log.warnings if w.startswith("topic /scan")]
        assert any("3 message(s) gave no data and were skipped" in w and NO_VALID_RANGE in w for w in lines)
        assert any(NO_UPPER_LIMIT in w for w in lines)


def _need_real() -> None:
    if not REAL.is_file():
        pytest.skip(f"shared real log not found at {REAL}")


def test_real_hokuyo_scans_decode_to_plausible_points() -> None:
    """The shared real log: 859 Hokuyo URG scans, 726 beams, 5.6 m range, stamped in base_link."""
    _need_real()
    with open_log(REAL) as log:
        clouds = [c for c in log.messages(topics=["/scan"]) if isinstance(c, PointCloud)]
        first = log.first_message("/scan")
        assert log.skipped == {}
    assert len(clouds) == 859
    assert {c.frame_id for c in clouds} == {"base_link"}
    assert {c.n_raw for c in clouds} == {726}
    r = np.concatenate([np.linalg.norm(c.points_xyz, axis=1) for c in clouds])
    assert r.min() >= float(first.range_min) - 1e-6 and r.max() <= float(first.range_max) + 1e-6
    assert 0.5 < float(np.median(r)) < 5.0  # an indoor room seen by a 5.6 m scanner
    valid = np.array([len(c.points_xyz) for c in clouds])
    assert valid.min() > 300 and valid.max() <= 726  # NaN beams (no return) are dropped
    assert all(np.all(c.points_xyz[:, 2] == 0) for c in clouds[:20])
    stamps = clouds[0].point_stamps_ns
    assert stamps is not None and np.all(np.diff(stamps) > 0)
    assert (stamps[-1] - clouds[0].stamp_ns) / 1e9 < float(first.scan_time)  # beams within one sweep
