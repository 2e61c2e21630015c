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


def test_twist_scale_with_track_width_reproduces_a_differential_drive_with_unequal_wheels() -> None:
    """Nominal odometry of a drive whose wheels differ: the twist_scale equivalent (docs/formats.md)
    with the turn drift gives the same motion as the true diff_drive, spins included."""
    r0, b0 = 0.24, 0.54
    r_l, r_r, b = 0.2425, 0.2406, 0.5436
    rng = np.random.default_rng(9)
    wheel = rng.normal(size=(40, 2)) * 0.05
    wheel[:10] = np.array([-0.05, 0.05])  # a spin in place
    fwd_nom = r0 * wheel.sum(axis=1) / 2
    dth_nom = r0 * (wheel[:, 1] - wheel[:, 0]) / b0
    nominal = np.column_stack([fwd_nom, np.zeros(len(wheel)), dth_nom])
    lin = (r_l + r_r) / 2 / r0
    omega = np.array([lin, lin * b0 / b, (r_r - r_l) / (r0 * b)])
    exact = OdometryIntegrator("diff_drive", [wheel]).integrate(np.array([r_l, r_r, b]))
    tied = OdometryIntegrator("twist_scale", [nominal], None, b0).integrate(omega)
    untied = OdometryIntegrator("twist_scale", [nominal]).integrate(omega)
    assert tied.theta[0] == pytest.approx(exact.theta[0], abs=1e-12)
    err_tied = np.linalg.norm(tied.t[0] - exact.t[0])
    err_untied = np.linalg.norm(untied.t[0] - exact.t[0])
    assert err_tied < 0.02 * err_untied  # left over: b / b0 = 1.007 in the drift term
    spin = OdometryIntegrator("twist_scale", [nominal[:10]], None, b0).integrate(omega)
    spin_exact = OdometryIntegrator("diff_drive", [wheel[:10]]).integrate(np.array([r_l, r_r, b]))
    assert np.linalg.norm(spin.t[0] - spin_exact.t[0]) < 1e-5 < np.linalg.norm(spin_exact.t[0])


def test_turn_drift_jacobian_matches_central_differences() -> None:
    rng = np.random.default_rng(10)
    increments = [rng.normal(size=(int(rng.integers(1, 20)), 3)) * 0.3 for _ in range(4)]
    integ = OdometryIntegrator("twist_scale", increments, None, 0.5)
    omega = np.array([1.01, 0.97, 0.05])
    pm, h = integ.integrate(omega), 1e-6
    d = np.array([0.0, 0.0, h])
    p, m = integ.integrate(omega + d), integ.integrate(omega - d)
    assert np.allclose(pm.dt[:, :, 2], (p.t - m.t) / (2 * h), atol=1e-7)
    assert np.abs(pm.dt[:, 0, 2]).max() > 0.0


def test_turn_transients_widen_only_the_heading_sigma_of_their_intervals() -> None:
    from calibtool.solver.odometry import PlanarMotion, interval_sigmas
    from calibtool.solver.settings import OdometryNoise

    motion = PlanarMotion(
        theta=np.array([0.1, 0.1]),
        t=np.array([[0.2, 0.0], [0.2, 0.0]]),
        dtheta=np.zeros((2, 3)),
        dt=np.zeros((2, 2, 3)),
    )
    noise = OdometryNoise()
    plain = interval_sigmas(motion, noise)
    np.testing.assert_array_equal(interval_sigmas(motion, noise, np.zeros(2)), plain)
    pulsed = interval_sigmas(motion, noise, np.array([0.0, 3.0]))
    np.testing.assert_array_equal(pulsed[0], plain[0])
    assert pulsed[1, 2] == pytest.approx(plain[1, 2] + noise.turn_transient_s * 3.0)
    assert pulsed[1, 0] == plain[1, 0]
    assert pulsed[1, 1] == pytest.approx(plain[1, 1] + 0.5 * 0.2 * noise.turn_transient_s * 3.0)
    off = interval_sigmas(motion, noise.model_copy(update={"turn_transient_s": 0.0}), np.array([0.0, 3.0]))
    np.testing.assert_array_equal(off, plain)
