"""Bias-corrected odometry integration against the definitions of docs/formats.md."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from calibtool.solver.odometry import OdometryIntegrator, corrected_twists, planar_motion_matrix


def _one(model: str, steps: list[list[float]], omega: list[float]) -> tuple[float, np.ndarray]:
    pm = OdometryIntegrator(model, [np.array(steps, float)]).integrate(np.array(omega, float))
    return float(pm.theta[0]), pm.t[0]


def test_twist_scale_scales_translation_and_heading_separately() -> None:
    theta, t = _one("twist_scale", [[0.1, 0.0, 0.0]] * 5, [1.02, 0.5, 0.0])
    assert theta == 0.0
    assert np.allclose(t, [0.51, 0.0])
    theta, t = _one("twist_scale", [[0.0, 0.0, 0.1]] * 5, [3.0, 0.9, 0.0])
    assert theta == pytest.approx(0.45)
    assert np.allclose(t, 0.0)


def test_diff_drive_forward_and_heading_follow_the_wheel_formulas() -> None:
    r_l, r_r, track = 0.1, 0.11, 0.4
    dphi_l, dphi_r = 0.7, 0.9
    fwd = (r_l * dphi_l + r_r * dphi_r) / 2
    dth = (r_r * dphi_r - r_l * dphi_l) / track
    theta, t = _one("diff_drive", [[dphi_l, dphi_r]], [r_l, r_r, track])
    assert theta == pytest.approx(dth)
    expected = gtsam.Pose2.Expmap(np.array([fwd, 0.0, dth]))
    assert np.allclose(t, [expected.x(), expected.y()])
    theta, t = _one("diff_drive", [[-1.0, 1.0]], [0.1, 0.1, 0.4])
    assert theta == pytest.approx(0.5)
    assert np.allclose(t, 0.0)
    theta, t = _one("diff_drive", [[2.0, 2.0]] * 3, [0.1, 0.1, 0.4])
    assert theta == 0.0 and np.allclose(t, [0.6, 0.0])


@pytest.mark.parametrize("model", ["twist_scale", "diff_drive"])
def test_integration_equals_composition_of_se2_exponentials(model: str) -> None:
    rng = np.random.default_rng(7)
    n_in, omega = (
        (3, np.array([1.03, 0.96, 0.01])) if model == "twist_scale" else (2, np.array([0.1, 0.104, 0.41]))
    )
    increments = [rng.normal(size=(int(rng.integers(1, 30)), n_in)) * 0.2 for _ in range(6)]
    pm = OdometryIntegrator(model, increments).integrate(omega)
    for k, inc in enumerate(increments):
        xi, _ = corrected_twists(model, inc, omega)
        pose = gtsam.Pose2()
        for step in xi:
            pose = pose.compose(gtsam.Pose2.Expmap(step))
        assert pm.theta[k] == pytest.approx(np.sum(xi[:, 2]))
        assert np.allclose(pm.t[k], [pose.x(), pose.y()], atol=1e-12)
        lifted = planar_motion_matrix(pm.theta[k], pm.t[k])
        assert np.allclose(lifted[:2, :2], pose.rotation().matrix())


@pytest.mark.parametrize("model", ["twist_scale", "diff_drive"])
def test_bias_jacobian_matches_central_differences(model: str) -> None:
    rng = np.random.default_rng(8)
    n_in, omega = (
        (3, np.array([1.03, 0.96, 0.01])) if model == "twist_scale" else (2, np.array([0.1, 0.104, 0.41]))
    )
    increments = [rng.normal(size=(int(rng.integers(1, 30)), n_in)) * 0.3 for _ in range(5)]
    increments[0][:, -1] = 0.0  # straight sub-steps exercise the small-angle series
    integ = OdometryIntegrator(model, increments)
    pm = integ.integrate(omega)
    h = 1e-6
    for j in range(len(omega)):
        d = np.zeros(len(omega))
        d[j] = h
        p, m = integ.integrate(omega + d), integ.integrate(omega - d)
        assert np.allclose(pm.dtheta[:, j], (p.theta - m.theta) / (2 * h), atol=1e-7)
        assert np.allclose(pm.dt[:, :, j], (p.t - m.t) / (2 * h), atol=1e-7)


def test_integration_is_cached_per_bias_value() -> None:
    integ = OdometryIntegrator("twist_scale", [np.array([[0.1, 0.0, 0.1]])])
    a = integ.integrate(np.array([1.0, 1.0, 0.0]))
    assert integ.integrate(np.array([1.0, 1.0, 0.0])) is a
    b = integ.integrate(np.array([1.1, 1.0, 0.0]))
    assert b is not a and b.t[0, 0] > a.t[0, 0]
