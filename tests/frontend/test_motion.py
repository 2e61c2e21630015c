"""Pose interpolation, relative motions, motion pairs and their gating."""

from __future__ import annotations

import numpy as np
import pytest

from calibtool.errors import FrontendError
from calibtool.frontend.motion import (
    gate_motion_pairs,
    make_motion_pairs,
    motion_disagreement,
    pair_indices,
    pose_interpolator,
    relative_motions,
    sensor_pose_function,
)
from calibtool.geometry import T_from_xyz_rpy, inv_T

from .synthetic import planar_pose, rich_planar_path, sensor_trajectory


def test_interpolator_checks_span_and_order() -> None:
    stamps = np.array([0, 10, 20], np.int64)
    poses = np.stack([planar_pose(0, 0, 0), planar_pose(1, 0, 0), planar_pose(2, 0, 0.5)])
    at = pose_interpolator(stamps, poses, "wheel odometry")
    assert np.allclose(at(np.array([5]))[0, :3, 3], [0.5, 0, 0])
    with pytest.raises(FrontendError, match="wheel odometry: query times"):
        at(np.array([25]))
    with pytest.raises(FrontendError, match="strictly increasing"):
        pose_interpolator(stamps[::-1], poses)
    with pytest.raises(FrontendError, match="as many stamps as poses"):
        pose_interpolator(stamps[:2], poses)
    X = T_from_xyz_rpy([0.3, 0, 0.5], [0, 0, 0.2])
    assert np.allclose(sensor_pose_function(at, X)(np.array([20]))[0], poses[2] @ X)


def test_relative_motions_match_matrix_algebra() -> None:
    rng = np.random.default_rng(0)
    Ti = np.stack([T_from_xyz_rpy(rng.normal(size=3), rng.normal(size=3)) for _ in range(4)])
    Tj = np.stack([T_from_xyz_rpy(rng.normal(size=3), rng.normal(size=3)) for _ in range(4)])
    assert np.allclose(relative_motions(Ti, Tj), [inv_T(a) @ b for a, b in zip(Ti, Tj, strict=True)])


def test_pair_indices_baseline_stride_and_gaps() -> None:
    stamps = np.arange(0, 5_000_000_000, 100_000_000, dtype=np.int64)  # 10 Hz, 5 s
    i, j = pair_indices(stamps, 1.5, 0.5)
    assert np.all(stamps[j] - stamps[i] == 1_500_000_000)
    assert np.all(np.diff(stamps[i]) == 500_000_000) and len(i) == 7
    gappy = np.r_[stamps[:10], stamps[30:]]  # a 2 s hole
    i, j = pair_indices(gappy, 1.0, 0.1)
    assert np.all(gappy[j] - gappy[i] <= 1_500_000_000)


def test_gate_flags_failed_sensor_motions() -> None:
    path = rich_planar_path()
    X = T_from_xyz_rpy([0.3, -0.1, 0.6], [0.02, -0.01, 0.3])
    Ts = sensor_trajectory(path, X)
    stamps = np.arange(len(path), dtype=np.int64) * 100_000_000
    pairs = make_motion_pairs(stamps, path, Ts, 1.0, 0.5)
    dt, dr = motion_disagreement(pairs, X)
    assert dt.max() < 1e-9 and dr.max() < 1e-6
    pairs.T_sensor_pairs[::5, :3, 3] += 0.3
    ok = gate_motion_pairs(pairs, X, 0.15, 0.07)
    assert not ok[::5].any() and ok.sum() == len(pairs) - len(ok[::5])
    with pytest.raises(FrontendError, match="equally many"):
        make_motion_pairs(stamps[:-1], path, Ts, 1.0, 0.5)
    assert len(pairs.subset(ok)) == ok.sum()


def test_turn_rate_excess_scores_pulses_not_monotone_ramps() -> None:
    from calibtool.frontend.motion import turn_rate_excess

    step_ns = 100_000_000
    t = np.arange(0, 31, dtype=np.int64) * step_ns
    ts = t / 1e9
    ramp = 0.5 * 0.2 * ts**2  # turn rate rising steadily at 0.2 rad/s^2
    pulse = np.where(ts >= 1.1, 0.15, 0.0)  # 1.5 rad/s for 0.1 s at 1.0 s
    spin = np.clip(ts - 1.0, 0, None) * 2.0  # starts turning at 2 rad/s, and keeps on

    def at(h):
        return lambda s: np.interp(s.astype(float), t.astype(float), h)

    starts, ends = np.array([0, 0, 0]), np.array([30, 30, 1]) * step_ns
    np.testing.assert_allclose(turn_rate_excess(starts[:1], ends[:1], at(ramp), 0.1), [0.0], atol=1e-9)
    np.testing.assert_allclose(turn_rate_excess(starts[:1], ends[:1], at(spin), 0.1), [0.0], atol=1e-9)
    np.testing.assert_allclose(turn_rate_excess(starts, ends, at(pulse), 0.1), [3.0, 3.0, 0.0], atol=1e-9)


def test_a_smooth_turn_within_the_acceleration_allowance_is_no_transient() -> None:
    from calibtool.frontend.motion import turn_rate_excess

    step_ns = 100_000_000
    t = np.arange(0, 31, dtype=np.int64) * step_ns
    ts = t / 1e9
    # a short spin: the rate ramps up at 1.5 rad/s^2 to 0.75 rad/s and straight back down
    rate = np.clip(0.75 - 1.5 * np.abs(ts - 1.5), 0, None)
    heading = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * 0.1)])
    pulse = np.where(ts >= 1.6, 0.15, 0.0)

    def at(h):
        return lambda s: np.interp(s.astype(float), t.astype(float), h)

    start, end = np.array([0]), np.array([30 * step_ns])
    assert turn_rate_excess(start, end, at(heading), 0.1)[0] > 1.0  # without the allowance: a transient
    assert turn_rate_excess(start, end, at(heading), 0.1, 3.0)[0] == pytest.approx(0.0, abs=1e-9)
    # a 0.1 s pulse of 1.5 rad/s still counts, less the allowance on its two edges
    assert turn_rate_excess(start, end, at(pulse), 0.1, 3.0)[0] == pytest.approx(2.4, abs=1e-9)
