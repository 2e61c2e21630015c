"""The raw wheel odometry integrated again with a solved bias (a LiDAR measured again deskews its
sweeps with it: ``WheelOdometry.corrected``)."""

import numpy as np
import pytest

from calibtool.pipeline.measure import OdometryCorrection, WheelOdometry
from calibtool.planning.predict import planar_poses


def _arc(v_mps: float, w_radps: float, seconds: float, rate_hz: float = 50.0) -> WheelOdometry:
    """Odometry of a constant arc from (1, 2) m heading 0.3 rad, sampled at ``rate_hz``."""
    t = np.arange(0.0, seconds + 1e-9, 1.0 / rate_hz)
    th = 0.3 + w_radps * t
    if abs(w_radps) > 1e-12:
        x = 1.0 + v_mps / w_radps * (np.sin(th) - np.sin(0.3))
        y = 2.0 - v_mps / w_radps * (np.cos(th) - np.cos(0.3))
    else:
        x, y = 1.0 + v_mps * t * np.cos(0.3), 2.0 + v_mps * t * np.sin(0.3)
    return WheelOdometry((t * 1e9).astype(np.int64), planar_poses(x, y, th), None)


def _heading(T: np.ndarray) -> np.ndarray:
    return np.unwrap(np.arctan2(T[:, 1, 0], T[:, 0, 0]))


def test_no_bias_gives_the_raw_poses_back():
    odom = _arc(0.5, 0.8, 4.0)
    same = odom.corrected(OdometryCorrection("twist_scale", (1.0, 1.0, 0.0)))
    assert np.array_equal(same.stamps_ns, odom.stamps_ns)
    assert np.allclose(same.T_odom_base, odom.T_odom_base, atol=1e-9)


def test_the_scales_and_the_curvature_act_as_the_solver_integrates_them():
    odom = _arc(0.5, 0.8, 4.0)  # 2 m driven, 3.2 rad turned
    c = odom.corrected(OdometryCorrection("twist_scale", (1.02, 0.99, 0.01)))
    turned = _heading(c.T_odom_base) - 0.3
    # heading: the angular scale on the turn, plus the curvature per metre driven
    assert turned[-1] == pytest.approx(0.99 * 3.2 + 0.01 * 2.0, abs=1e-9)
    # the path's length takes the linear scale
    xy = c.T_odom_base[:, :2, 3]
    assert np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)) == pytest.approx(1.02 * 2.0, rel=1e-4)
    assert np.allclose(c.T_odom_base[0], odom.T_odom_base[0])


def test_a_straight_drive_curves_with_the_curvature_bias():
    odom = _arc(0.5, 0.0, 2.0)  # 1 m straight
    c = odom.corrected(OdometryCorrection("twist_scale", (1.0, 1.0, 0.02)))
    assert _heading(c.T_odom_base)[-1] - 0.3 == pytest.approx(0.02, abs=1e-9)


def test_without_wheel_angles_the_diff_drive_model_leaves_the_odometry_as_it_is():
    odom = _arc(0.5, 0.8, 1.0)
    assert odom.corrected(OdometryCorrection("diff_drive", (0.1, 0.1, 0.5))) is odom
