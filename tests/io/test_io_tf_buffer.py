"""TfBuffer: chained lookups both ways, interpolation, static edges, and its errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calibtool.errors import TransformError
from calibtool.geometry import T_from_xyz_quat, inv_T
from calibtool.io import TfBuffer
from calibtool.model import TransformStamped

S = 1_000_000_000


def tf(
    stamp: int, parent: str, child: str, xyz: list[float], yaw: float, static: bool = False
) -> TransformStamped:
    q = Rotation.from_euler("z", yaw).as_quat()
    return TransformStamped(stamp, parent, child, np.array(xyz, float), q, static)


@pytest.fixture
def buffer() -> TfBuffer:
    buf = TfBuffer(tolerance_ns=S // 10)
    buf.add(tf(0, "base_link", "lidar", [0.2, 0.0, 0.5], 0.3, static=True))
    buf.add(tf(0, "base_link", "camera", [0.1, -0.1, 0.4], -0.2, static=True))
    for k in range(5):
        buf.add(tf(10 * S + k * S, "odom", "base_link", [k * 1.0, 0.0, 0.0], k * 0.1))
    buf.add(tf(0, "map", "odom", [5.0, 5.0, 0.0], 0.0, static=True))
    return buf


def test_chain_and_inverse(buffer: TfBuffer) -> None:
    t = 12 * S
    T_map_lidar = buffer.lookup("map", "lidar", t)
    T_map_odom = T_from_xyz_quat([5, 5, 0], [0, 0, 0, 1])
    T_odom_base = T_from_xyz_quat([2, 0, 0], Rotation.from_euler("z", 0.2).as_quat())
    T_base_lidar = T_from_xyz_quat([0.2, 0, 0.5], Rotation.from_euler("z", 0.3).as_quat())
    np.testing.assert_allclose(T_map_lidar, T_map_odom @ T_odom_base @ T_base_lidar, atol=1e-12)
    np.testing.assert_allclose(buffer.lookup("lidar", "map", t), inv_T(T_map_lidar), atol=1e-12)
    T_cam_lidar = buffer.lookup("camera", "lidar")
    np.testing.assert_allclose(
        buffer.lookup("base_link", "camera") @ T_cam_lidar, buffer.lookup("base_link", "lidar"), atol=1e-12
    )
    assert buffer.chain("lidar", "map") == ["lidar", "base_link", "odom", "map"]


def test_interpolation_is_linear_and_slerp(buffer: TfBuffer) -> None:
    T = buffer.lookup("odom", "base_link", 11 * S + S // 4)
    np.testing.assert_allclose(T[:3, 3], [1.25, 0, 0], atol=1e-12)
    yaw = Rotation.from_matrix(T[:3, :3]).as_euler("xyz")[2]
    assert yaw == pytest.approx(0.125, abs=1e-12)
    many = buffer.lookup_many("odom", "base_link", [10 * S, 11 * S + S // 4, 14 * S])
    np.testing.assert_allclose(many[1], T, atol=1e-12)
    np.testing.assert_allclose(many[:, 0, 3], [0, 1.25, 4], atol=1e-12)


def test_latest_common_time_when_no_stamp(buffer: TfBuffer) -> None:
    np.testing.assert_allclose(buffer.lookup("odom", "base_link")[:3, 3], [4, 0, 0])


def test_tolerance_holds_end_values(buffer: TfBuffer) -> None:
    T = buffer.lookup("odom", "base_link", 14 * S + S // 20)
    np.testing.assert_allclose(T[:3, 3], [4, 0, 0])
    assert buffer.can_transform("odom", "base_link", 10 * S - S // 20)


def test_out_of_range_says_covered_span(buffer: TfBuffer) -> None:
    with pytest.raises(TransformError, match=r"TF odom->base_link covers 10.000 to 14.000 s, not 15.000 s"):
        buffer.lookup("map", "lidar", 15 * S)
    assert not buffer.can_transform("map", "lidar", 9 * S)


def test_unknown_and_unconnected_frames(buffer: TfBuffer) -> None:
    with pytest.raises(
        TransformError, match=r"frame 'kinect' is not in TF; frames there: base_link, camera, "
    ):
        buffer.lookup("base_link", "kinect")
    buffer.add(tf(0, "kinect_link", "kinect_depth", [0, 0, 0], 0, static=True))
    with pytest.raises(
        TransformError,
        match=r"no TF chain between 'base_link' and 'kinect_depth'; .* "
        r"'kinect_depth' to \{kinect_depth, kinect_link\}",
    ):
        buffer.lookup("base_link", "kinect_depth")


def test_edges_frames_and_warnings(buffer: TfBuffer) -> None:
    edges = {(e.parent, e.child): e for e in buffer.edges()}
    assert edges[("odom", "base_link")].count == 5 and not edges[("odom", "base_link")].is_static
    assert (edges[("odom", "base_link")].start_ns, edges[("odom", "base_link")].end_ns) == (10 * S, 14 * S)
    assert edges[("base_link", "lidar")].is_static
    assert buffer.frames() == ["base_link", "camera", "lidar", "map", "odom"]
    assert buffer.warnings == []
    buffer.add(tf(0, "map", "lidar", [0, 0, 0], 0, static=True))
    assert buffer.warnings == [
        "TF frame lidar has several parents (base_link, map); lookups take the shortest chain"
    ]


def test_static_edge_uses_latest_value_and_duplicate_stamps() -> None:
    buf = TfBuffer()
    buf.add(tf(0, "a", "b", [1, 0, 0], 0, static=True))
    buf.add(tf(5, "a", "b", [2, 0, 0], 0, static=True))
    assert buf.lookup("a", "b", 0)[0, 3] == 2
    buf.add(tf(S, "a", "c", [1, 0, 0], 0))
    buf.add(tf(S, "a", "c", [3, 0, 0], 0))
    buf.add(tf(2 * S, "a", "c", [5, 0, 0], 0))
    assert buf.lookup("a", "c", S)[0, 3] == 3
    assert buf.lookup("a", "c", S + S // 2)[0, 3] == pytest.approx(4)
