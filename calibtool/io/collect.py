"""Whole-topic collectors: one topic's small messages stacked into arrays, sorted by header stamp.

``load_tf_odometry`` builds the same ``OdometryTrack`` from the TF tree instead, for logs whose
wheel odometry is only published as ``odom -> base_link`` on ``/tf``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from calibtool.errors import LogError, TransformError
from calibtool.geometry import quats_wxyz_from_Ts
from calibtool.io.decode import IMU, JOINT_STATE, ODOMETRY, TF_TYPES, is_static_tf_topic
from calibtool.io.log import Log
from calibtool.io.tf_buffer import TfBuffer
from calibtool.model import Imu, JointState, Odometry


@dataclass(frozen=True)
class OdometryTrack:
    """``nav_msgs/Odometry`` of one topic (or TF odometry, ``load_tf_odometry``), sorted by stamp.

    stamps_ns (N,) int64; positions_xyz (N, 3) m and quats_xyzw (N, 4): pose of ``child_frame_id``
    in ``frame_id``; linear_xyz (N, 3) m/s and angular_xyz (N, 3) rad/s: twist in ``child_frame_id``.
    """

    topic: str
    frame_id: str
    child_frame_id: str
    stamps_ns: NDArray[np.int64]
    positions_xyz: NDArray[np.float64]
    quats_xyzw: NDArray[np.float64]
    linear_xyz: NDArray[np.float64]
    angular_xyz: NDArray[np.float64]


@dataclass(frozen=True)
class JointTrack:
    """``sensor_msgs/JointState`` of one topic, sorted by stamp.

    names (J,) in first-seen order; position (N, J) rad or m, velocity (N, J) rad/s or m/s; NaN where
    a message does not carry that joint (or that quantity).
    """

    topic: str
    names: tuple[str, ...]
    stamps_ns: NDArray[np.int64]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]


@dataclass(frozen=True)
class ImuTrack:
    """``sensor_msgs/Imu`` of one topic, sorted by stamp: quats_xyzw (N, 4), angular_velocity_xyz
    (N, 3) rad/s, linear_acceleration_xyz (N, 3) m/s^2, in ``frame_id``."""

    topic: str
    frame_id: str
    stamps_ns: NDArray[np.int64]
    quats_xyzw: NDArray[np.float64]
    angular_velocity_xyz: NDArray[np.float64]
    linear_acceleration_xyz: NDArray[np.float64]


def _require(log: Log, topic: str, msgtype: str) -> None:
    info = log.topics.get(topic)
    if info is None or info.msgtype != msgtype:
        found = f"it carries {info.msgtype}" if info else "it is not there"
        there = ", ".join(log.topics_of_type(msgtype)) or "none"
        raise LogError(f"expected {msgtype} on {topic}, but {found}; {msgtype} topics in the log: {there}")


def _stack(recs: list[Any], attr: str, width: int, order: NDArray[np.intp]) -> NDArray[np.float64]:
    """(N, width) float64 of one vector attribute of every record, in ``order``."""
    return np.array([getattr(r, attr) for r in recs], dtype=np.float64).reshape(-1, width)[order]


def _order(stamps: list[int]) -> NDArray[np.intp]:
    return np.argsort(np.asarray(stamps, dtype=np.int64), kind="stable")


def load_odometry(log: Log, topic: str) -> OdometryTrack:
    """Every ``nav_msgs/Odometry`` message of ``topic`` stacked (raises LogError for a wrong topic)."""
    _require(log, topic, ODOMETRY)
    recs = [r for r in log.messages(topics=[topic]) if isinstance(r, Odometry)]
    order = _order([r.stamp_ns for r in recs])

    return OdometryTrack(
        topic=topic,
        frame_id=recs[0].frame_id if recs else "",
        child_frame_id=recs[0].child_frame_id if recs else "",
        stamps_ns=np.array([r.stamp_ns for r in recs], dtype=np.int64)[order],
        positions_xyz=_stack(recs, "position_xyz", 3, order),
        quats_xyzw=_stack(recs, "quat_xyzw", 4, order),
        linear_xyz=_stack(recs, "linear_xyz", 3, order),
        angular_xyz=_stack(recs, "angular_xyz", 3, order),
    )


def load_joint_states(log: Log, topic: str) -> JointTrack:
    """Every ``sensor_msgs/JointState`` of ``topic`` as (N, J) arrays aligned by joint name."""
    _require(log, topic, JOINT_STATE)
    recs = [r for r in log.messages(topics=[topic]) if isinstance(r, JointState)]
    names: dict[str, int] = {}
    for r in recs:
        for n in r.names:
            names.setdefault(n, len(names))
    order = _order([r.stamp_ns for r in recs])
    position = np.full((len(recs), len(names)), np.nan)
    velocity = np.full((len(recs), len(names)), np.nan)
    for row, r in enumerate(recs):
        cols = [names[n] for n in r.names]
        if len(r.position) == len(cols):
            position[row, cols] = r.position
        if len(r.velocity) == len(cols):
            velocity[row, cols] = r.velocity
    return JointTrack(
        topic=topic,
        names=tuple(names),
        stamps_ns=np.array([r.stamp_ns for r in recs], dtype=np.int64)[order],
        position=position[order],
        velocity=velocity[order],
    )


def load_imu(log: Log, topic: str) -> ImuTrack:
    """Every ``sensor_msgs/Imu`` of ``topic`` stacked."""
    _require(log, topic, IMU)
    recs = [r for r in log.messages(topics=[topic]) if isinstance(r, Imu)]
    order = _order([r.stamp_ns for r in recs])

    return ImuTrack(
        topic=topic,
        frame_id=recs[0].frame_id if recs else "",
        stamps_ns=np.array([r.stamp_ns for r in recs], dtype=np.int64)[order],
        quats_xyzw=_stack(recs, "quat_xyzw", 4, order),
        angular_velocity_xyz=_stack(recs, "angular_velocity_xyz", 3, order),
        linear_acceleration_xyz=_stack(recs, "linear_acceleration_xyz", 3, order),
    )


def load_tf_odometry(log: Log, odom_frame: str, base_frame: str, tf: TfBuffer | None = None) -> OdometryTrack:
    """``T_odom_base`` from the TF tree: an OdometryTrack of ``base_frame`` in ``odom_frame``.

    The chain may pass through other frames (``odom -> base_footprint -> base_link``, the static
    part from ``/tf_static``); poses are sampled at the stamps of its ``/tf`` edges inside their
    common span. ``topic`` names the log's ``/tf`` topics. TF carries no twist: linear_xyz and
    angular_xyz are the mean twist, in ``base_frame``, between each pose and the next (the last
    repeats the one before). ``tf``: the log's buffer when already loaded. Raises LogError when the
    chain is missing, static or sampled fewer than twice.
    """
    tf = log.load_tf() if tf is None else tf
    where = ", ".join(map(str, log.paths))
    try:
        stamps = tf.dynamic_stamps(odom_frame, base_frame)
    except TransformError as err:
        raise LogError(
            f"no TF odometry {odom_frame} -> {base_frame} in {where}: {err}; record the odometry topic, "
            "or set robot.odom_frame / robot.base_frame"
        ) from err
    if len(stamps) < 2:
        raise LogError(
            f"TF odometry {odom_frame} -> {base_frame} in {where} has {len(stamps)} stamp(s) on /tf; need "
            ">= 2 (a moving odom -> base chain), or record the odometry topic"
        )
    T = tf.lookup_many(odom_frame, base_frame, stamps)
    dt_s = np.diff(stamps).astype(np.float64) / 1e9
    steps = np.linalg.inv(T[:-1]) @ T[1:]  # T_base(k)_base(k+1)
    linear = steps[:, :3, 3] / dt_s[:, None]
    angular = Rotation.from_matrix(steps[:, :3, :3]).as_rotvec() / dt_s[:, None]
    q_wxyz = quats_wxyz_from_Ts(T)
    topics = [t for t in log.topics_of_type(TF_TYPES[0]) if not is_static_tf_topic(t)]
    return OdometryTrack(
        topic=", ".join(topics) or "/tf",
        frame_id=odom_frame,
        child_frame_id=base_frame,
        stamps_ns=stamps.astype(np.int64),
        positions_xyz=T[:, :3, 3].copy(),
        quats_xyzw=q_wxyz[:, [1, 2, 3, 0]],
        linear_xyz=np.vstack([linear, linear[-1:]]),
        angular_xyz=np.vstack([angular, angular[-1:]]),
    )
