"""Wheel odometry bias behaves as the diff_drive / twist_scale models of docs/formats.md say."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from calibtool.sim.engine import stream_rng
from calibtool.sim.loading import load_motion, load_robot
from calibtool.sim.motion import plan_trajectory
from calibtool.sim.odometry import WheelGeometry, simulate_odometry, twist_scale_equivalent


def _drive(left: float, right: float, track: float, noise: float = 0.002, ticks: int = 4096) -> Any:
    return load_robot(
        "jeeves",
        {
            "drive": {
                "bias": {"left_radius_frac": left, "right_radius_frac": right, "track_frac": track},
                "encoder": {"increment_noise_frac": noise, "ticks_per_rev": ticks},
            }
        },
    ).drive


def _traj(limits: dict[str, float], prim: dict[str, Any]) -> Any:
    return plan_trajectory(load_motion({"limits": limits, "primitives": [prim]}))


def test_straight_distance_ratio_matches_radius_error(limits: dict[str, float]) -> None:
    drive = _drive(0.02, 0.01, 0.0, noise=0.0005)  # heading noise ~0.3 mrad over the run
    tr = _traj(limits, {"straight": {"distance_m": 6.0}})
    od = simulate_odometry(tr, drive, stream_rng(1, "drive"))
    true = WheelGeometry.true(drive)
    r_nom = drive.wheel_radius_m
    # wheels turn d / r_L and d / r_R; the odometry multiplies by r_nom
    expected = 0.5 * r_nom * (1 / true.left_radius_m + 1 / true.right_radius_m)
    # path length (the odometry path curves, see below, so not the chord)
    ratio = float(np.sum(od.v_mps[1:] * np.diff(od.stamps_ns) * 1e-9)) / 6.0
    assert ratio == pytest.approx(expected, abs=3e-4)
    assert abs(ratio - 1) > 0.01  # the bias is there: 1.5 % short
    # unequal radii: the odometry sees a turn where the robot drove straight
    expected_yaw = r_nom * 6.0 * (1 / true.right_radius_m - 1 / true.left_radius_m) / drive.track_width_m
    assert od.yaw_rad[-1] == pytest.approx(expected_yaw, abs=2e-3)
    assert abs(expected_yaw) > 0.1


def test_spin_heading_ratio_matches_track_and_radius(limits: dict[str, float]) -> None:
    drive = _drive(0.01, 0.01, 0.03)
    angle = 2 * math.pi
    tr = _traj(limits, {"spin": {"angle_rad": angle}})
    od = simulate_odometry(tr, drive, stream_rng(2, "drive"))
    true = WheelGeometry.true(drive)
    nom = WheelGeometry.nominal(drive)
    lin, ang, curvature = twist_scale_equivalent(true, nom)
    assert lin == pytest.approx(1.01)
    assert ang == pytest.approx(1.01 / 1.03)
    assert curvature == 0.0  # equal radii do not curve a straight drive
    # dtheta_true = angular_scale * dtheta_odom (exact for equal radii)
    assert angle / od.yaw_rad[-1] == pytest.approx(ang, abs=5e-4)
    assert abs(od.yaw_rad[-1] - angle) > 0.1
    assert math.hypot(od.x_m[-1], od.y_m[-1]) < 1e-3  # equal radii: no spurious translation


def test_spin_with_unequal_radii_uses_the_harmonic_mean(limits: dict[str, float]) -> None:
    drive = _drive(0.03, -0.01, 0.0, noise=0.0)
    tr = _traj(limits, {"spin": {"angle_rad": 3.0}})
    od = simulate_odometry(tr, drive, stream_rng(3, "drive"))
    true = WheelGeometry.true(drive)
    r_nom, b = drive.wheel_radius_m, drive.track_width_m
    expected_odom = r_nom * (b / 2) * 3.0 * (1 / true.right_radius_m + 1 / true.left_radius_m) / b
    assert od.yaw_rad[-1] == pytest.approx(expected_odom, abs=2e-3)


def test_unbiased_noiseless_odometry_is_exact(limits: dict[str, float]) -> None:
    drive = _drive(0.0, 0.0, 0.0, noise=0.0, ticks=1 << 20)
    tr = _traj(limits, {"arc": {"radius_m": 1.0, "angle_rad": 1.5}})
    od = simulate_odometry(tr, drive, stream_rng(4, "drive"))
    true = tr.sample(od.stamps_ns)
    assert np.abs(od.x_m - true[:, 0]).max() < 1e-4
    assert np.abs(od.y_m - true[:, 1]).max() < 1e-4
    assert np.abs(od.yaw_rad - true[:, 2]).max() < 1e-4


def test_encoder_quantization_and_rate(limits: dict[str, float]) -> None:
    drive = _drive(0.0, 0.0, 0.0, noise=0.0, ticks=1000)
    tr = _traj(limits, {"straight": {"distance_m": 1.0}})
    od = simulate_odometry(tr, drive, stream_rng(5, "drive"))
    q = 2 * math.pi / 1000
    ticks = od.wheel_angle_rad / q
    assert np.allclose(ticks, np.round(ticks), atol=1e-6)
    assert np.all(np.diff(od.stamps_ns) == 20_000_000)  # 50 Hz
    # v in base_link is a whole number of ticks per period (both wheels alike here) ...
    step = q * drive.wheel_radius_m / 0.02
    assert np.allclose(od.v_mps / step, np.round(od.v_mps / step), atol=1e-6)
    # ... and averages to the cruise speed of 0.5 m/s (between 1 s and 2 s)
    assert np.mean(od.v_mps[51:100]) == pytest.approx(0.5, abs=0.005)


def test_increment_noise_accumulates(limits: dict[str, float]) -> None:
    tr = _traj(limits, {"straight": {"distance_m": 4.0}})
    finals = []
    for seed in range(5):
        od = simulate_odometry(tr, _drive(0, 0, 0, noise=0.01), stream_rng(seed, "drive"))
        finals.append(od.x_m[-1])
    spread = np.std(finals)
    assert 1e-4 < spread < 0.05


def test_unequal_radii_curve_a_straight_drive_as_the_curvature_bias_says():
    """Odometry of a truly straight drive turns by curvature_radpm per metre it reports."""
    drive = _drive(0.005, -0.003, 0.0, noise=0.0, ticks=1 << 20)
    motion = load_motion(
        {
            "limits": {"v_max_mps": 0.5, "w_max_radps": 1.0, "a_max_mps2": 0.5, "alpha_max_radps2": 1.0},
            "primitives": [{"straight": {"distance_m": 4.0}}],
        }
    )
    tr = plan_trajectory(motion, 50.0)
    od = simulate_odometry(tr, drive, stream_rng(3, "drive"))
    lin, ang, curvature = twist_scale_equivalent(WheelGeometry.true(drive), WheelGeometry.nominal(drive))
    # true heading change is 0 = ang * yaw_odom + curvature * distance_odom
    dist_odom = 4.0 / lin
    assert ang * od.yaw_rad[-1] + curvature * dist_odom == pytest.approx(0.0, abs=2e-5)
    assert abs(od.yaw_rad[-1]) > 0.03
