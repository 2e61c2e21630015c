"""Transform helpers: conventions (REP-103, URDF rpy, xyzw quaternions) and round trips."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calibtool import geometry as g


def test_rpy_is_urdf_fixed_axis_order():
    r, p, y = 0.1, -0.2, 0.3
    T = g.T_from_xyz_rpy([0, 0, 0], [r, p, y])

    def rx(a):
        return Rotation.from_rotvec([a, 0, 0]).as_matrix()

    def ry(a):
        return Rotation.from_rotvec([0, a, 0]).as_matrix()

    def rz(a):
        return Rotation.from_rotvec([0, 0, a]).as_matrix()

    np.testing.assert_allclose(T[:3, :3], rz(y) @ ry(p) @ rx(r), atol=1e-12)


def test_round_trips_and_inverse():
    rng = np.random.default_rng(3)
    for _ in range(20):
        v = np.concatenate([rng.normal(size=3), rng.uniform(-1.0, 1.0, size=3)])
        T = g.T_from_vec6(v)
        np.testing.assert_allclose(g.vec6_from_T(T), v, atol=1e-12)
        t, q = g.xyz_quat_from_T(T)
        assert q[3] >= 0
        np.testing.assert_allclose(g.T_from_xyz_quat(t, q), T, atol=1e-12)
        np.testing.assert_allclose(g.inv_T(T) @ T, np.eye(4), atol=1e-12)


def test_transform_points_maps_sensor_into_base():
    T_base_sensor = g.T_from_xyz_rpy([1.0, 0.0, 0.5], [0.0, 0.0, np.pi / 2])
    p = g.transform_points(T_base_sensor, [[1.0, 0.0, 0.0]])
    np.testing.assert_allclose(p, [[1.0, 1.0, 0.5]], atol=1e-12)


def test_pose_error_and_interpolation():
    A = g.T_from_xyz_rpy([0, 0, 0], [0, 0, 0])
    B = g.T_from_xyz_rpy([2, 0, 0], [0, 0, 1.0])
    dt, dr = g.pose_error(B, A)
    assert dt == pytest.approx(2.0) and dr == pytest.approx(1.0)
    mid = g.interpolate_T(np.array([0, 10], np.int64), np.stack([A, B]), [5])[0]
    np.testing.assert_allclose(g.vec6_from_T(mid), [1, 0, 0, 0, 0, 0.5], atol=1e-12)


def test_bad_quaternion_is_refused():
    with pytest.raises(ValueError, match="non-zero"):
        g.T_from_xyz_quat([0, 0, 0], [0, 0, 0, 0])


def test_batch_transforms_from_quaternions_match_the_single_ones() -> None:
    rng = np.random.default_rng(3)
    t, q = rng.normal(size=(20, 3)), rng.normal(size=(20, 4)) * 3.0
    expected = np.stack([g.T_from_xyz_quat(a, b) for a, b in zip(t, q, strict=True)])
    np.testing.assert_allclose(g.Ts_from_xyz_quat(t, q), expected, atol=1e-12)
    q[7] = 0.0
    with pytest.raises(ValueError, match="quaternion 7 must be finite and non-zero"):
        g.Ts_from_xyz_quat(t, q)


def test_slerp_with_precomputed_quaternions_matches_rotvec_interpolation() -> None:
    rng = np.random.default_rng(4)
    stamps = np.arange(50, dtype=np.int64) * 1000
    R = Rotation.from_rotvec(rng.normal(size=(50, 3)))
    Ts = np.repeat(np.eye(4)[None], 50, axis=0)
    Ts[:, :3, :3], Ts[:, :3, 3] = R.as_matrix(), rng.normal(size=(50, 3))
    q = np.sort(rng.integers(0, 49_000, 200))
    lo = q // 1000
    alpha = (q - stamps[lo]) / 1000.0
    R0, R1 = R[lo], R[lo + 1]
    expected = (R0 * Rotation.from_rotvec((R0.inv() * R1).as_rotvec() * alpha[:, None])).as_matrix()
    for quats in (None, g.quats_wxyz_from_Ts(Ts)):
        out = g.interpolate_T(stamps, Ts, q, quats)
        np.testing.assert_allclose(out[:, :3, :3], expected, atol=1e-12)
        np.testing.assert_allclose(
            out[:, :3, 3], Ts[lo, :3, 3] + alpha[:, None] * (Ts[lo + 1, :3, 3] - Ts[lo, :3, 3])
        )


def test_wrap_angle_moves_by_whole_turns_into_half_a_turn_of_the_center() -> None:
    assert isinstance(g.wrap_angle_rad(3 * np.pi / 2), float)
    assert g.wrap_angle_rad(3 * np.pi / 2) == pytest.approx(-np.pi / 2)
    assert g.wrap_angle_rad(-0.1) == pytest.approx(-0.1)
    assert g.wrap_angle_rad(np.pi) == pytest.approx(-np.pi)  # the interval is [-pi, pi)
    angles = np.array([[-7.0, 0.5], [4.0, 3.1]])
    wrapped = g.wrap_angle_rad(angles)
    assert wrapped.shape == angles.shape
    assert np.all((wrapped >= -np.pi) & (wrapped < np.pi))
    np.testing.assert_allclose(np.cos(wrapped), np.cos(angles), atol=1e-12)
    np.testing.assert_allclose(np.sin(wrapped), np.sin(angles), atol=1e-12)
    near = g.wrap_angle_rad(np.array([-3.1, 3.0]), center_rad=3.1)
    np.testing.assert_allclose(near, [-3.1 + 2 * np.pi, 3.0])


def test_inverses_of_many_transforms_match_one_at_a_time() -> None:
    rng = np.random.default_rng(7)
    Ts = np.array([g.T_from_xyz_rpy(rng.normal(size=3), rng.uniform(-3, 3, size=3)) for _ in range(5)])
    inv = g.inv_Ts(Ts)
    for T, T_inv in zip(Ts, inv, strict=True):
        assert np.allclose(T_inv, g.inv_T(T), atol=1e-12)
        assert np.allclose(T_inv @ T, np.eye(4), atol=1e-12)
