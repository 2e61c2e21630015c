"""Small immutable records shared by every layer.

Arrays inside records are numpy arrays; shapes, units and frames are given per field. Time is
integer nanoseconds since the epoch of the log (as rosbags keeps it).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


class SensorType(str, enum.Enum):
    """Closed set of sensor kinds calibtool models.

    ``laser2d`` (a ``sensor_msgs/LaserScan`` planar scanner): ``solve`` calibrates its x, y and yaw
    (z, roll and pitch held at the guess, docs/observability.md).
    """

    LIDAR = "lidar"
    RGBD = "rgbd"
    LASER2D = "laser2d"


@dataclass(frozen=True)
class PointField:
    """One field of a PointCloud2 layout, as in the message."""

    name: str
    offset: int
    datatype: int
    count: int


@dataclass(frozen=True)
class PointCloud:
    """A decoded ``sensor_msgs/PointCloud2``, invalid (NaN / inf) points removed.

    points_xyz: (N, 3) float32, metres, sensor frame ``frame_id``.
    point_stamps_ns: (N,) int64 absolute per-point time, or None when the cloud has no time field.
    intensity: (N,) float32, or None.
    height, width: the message's organization (height 1 for unorganized clouds).
    n_raw: number of points in the message before invalid ones were dropped.
    """

    topic: str
    frame_id: str
    stamp_ns: int
    points_xyz: NDArray[np.float32]
    point_stamps_ns: NDArray[np.int64] | None
    intensity: NDArray[np.float32] | None
    height: int
    width: int
    n_raw: int
    fields: tuple[PointField, ...] = ()


@dataclass(frozen=True)
class Odometry:
    """A ``nav_msgs/Odometry`` message.

    position_xyz (3,) m and quat_xyzw (4,) of ``child_frame_id`` in ``frame_id``;
    linear_xyz (3,) m/s and angular_xyz (3,) rad/s twist in ``child_frame_id``;
    pose_cov / twist_cov (6, 6) in ROS order (x y z rotX rotY rotZ).
    """

    topic: str
    stamp_ns: int
    frame_id: str
    child_frame_id: str
    position_xyz: NDArray[np.float64]
    quat_xyzw: NDArray[np.float64]
    linear_xyz: NDArray[np.float64]
    angular_xyz: NDArray[np.float64]
    pose_cov: NDArray[np.float64]
    twist_cov: NDArray[np.float64]


@dataclass(frozen=True)
class JointState:
    """A ``sensor_msgs/JointState``: positions rad (or m), velocities, efforts, by joint name."""

    topic: str
    stamp_ns: int
    names: tuple[str, ...]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    effort: NDArray[np.float64]


@dataclass(frozen=True)
class Imu:
    """A ``sensor_msgs/Imu``: orientation quat_xyzw (4,), angular velocity rad/s (3,), accel m/s^2 (3,)."""

    topic: str
    stamp_ns: int
    frame_id: str
    quat_xyzw: NDArray[np.float64]
    angular_velocity_xyz: NDArray[np.float64]
    linear_acceleration_xyz: NDArray[np.float64]


@dataclass(frozen=True)
class TransformStamped:
    """One edge of the TF tree: ``T_parent_child`` at ``stamp_ns``."""

    stamp_ns: int
    parent_frame: str
    child_frame: str
    translation_m: NDArray[np.float64]
    quat_xyzw: NDArray[np.float64]
    is_static: bool


@dataclass(frozen=True)
class TopicInfo:
    """What a log holds on one topic (from indexes where the format has them)."""

    topic: str
    msgtype: str
    count: int
    start_ns: int | None = None
    end_ns: int | None = None
    extra: dict[str, object] = field(default_factory=dict)


@dataclass(frozen=True)
class Extrinsic:
    """A sensor's pose in the base frame: ``T_base_sensor`` (4, 4) maps sensor points into base.

    covariance: (6, 6) in ``x y z roll pitch yaw`` order, or None when not estimated.
    time_offset_s: the sensor's clock offset (it saw the world at odometry time ``stamp +
    time_offset_s``), None when not known.
    """

    sensor: str
    parent_frame: str
    frame_id: str
    T_base_sensor: NDArray[np.float64]
    covariance: NDArray[np.float64] | None = None
    time_offset_s: float | None = None


@dataclass(frozen=True)
class PlaneObs:
    """A plane fitted to one cloud, in the sensor frame.

    coeffs: (4,) ``[a, b, c, d]`` with unit normal ``(a, b, c)``; points satisfy ``a x + b y + c z + d = 0``
        (open3d ``segment_plane`` convention), signed so that ``d >= 0``: the sensor origin lies on the
        side the normal points to.
    covariance: (4, 4) covariance of ``coeffs`` from the inliers (rank 3: none along the normal's norm).
    centroid_xyz: (3,) metres, sensor frame, mean of the inliers.
    extent_m: (2,) spread of the inliers along two in-plane axes (metres, 2-sigma half widths).
    n_inliers: inlier count; rms_m: RMS point-to-plane distance of the inliers.
    """

    sensor: str
    stamp_ns: int
    coeffs: NDArray[np.float64]
    covariance: NDArray[np.float64]
    centroid_xyz: NDArray[np.float64]
    extent_m: NDArray[np.float64]
    n_inliers: int
    rms_m: float
    landmark: int = -1
