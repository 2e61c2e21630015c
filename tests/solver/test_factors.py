"""Custom factors: analytic Jacobians against central differences at random points, and conventions."""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np
import pytest

from calibtool.solver import factors as fac
from calibtool.solver.odometry import OdometryIntegrator
from calibtool.solver.problem import TimeShiftTable

from .jacobians import analytic_jacobians, assert_jacobians_match


def _random_pose(rng: np.random.Generator, scale: float = 1.0) -> gtsam.Pose3:
    return gtsam.Pose3.Expmap(scale * rng.normal(size=6))


def _random_plane(rng: np.random.Generator) -> gtsam.OrientedPlane3:
    return gtsam.OrientedPlane3(gtsam.Unit3(rng.normal(size=3)), float(rng.uniform(0.2, 5.0)))


def _values(rng: np.random.Generator) -> gtsam.Values:
    v = gtsam.Values()
    for k in range(3):
        v.insert(k, _random_pose(rng))
    v.insert(3, _random_plane(rng))
    v.insert(4, np.array([1.0, 1.0, 0.0]) + np.array([0.05, 0.05, 0.01]) * rng.normal(size=3))
    v.insert(5, np.array([0.1, 0.1, 0.4]) + 0.01 * rng.normal(size=3))
    return v


UNIT3 = gtsam.noiseModel.Unit.Create(3)
UNIT6 = gtsam.noiseModel.Unit.Create(6)


@pytest.mark.parametrize("seed", range(5))
def test_plane_factor_jacobians(seed: int) -> None:
    rng = np.random.default_rng(seed)
    v = _values(rng)
    fn = partial(fac.plane_error, _random_plane(rng))
    assert_jacobians_match(gtsam.CustomFactor(UNIT3, [0, 1, 3], fn), fn, v)


@pytest.mark.parametrize("seed", range(5))
def test_sensor_motion_factor_jacobians(seed: int) -> None:
    rng = np.random.default_rng(seed)
    v = _values(rng)
    fn = partial(fac.sensor_motion_error, _random_pose(rng, 0.5))
    assert_jacobians_match(gtsam.CustomFactor(UNIT6, [0, 1, 2], fn), fn, v)


@pytest.mark.parametrize("seed", range(5))
def test_odometry_factor_jacobians_twist_scale(seed: int) -> None:
    rng = np.random.default_rng(seed)
    v = _values(rng)
    inc = [rng.normal(size=(int(rng.integers(1, 8)), 3)) * [0.1, 0.02, 0.2] for _ in range(4)]
    integ = OdometryIntegrator("twist_scale", inc, None, 0.5 if seed % 2 else None)  # odd: with turn drift
    fn = partial(fac.odometry_error, integ, int(rng.integers(0, 4)))
    assert_jacobians_match(gtsam.CustomFactor(UNIT6, [0, 1, 4], fn), fn, v)


@pytest.mark.parametrize("seed", range(5))
def test_odometry_factor_jacobians_diff_drive(seed: int) -> None:
    rng = np.random.default_rng(seed)
    v = _values(rng)
    inc = [rng.normal(size=(int(rng.integers(1, 8)), 2)) for _ in range(3)]
    fn = partial(fac.odometry_error, OdometryIntegrator("diff_drive", inc), int(rng.integers(0, 3)))
    assert_jacobians_match(gtsam.CustomFactor(UNIT6, [0, 1, 5], fn), fn, v)


@pytest.mark.parametrize("seed", range(5))
def test_flat_floor_factor_jacobians(seed: int) -> None:
    rng = np.random.default_rng(seed)
    v = _values(rng)
    fn = partial(fac.flat_floor_error, float(rng.normal()))
    assert_jacobians_match(gtsam.CustomFactor(UNIT3, [2], fn), fn, v)


@pytest.mark.parametrize("seed", range(5))
def test_plane_prior_factor_jacobians(seed: int) -> None:
    rng = np.random.default_rng(seed)
    v = _values(rng)
    fn = partial(fac.plane_prior_error, _random_plane(rng))
    assert_jacobians_match(gtsam.CustomFactor(UNIT3, [3], fn), fn, v)


