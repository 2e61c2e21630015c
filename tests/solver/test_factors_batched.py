"""The batched numpy Jacobians of the factors (the planner's predicted information) agree with the
error functions' own gtsam chain rules on random inputs, to 1e-9."""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np
import pytest

from calibtool.geometry import inv_Ts
from calibtool.solver import factors as fac
from calibtool.solver.odometry import OdometryIntegrator

from .jacobians import analytic_jacobians
from .test_factors import _random_plane, _random_pose, _shift_table

UNIT3 = gtsam.noiseModel.Unit.Create(3)
UNIT6 = gtsam.noiseModel.Unit.Create(6)
TOL = 1e-9


def _close(a: np.ndarray, b: np.ndarray) -> None:
    np.testing.assert_allclose(a, b, rtol=0.0, atol=TOL * max(1.0, float(np.abs(b).max())))


def test_unit3_basis_and_adjoint_are_gtsams() -> None:
    rng = np.random.default_rng(0)
    n = rng.normal(size=(40, 3))
    n[:6] = [[1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, -1], [1, 1, 0], [0.5, 0.5, 0.5]]  # ties of the axis pick
    B = fac.unit3_basis(n)
    for k in range(len(n)):
        _close(B[k], gtsam.Unit3(n[k]).basis())
    poses = [_random_pose(rng) for _ in range(10)]
    A = fac.pose_adjoint(np.array([p.matrix() for p in poses]))
    inv = inv_Ts(np.array([p.matrix() for p in poses]))
    for k, p in enumerate(poses):
        _close(A[k], p.AdjointMap())
        _close(inv[k], p.inverse().matrix())


@pytest.mark.parametrize("seed", range(5))
def test_batched_plane_jacobians_are_the_plane_factors(seed: int) -> None:
    """Away from zero error too: ``errorVector``'s Jacobian is ``B_measured^T B_predicted``."""
    rng = np.random.default_rng(seed)
    table = _shift_table(rng)
    rows, tau = np.arange(4), float(rng.uniform(-0.15, 0.15))
    xs = [_random_pose(rng) for _ in rows]
    phi, lm = _random_pose(rng, 0.3), _random_plane(rng)
    measured = [_random_plane(rng) for _ in rows]
    D, xi = fac.shift_poses(table, rows, tau)
    J_x, J_tau = fac.sensor_pose_jacobians(phi.matrix(), D, xi)
    T = np.array([x.matrix() for x in xs])
    S = T @ D @ phi.matrix()
    J_T, J_l = fac.plane_error_jacobians(
        np.array([m.planeCoefficients() for m in measured]), np.tile(lm.planeCoefficients(), (4, 1)), S
    )
    for k in rows:
        v = gtsam.Values()
        v.insert(0, xs[k])
        v.insert(1, phi)
        v.insert(2, lm)
        v.insert(3, np.array([tau]))
        fn = partial(fac.shifted_plane_error, measured[k], table, int(k))
        H = analytic_jacobians(gtsam.CustomFactor(UNIT3, [0, 1, 2, 3], fn), fn, v)
        _close(J_T[k] @ J_x[k], H[0])
        _close(J_T[k], H[1])
        _close(J_l[k], H[2])
        _close((J_T[k] @ J_tau[k])[:, None], H[3])
        fn0 = partial(fac.plane_error, measured[k])  # no clock offset: S = x phi
        H0 = analytic_jacobians(gtsam.CustomFactor(UNIT3, [0, 1, 2], fn0), fn0, v)
        J_T0, J_l0 = fac.plane_error_jacobians(
            measured[k].planeCoefficients()[None], lm.planeCoefficients()[None], (T[k] @ phi.matrix())[None]
        )
        J_x0, _ = fac.sensor_pose_jacobians(phi.matrix(), np.eye(4)[None], np.zeros((1, 6)))
        _close(J_T0[0] @ J_x0[0], H0[0])
        _close(J_T0[0], H0[1])
        _close(J_l0[0], H0[2])


