"""Deserialized rosbags messages -> calibtool records (``calibtool.model``).

Works the same for ROS 1 and ROS 2 messages: rosbags gives both the same attribute names
(``header.stamp.sec`` / ``nanosec``, ``frame_id``, ...). Frame names lose the leading slash ROS 1
tf allowed, so clouds, odometry and TF agree on names.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Union

import numpy as np
from numpy.typing import NDArray

from calibtool.io.laserscan import laserscan_from_msg
from calibtool.io.pointcloud2 import pointcloud_from_msg
from calibtool.io.source import normalize_frame
from calibtool.model import Imu, JointState, Odometry, PointCloud, TransformStamped

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
ODOMETRY = "nav_msgs/msg/Odometry"
JOINT_STATE = "sensor_msgs/msg/JointState"
IMU = "sensor_msgs/msg/Imu"
LASER_SCAN = "sensor_msgs/msg/LaserScan"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
LEGACY_TF_MESSAGE = "tf/msg/tfMessage"
TF_TYPES: tuple[str, ...] = (TF_MESSAGE, LEGACY_TF_MESSAGE)

#: What ``Log.messages`` yields: one record per message; a TF message gives a list of edges.
#: A LaserScan gives a ``PointCloud`` too (z = 0, in the scan frame).
Record = Union[PointCloud, Odometry, JointState, Imu, list[TransformStamped]]  # noqa: UP007


def header_stamp_ns(header: Any) -> int:
    """A ``std_msgs/Header`` stamp in integer ns."""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _vec3(v: Any) -> NDArray[np.float64]:
    return np.array([v.x, v.y, v.z], dtype=np.float64)


def _quat(q: Any) -> NDArray[np.float64]:
    return np.array([q.x, q.y, q.z, q.w], dtype=np.float64)


def _cov6(values: Any) -> NDArray[np.float64]:
    return np.asarray(values, dtype=np.float64).reshape(6, 6).copy()


def decode_pointcloud(msg: Any, topic: str, stamp_ns: int) -> PointCloud:
    """``sensor_msgs/PointCloud2`` -> ``PointCloud`` (see ``pointcloud2.py``)."""
    return pointcloud_from_msg(msg, topic, stamp_ns, normalize_frame(msg.header.frame_id))


def decode_laserscan(msg: Any, topic: str, stamp_ns: int) -> PointCloud:
    """``sensor_msgs/LaserScan`` -> ``PointCloud`` in the scan frame, z = 0 (see ``laserscan.py``).

    Raises ``ScanSkippedError`` for a scan that gives no point (the reader counts and skips it).
    """
    return laserscan_from_msg(msg, topic, stamp_ns, normalize_frame(msg.header.frame_id))


def decode_odometry(msg: Any, topic: str, stamp_ns: int) -> Odometry:
    """``nav_msgs/Odometry`` -> ``Odometry`` (pose of child_frame_id in frame_id, twist in child)."""
    pose, twist = msg.pose, msg.twist
    return Odometry(
        topic=topic,
        stamp_ns=stamp_ns,
        frame_id=normalize_frame(msg.header.frame_id),
        child_frame_id=normalize_frame(msg.child_frame_id),
        position_xyz=_vec3(pose.pose.position),
        quat_xyzw=_quat(pose.pose.orientation),
        linear_xyz=_vec3(twist.twist.linear),
        angular_xyz=_vec3(twist.twist.angular),
        pose_cov=_cov6(pose.covariance),
        twist_cov=_cov6(twist.covariance),
    )


def decode_joint_state(msg: Any, topic: str, stamp_ns: int) -> JointState:
    """``sensor_msgs/JointState`` -> ``JointState`` (arrays may be empty when not published)."""
    return JointState(
        topic=topic,
        stamp_ns=stamp_ns,
        names=tuple(str(n) for n in msg.name),
        position=np.asarray(msg.position, dtype=np.float64).copy(),
        velocity=np.asarray(msg.velocity, dtype=np.float64).copy(),
        effort=np.asarray(msg.effort, dtype=np.float64).copy(),
    )


def decode_imu(msg: Any, topic: str, stamp_ns: int) -> Imu:
    """``sensor_msgs/Imu`` -> ``Imu``."""
    return Imu(
        topic=topic,
        stamp_ns=stamp_ns,
        frame_id=normalize_frame(msg.header.frame_id),
        quat_xyzw=_quat(msg.orientation),
        angular_velocity_xyz=_vec3(msg.angular_velocity),
        linear_acceleration_xyz=_vec3(msg.linear_acceleration),
    )


def decode_tf(msg: Any, is_static: bool) -> list[TransformStamped]:
    """``tf2_msgs/TFMessage`` or legacy ``tf/tfMessage`` -> edges ``T_parent_child`` at their stamps."""
    return [
        TransformStamped(
            stamp_ns=header_stamp_ns(t.header),
            parent_frame=normalize_frame(t.header.frame_id),
            child_frame=normalize_frame(t.child_frame_id),
            translation_m=_vec3(t.transform.translation),
            quat_xyzw=_quat(t.transform.rotation),
            is_static=is_static,
        )
        for t in msg.transforms
    ]


#: Decoders of stamped messages: (message, topic, stamp_ns) -> record.
STAMPED_DECODERS: dict[str, Callable[[Any, str, int], Record]] = {
    POINTCLOUD2: decode_pointcloud,
    LASER_SCAN: decode_laserscan,
    ODOMETRY: decode_odometry,
    JOINT_STATE: decode_joint_state,
    IMU: decode_imu,
}

DECODED_TYPES: tuple[str, ...] = (*STAMPED_DECODERS, *TF_TYPES)


def is_static_tf_topic(topic: str) -> bool:
    """Whether a TF topic carries static transforms (``/tf_static``, also namespaced)."""
    return topic.rstrip("/").rsplit("/", 1)[-1] == "tf_static"