def test_jacobian_check_detects_a_wrong_jacobian() -> None:
    """The checker itself fails on a Jacobian with a flipped sign."""
    rng = np.random.default_rng(0)
    v = _values(rng)

    def wrong(this, values, H):  # type: ignore[no-untyped-def]
        err = fac.flat_floor_error(0.0, this, values, H)
        if H is not None:
            H[0] = -H[0]
        return err

    with pytest.raises(AssertionError):
        assert_jacobians_match(gtsam.CustomFactor(UNIT3, [2], wrong), wrong, v)


def test_oriented_plane_convention_matches_plane_obs() -> None:
    """gtsam's OrientedPlane3 is ``n . p + d = 0`` (PlaneObs' convention) and
    ``transform(T_world_frame)`` expresses a world plane in that frame."""
    rng = np.random.default_rng(3)
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    p_world = rng.normal(size=(5, 3))
    d = -float(n @ p_world[0])
    assert np.allclose(gtsam.OrientedPlane3(gtsam.Unit3(n), d).planeCoefficients(), np.append(n, d))
    T = _random_pose(rng)
    local = gtsam.OrientedPlane3(gtsam.Unit3(n), d).transform(T).planeCoefficients()
    p_local = T.transformTo(p_world[0])
    assert abs(local[:3] @ p_local + local[3]) < 1e-12


def test_plane_error_is_zero_at_truth_and_measures_distance_in_metres() -> None:
    rng = np.random.default_rng(4)
    x, phi = _random_pose(rng), _random_pose(rng, 0.3)
    world = gtsam.OrientedPlane3(gtsam.Unit3(np.array([0.0, 0.0, 1.0])), 0.5)
    measured = world.transform(x.compose(phi))
    v = gtsam.Values()
    v.insert(0, x)
    v.insert(1, phi)
    v.insert(3, world)
    fn = partial(fac.plane_error, measured)
    f = gtsam.CustomFactor(UNIT3, [0, 1, 3], fn)
    assert np.allclose(f.unwhitenedError(v), 0.0, atol=1e-12)
    shifted = gtsam.OrientedPlane3(measured.normal(), measured.distance() + 0.01)
    fn2 = partial(fac.plane_error, shifted)
    assert np.allclose(fn2(f, v, None), [0.0, 0.0, 0.01], atol=1e-12)


def test_sensor_motion_error_is_zero_for_the_conjugated_motion() -> None:
    rng = np.random.default_rng(5)
    xi, xj, phi = _random_pose(rng), _random_pose(rng), _random_pose(rng, 0.3)
    T_si_sj = phi.inverse().compose(xi.between(xj)).compose(phi)
    v = gtsam.Values()
    for k, p in enumerate((xi, xj, phi)):
        v.insert(k, p)
    fn = partial(fac.sensor_motion_error, T_si_sj)
    H = analytic_jacobians(gtsam.CustomFactor(UNIT6, [0, 1, 2], fn), fn, v)
    assert np.allclose(fn(gtsam.CustomFactor(UNIT6, [0, 1, 2], fn), v, None), 0.0, atol=1e-10)
    assert all(h.shape == (6, 6) for h in H)


def _shift_table(rng: np.random.Generator, n_poses: int = 4) -> TimeShiftTable:
    """Base motion around each keyframe for a random planar twist per keyframe (SE(2) exponential)."""
    grid = np.linspace(-0.2, 0.2, 101)
    motion = np.zeros((n_poses, len(grid), 3))
    for i in range(n_poses):
        v, w = rng.uniform(-0.8, 0.8), rng.uniform(-1.5, 1.5)
        th = w * grid
        small = np.abs(w) < 1e-9
        motion[i, :, 0] = np.where(small, v * grid, v * np.sin(th) / np.where(small, 1.0, w))
        motion[i, :, 1] = np.where(small, 0.0, v * (1 - np.cos(th)) / np.where(small, 1.0, w))
        motion[i, :, 2] = th
    return TimeShiftTable(grid, motion)