def test_shift_poses_are_the_tables_shifts() -> None:
    rng = np.random.default_rng(3)
    table = _shift_table(rng, 6)
    for tau in (-0.3, -0.0731, 0.0, 0.1013, 0.25):  # beyond the grid at both ends too
        D, xi = fac.shift_poses(table, np.arange(6), tau)
        for i in range(6):
            delta, xi_one = fac._shift(table, i, tau)
            _close(D[i], delta.matrix())
            assert xi_one is not None
            _close(xi[i], xi_one[:, 0])


@pytest.mark.parametrize("seed", range(5))
def test_batched_motion_jacobians_are_the_motion_factors_at_the_prediction(seed: int) -> None:
    rng = np.random.default_rng(seed)
    table = _shift_table(rng)
    tau = float(rng.uniform(-0.15, 0.15))
    xi_, xj_, phi = _random_pose(rng), _random_pose(rng), _random_pose(rng, 0.3)
    rows = np.array([0, 2])
    D, xi = fac.shift_poses(table, rows, tau)
    J_x, J_tau = fac.sensor_pose_jacobians(phi.matrix(), D, xi)
    S = np.array([xi_.matrix(), xj_.matrix()]) @ D @ phi.matrix()
    G = fac.between_jacobian_at_prediction(S[:1], S[1:])[0]
    v = gtsam.Values()
    for k, p in enumerate((xi_, xj_, phi)):
        v.insert(k, p)
    v.insert(3, np.array([tau]))
    measured = gtsam.Pose3(np.linalg.inv(S[0]) @ S[1])  # zero error
    fn = partial(fac.shifted_motion_error, measured, table, 0, 2)
    H = analytic_jacobians(gtsam.CustomFactor(UNIT6, [0, 1, 2, 3], fn), fn, v)
    _close(G @ J_x[0], H[0])
    _close(J_x[1], H[1])
    _close(G + np.eye(6), H[2])
    _close((G @ J_tau[0] + J_tau[1])[:, None], H[3])
    # without a clock offset: S = x phi
    S0 = np.array([xi_.matrix(), xj_.matrix()]) @ phi.matrix()
    G0 = fac.between_jacobian_at_prediction(S0[:1], S0[1:])[0]
    J_x0, _ = fac.sensor_pose_jacobians(phi.matrix(), np.eye(4)[None], np.zeros((1, 6)))
    fn0 = partial(fac.sensor_motion_error, gtsam.Pose3(np.linalg.inv(S0[0]) @ S0[1]))
    H0 = analytic_jacobians(gtsam.CustomFactor(UNIT6, [0, 1, 2], fn0), fn0, v)
    _close(G0 @ J_x0[0], H0[0])
    _close(J_x0[0], H0[1])
    _close(G0 + np.eye(6), H0[2])


def test_flat_floor_and_odometry_jacobians_are_the_factors() -> None:
    rng = np.random.default_rng(11)
    poses = [_random_pose(rng, 0.4) for _ in range(5)]
    J = fac.flat_floor_jacobians(np.array([p.matrix() for p in poses]))
    inc = [rng.normal(size=(3, 3)) * [0.1, 0.02, 0.2] for _ in range(4)]
    integ = OdometryIntegrator("twist_scale", inc, None, None)
    omega = np.array([1.01, 0.98, 0.002])
    err, Ha, Hb, Ho = fac.odometry_errors_and_jacobians(integ, np.array([p.matrix() for p in poses]), omega)
    for k, p in enumerate(poses):
        v = gtsam.Values()
        v.insert(0, p)
        fn = partial(fac.flat_floor_error, 0.3)
        _close(J[k], analytic_jacobians(gtsam.CustomFactor(UNIT3, [0], fn), fn, v)[0])
    for i in range(4):
        v = gtsam.Values()
        v.insert(0, poses[i])
        v.insert(1, poses[i + 1])
        v.insert(2, omega)
        fn = partial(fac.odometry_error, integ, i)
        H = analytic_jacobians(gtsam.CustomFactor(UNIT6, [0, 1, 2], fn), fn, v)
        _close(err[i], fn(gtsam.CustomFactor(UNIT6, [0, 1, 2], fn), v, None))
        for a, b in zip((Ha[i], Hb[i], Ho[i]), H, strict=True):
            _close(a, b)
