"""Keyframe selection by base motion."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calibtool.frontend.keyframes import select_keyframes, select_keyframes_per_sensor
from calibtool.frontend.motion import pose_interpolator
from calibtool.frontend.settings import KeyframeSettings

from .synthetic import planar_pose

SETTINGS = KeyframeSettings(min_translation_m=0.15, min_rotation_rad=0.1, max_interval_s=2.0)
FRAME_NS = 100_000_000
SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


def _odometry(poses: list[np.ndarray]):
    stamps = np.arange(len(poses), dtype=np.int64) * FRAME_NS
    return stamps, pose_interpolator(stamps, np.stack(poses))


def test_translation_rotation_and_time_triggers() -> None:
    straight = [planar_pose(0.06 * k, 0, 0) for k in range(10)]
    spin = [planar_pose(0.54, 0, 0.04 * k) for k in range(1, 11)]
    still = [spin[-1]] * 45
    stamps, at = _odometry(straight + spin + still)
    keys = select_keyframes(stamps, at, SETTINGS).tolist()
    # 0.18 m every 3 frames; then 0.12 rad every 3 frames; then every 2 s standing still
    assert keys[:4] == [0, 3, 6, 9]
    assert keys[4:7] == [12, 15, 18]
    assert keys[7:] == [38, 58]


def test_per_sensor_and_empty() -> None:
    stamps, at = _odometry([planar_pose(0.06 * k, 0, 0) for k in range(30)])
    out = select_keyframes_per_sensor({"lidar": stamps, "kinect": stamps[::2] + 1}, at, SETTINGS)
    assert out["lidar"].tolist()[:3] == [0, 3, 6]
    assert out["kinect"].tolist()[:3] == [0, 2, 4]  # 0.12 m per kinect frame: every other one
    assert select_keyframes(np.zeros(0, np.int64), at, SETTINGS).size == 0


def test_the_stream_accepts_exactly_the_selected_keyframes():
    from calibtool.frontend.keyframes import KeyframeStream

    rng = np.random.default_rng(3)
    stamps = np.cumsum(rng.integers(50_000_000, 150_000_000, 400)).astype(np.int64)
    t_s = stamps / 1e9
    T = np.tile(np.eye(4), (len(stamps), 1, 1))
    moving = (t_s % 20 < 12)[1:]  # stops now and then: the time limit decides there
    x = 0.2 * np.concatenate([[0.0], np.cumsum(np.diff(t_s) * moving)])
    yaw = 0.8 * np.sin(1.5 * x)
    T[:, 0, 0] = T[:, 1, 1] = np.cos(yaw)
    T[:, 1, 0], T[:, 0, 1] = np.sin(yaw), -np.sin(yaw)
    T[:, 0, 3] = x
    at = pose_interpolator(stamps, T)
    settings = KeyframeSettings(min_translation_m=0.15, min_rotation_rad=0.3, max_interval_s=2.0)
    stream = KeyframeStream(at, settings)
    accepted = np.flatnonzero([stream.accept(int(t)) for t in stamps])
    selected = select_keyframes(stamps, at, settings)
    assert 10 < len(selected) < len(stamps) // 2
    assert np.array_equal(accepted, selected)


def _pulsed_drive():
    """Straight at 0.2 m/s with odometry at 10 Hz, and a 0.1 s turn pulse of 1.5 rad/s at 3.2 s."""
    stamps = np.arange(0, 80, dtype=np.int64) * FRAME_NS
    t = stamps / 1e9
    yaw = np.where(t >= 3.3, 0.15, 0.0)
    T = np.tile(np.eye(4), (len(stamps), 1, 1))
    T[:, 0, 0] = T[:, 1, 1] = np.cos(yaw)
    T[:, 1, 0], T[:, 0, 1] = np.sin(yaw), -np.sin(yaw)
    T[:, 0, 3] = 0.2 * t
    return stamps, yaw, pose_interpolator(stamps, T)


def test_no_keyframe_within_the_window_of_a_turn_pulse() -> None:
    from calibtool.frontend.keyframes import KeyframeStream, steady_turning

    stamps, yaw, at = _pulsed_drive()

    def heading(s: np.ndarray) -> np.ndarray:
        return np.interp(s.astype(float), stamps.astype(float), yaw)

    steady = steady_turning(heading, 0.25, 0.1, 0.5)
    mask = steady(stamps)
    # the pulse (3.2 -> 3.3 s) is within the window of the clouds from 3.1 to 3.4 s, and of no other
    assert np.flatnonzero(~mask).tolist() == [31, 32, 33, 34]
    settings = KeyframeSettings(min_translation_m=0.15, min_rotation_rad=0.3, max_interval_s=2.0)
    plain = select_keyframes(stamps, at, settings).tolist()
    keys = select_keyframes(stamps, at, settings, steady).tolist()
    assert plain[:6] == [0, 8, 16, 24, 32, 40]  # without the mask a keyframe falls on the pulse
    assert keys[:6] == [0, 8, 16, 24, 35, 43]  # the first steady cloud after it takes its place
    stream = KeyframeStream(at, settings, steady)
    assert np.flatnonzero([stream.accept(int(s)) for s in stamps]).tolist() == keys


def test_a_transient_past_the_longest_gap_defers_the_keyframe_to_the_next_steady_cloud() -> None:
    stamps = np.arange(0, 40, dtype=np.int64) * FRAME_NS
    at = pose_interpolator(stamps, np.tile(np.eye(4), (len(stamps), 1, 1)))  # standing still
    settings = KeyframeSettings(min_translation_m=0.15, min_rotation_rad=0.3, max_interval_s=2.0)
    assert select_keyframes(stamps, at, settings).tolist() == [0, 20]
    blocked = np.zeros(len(stamps), bool)
    blocked[18:25] = True
    keys = select_keyframes(stamps, at, settings, lambda s: ~blocked[(s // FRAME_NS).astype(int)])
    assert keys.tolist() == [0, 25]


@pytest.mark.parametrize("name", ["jeeves_room_fig8", "jeeves_corridor", "jeeves_room_straight"])
def test_smooth_simulated_drives_have_no_turn_transient(name: str) -> None:
    """The samples' motion profiles (trapezoids within 1-1.5 rad/s^2) never trip the keyframe rule:
    the largest excess in any clock-offset window stays under the threshold."""
    from calibtool.config import config_from_dict
    from calibtool.frontend.motion import turn_rate_excess
    from calibtool.io import open_log
    from calibtool.pipeline.discover import discover
    from calibtool.pipeline.measure import load_wheel_odometry

    cfg = config_from_dict({})
    with open_log(SAMPLES / name) as log:
        odom = load_wheel_odometry(log, discover(log, cfg), cfg)
    half_ns = round((0.25 + 0.1) * 1e9)  # the default offset range, one step wider (steady_turning)
    t = np.arange(odom.stamps_ns[0] + half_ns, odom.stamps_ns[-1] - half_ns, 100_000_000, dtype=np.int64)
    excess = turn_rate_excess(t - half_ns, t + half_ns, odom.heading_at, 0.1)
    assert len(excess) > 100
    assert excess.max() < cfg.frontend.keyframes.max_turn_rate_excess_radps, excess.max()