def _with_offset(v: gtsam.Values, rng: np.random.Generator) -> gtsam.Values:
    """``_values`` plus a clock offset at key 6 inside a grid cell (not on a node: the table is
    piecewise linear)."""
    tau = float(np.round(rng.uniform(-0.15, 0.15), 3) + 0.0013)
    v.insert(6, np.array([tau]))
    return v


@pytest.mark.parametrize("seed", range(5))
def test_shifted_plane_factor_jacobians(seed: int) -> None:
    rng = np.random.default_rng(seed)
    v = _with_offset(_values(rng), rng)
    fn = partial(fac.shifted_plane_error, _random_plane(rng), _shift_table(rng), 2)
    assert_jacobians_match(gtsam.CustomFactor(UNIT3, [0, 1, 3, 6], fn), fn, v)


@pytest.mark.parametrize("seed", range(5))
def test_shifted_motion_factor_jacobians(seed: int) -> None:
    rng = np.random.default_rng(seed)
    v = _with_offset(_values(rng), rng)
    fn = partial(fac.shifted_motion_error, _random_pose(rng, 0.5), _shift_table(rng), 1, 3)
    assert_jacobians_match(gtsam.CustomFactor(UNIT6, [0, 1, 2, 6], fn), fn, v)


def test_shifted_plane_error_is_the_plane_error_at_the_shifted_base_pose() -> None:
    rng = np.random.default_rng(3)
    v = _with_offset(_values(rng), rng)
    table = _shift_table(rng)
    plane = _random_plane(rng)
    tau = float(v.atVector(6)[0])
    (dx, dy, th), _ = table.at(2, tau)
    shifted_base = v.atPose3(0).compose(gtsam.Pose3(gtsam.Rot3.Rz(th), np.array([dx, dy, 0.0])))
    moved = gtsam.Values()
    moved.insert(0, shifted_base)
    moved.insert(1, v.atPose3(1))
    moved.insert(3, v.atOrientedPlane3(3))
    f_shift = gtsam.CustomFactor(UNIT3, [0, 1, 3, 6], partial(fac.shifted_plane_error, plane, table, 2))
    f_plain = gtsam.CustomFactor(UNIT3, [0, 1, 3], partial(fac.plane_error, plane))
    np.testing.assert_allclose(f_shift.unwhitenedError(v), f_plain.unwhitenedError(moved), atol=1e-12)
    assert np.linalg.norm(f_shift.unwhitenedError(v) - f_plain.unwhitenedError(v)) > 1e-4  # the shift matters


def test_time_shift_table_interpolates_and_clamps() -> None:
    grid = np.array([-0.1, 0.0, 0.1])
    motion = np.array([[[-0.05, 0.0, -0.1], [0.0, 0.0, 0.0], [0.05, 0.01, 0.1]]])
    table = TimeShiftTable(grid, motion)
    value, slope = table.at(0, 0.05)
    np.testing.assert_allclose(value, [0.025, 0.005, 0.05])
    np.testing.assert_allclose(slope, [0.5, 0.1, 1.0])
    np.testing.assert_allclose(table.at(0, 0.3)[0], motion[0, 2])  # beyond the grid: held at its end


def test_time_shift_table_at_many_agrees_with_at() -> None:
    rng = np.random.default_rng(7)
    table = TimeShiftTable(np.linspace(-0.2, 0.2, 201), rng.normal(size=(5, 201, 3)))
    rows, tau = rng.integers(0, 5, 50), rng.uniform(-0.3, 0.3, 50)  # some beyond the grid
    one_by_one = np.array([table.at(int(r), float(t))[0] for r, t in zip(rows, tau, strict=True)])
    np.testing.assert_allclose(table.at_many(rows, tau), one_by_one, atol=1e-12)


def test_time_shift_table_needs_an_even_grid() -> None:
    with pytest.raises(ValueError, match="evenly spaced"):
        TimeShiftTable(np.array([0.0, 0.1, 0.3]), np.zeros((1, 3, 3)))
