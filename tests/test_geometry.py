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
