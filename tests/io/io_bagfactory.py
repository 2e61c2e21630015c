"""Synthetic logs for reader tests, written with rosbags' own writers.

Messages are built as rosbags message objects of a given typestore (ROS 1 Noetic or ROS 2
Humble), then written by ``rosbags.rosbag1.Writer`` or ``rosbags.rosbag2.Writer``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

PC2 = "sensor_msgs/msg/PointCloud2"
ODOM = "nav_msgs/msg/Odometry"
JOINTS = "sensor_msgs/msg/JointState"
IMU = "sensor_msgs/msg/Imu"
SCAN = "sensor_msgs/msg/LaserScan"
TF2 = "tf2_msgs/msg/TFMessage"
LEGACY_TF = "tf/msg/tfMessage"
STRING = "std_msgs/msg/String"

NUMPY_TO_DATATYPE = {"i1": 1, "u1": 2, "i2": 3, "u2": 4, "i4": 5, "u4": 6, "f4": 7, "f8": 8}

# PointCloud2 point layouts of real drivers and corner cases, shared by the reader tests
CLOUD_LAYOUTS: dict[str, np.dtype] = {
    "velodyne_32b_time_f32": np.dtype(
        {
            "names": ["x", "y", "z", "intensity", "ring", "time"],
            "formats": ["<f4", "<f4", "<f4", "<f4", "<u2", "<f4"],
            "offsets": [0, 4, 8, 16, 20, 24],
            "itemsize": 32,
        }
    ),
    "ouster_t_u32_ns": np.dtype(
        {
            "names": ["x", "y", "z", "intensity", "t", "reflectivity", "ring", "range"],
            "formats": ["<f4", "<f4", "<f4", "<f4", "<u4", "<u2", "<u2", "<u4"],
            "offsets": [0, 4, 8, 16, 20, 24, 26, 32],
            "itemsize": 48,
        }
    ),
    "sec_nsec_u32_laser_id": np.dtype(
        {
            "names": ["x", "y", "z", "intensity", "time_sec", "time_nsec", "laser_id"],
            "formats": ["<f4", "<f4", "<f4", "u1", "<u4", "<u4", "<u2"],
            "offsets": [0, 4, 8, 12, 16, 20, 24],
            "itemsize": 32,
        }
    ),
    "rgb_15b_unaligned": np.dtype(
        {
            "names": ["x", "y", "z", "r", "g", "b"],
            "formats": ["<f4", "<f4", "<f4", "u1", "u1", "u1"],
            "offsets": [0, 4, 8, 12, 13, 14],
            "itemsize": 15,
        }
    ),
    "f64_xyz_abs_timestamp_s": np.dtype(
        {
            "names": ["x", "y", "z", "timestamp", "intensity"],
            "formats": ["<f8", "<f8", "<f8", "<f8", "<u2"],
            "offsets": [0, 8, 16, 24, 32],
            "itemsize": 40,
        }
    ),
    "bigendian_offset_time": np.dtype(
        {
            "names": ["x", "y", "z", "intensity", "offset_time"],
            "formats": [">f4", ">f4", ">f4", ">f4", ">u4"],
            "offsets": [0, 4, 8, 12, 16],
            "itemsize": 20,
        }
    ),
}


@dataclass(frozen=True)
class Msg:
    """One message to write: topic, type, log time ns, rosbags message object."""

    topic: str
    msgtype: str
    stamp_ns: int
    msg: Any


def store(ros: int) -> Typestore:
    """The typestore messages are built with: ROS 1 Noetic (+ TF types) or ROS 2 Humble."""
    if ros == 2:
        return get_typestore(Stores.ROS2_HUMBLE)
    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF2))
    ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", LEGACY_TF))
    return ts


def _time(ts: Typestore, stamp_ns: int) -> Any:
    return ts.types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)


def header(ts: Typestore, stamp_ns: int, frame_id: str) -> Any:
    """A std_msgs/Header (with seq for ROS 1)."""
    H = ts.types["std_msgs/msg/Header"]
    if "seq" in H.__dataclass_fields__:
        return H(seq=0, stamp=_time(ts, stamp_ns), frame_id=frame_id)
    return H(stamp=_time(ts, stamp_ns), frame_id=frame_id)


def vec3(ts: Typestore, v: Sequence[float]) -> Any:
    return ts.types["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def quat(ts: Typestore, q: Sequence[float]) -> Any:
    return ts.types["geometry_msgs/msg/Quaternion"](
        x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])
    )


def fields_of(dtype: np.dtype) -> list[tuple[str, int, int, int]]:
    """(name, offset, datatype, count) of a structured dtype's fields."""
    out = []
    for name in dtype.names or ():
        sub, offset = dtype.fields[name][:2]
        base = sub.base if sub.shape else sub
        count = int(np.prod(sub.shape)) if sub.shape else 1
        out.append((name, offset, NUMPY_TO_DATATYPE[base.str[1:]], count))
    return out


def pointcloud2(
    ts: Typestore,
    stamp_ns: int,
    frame_id: str,
    points: np.ndarray,
    *,
    height: int = 1,
    row_padding: int = 0,
    fields: list[tuple[str, int, int, int]] | None = None,
    data: bytes | None = None,
    is_dense: bool = True,
    point_step: int | None = None,
) -> Any:
    """A PointCloud2 from a structured array (its dtype gives fields, offsets and point_step)."""
    PF = ts.types["sensor_msgs/msg/PointField"]
    step = point_step if point_step is not None else points.dtype.itemsize
    width = points.size // height
    if data is None:
        rows = points.reshape(height, width)
        data = b"".join(r.tobytes() + b"\xab" * row_padding for r in rows)
    big = points.dtype.names is not None and points.dtype[points.dtype.names[0]].byteorder == ">"
    return ts.types[PC2](
        header=header(ts, stamp_ns, frame_id),
        height=height,
        width=width,
        fields=[
            PF(name=n, offset=o, datatype=d, count=c) for n, o, d, c in (fields or fields_of(points.dtype))
        ],
        is_bigendian=big,
        point_step=step,
        row_step=width * step + row_padding,
        data=np.frombuffer(data, dtype=np.uint8),
        is_dense=is_dense,
    )


def odometry(
    ts: Typestore,
    stamp_ns: int,
    xyz: Sequence[float],
    q: Sequence[float],
    lin: Sequence[float] = (0, 0, 0),
    ang: Sequence[float] = (0, 0, 0),
    seed: int = 0,
) -> Any:
    """A nav_msgs/Odometry odom -> base_link with seeded covariances."""
    rng = np.random.default_rng(seed)
    T = ts.types
    pose = T["geometry_msgs/msg/PoseWithCovariance"](
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=xyz[0], y=xyz[1], z=xyz[2]), orientation=quat(ts, q)
        ),
        covariance=rng.normal(size=36),
    )
    twist = T["geometry_msgs/msg/TwistWithCovariance"](
        twist=T["geometry_msgs/msg/Twist"](linear=vec3(ts, lin), angular=vec3(ts, ang)),
        covariance=rng.normal(size=36),
    )
    return T[ODOM](header=header(ts, stamp_ns, "odom"), child_frame_id="base_link", pose=pose, twist=twist)


def joint_state(
    ts: Typestore,
    stamp_ns: int,
    names: Sequence[str],
    pos: Sequence[float],
    vel: Sequence[float] = (),
    eff: Sequence[float] = (),
) -> Any:
    return ts.types[JOINTS](
        header=header(ts, stamp_ns, ""),
        name=list(names),
        position=np.asarray(pos, float),
        velocity=np.asarray(vel, float),
        effort=np.asarray(eff, float),
    )


def imu(ts: Typestore, stamp_ns: int, q: Sequence[float], gyro: Sequence[float], acc: Sequence[float]) -> Any:
    zeros = np.zeros(9)
    return ts.types[IMU](
        header=header(ts, stamp_ns, "imu_link"),
        orientation=quat(ts, q),
        orientation_covariance=zeros,
        angular_velocity=vec3(ts, gyro),
        angular_velocity_covariance=zeros,
        linear_acceleration=vec3(ts, acc),
        linear_acceleration_covariance=zeros,
    )


def laser_scan(
    ts: Typestore,
    stamp_ns: int,
    frame_id: str,
    ranges: Sequence[float],
    *,
    angle_min: float = -np.pi / 2,
    angle_increment: float = np.pi / 180,
    range_min: float = 0.05,
    range_max: float = 10.0,
    intensities: Sequence[float] = (),
    time_increment: float = 1e-4,
    scan_time: float = 0.1,
) -> Any:
    """A sensor_msgs/LaserScan; angle_max from the beam count (as drivers fill it)."""
    n = len(ranges)
    return ts.types[SCAN](
        header=header(ts, stamp_ns, frame_id),
        angle_min=float(angle_min),
        angle_max=float(angle_min + max(n - 1, 0) * angle_increment),
        angle_increment=float(angle_increment),
        time_increment=float(time_increment),
        scan_time=float(scan_time),
        range_min=float(range_min),
        range_max=float(range_max),
        ranges=np.asarray(ranges, dtype=np.float32),
        intensities=np.asarray(intensities, dtype=np.float32),
    )


def tf_message(
    ts: Typestore,
    transforms: Sequence[tuple[int, str, str, Sequence[float], Sequence[float]]],
    msgtype: str = TF2,
) -> Any:
    """A TF message from (stamp_ns, parent, child, xyz, quat_xyzw) tuples."""
    TS = ts.types["geometry_msgs/msg/TransformStamped"]
    Tr = ts.types["geometry_msgs/msg/Transform"]
    return ts.types[msgtype](
        transforms=[
            TS(
                header=header(ts, s, p),
                child_frame_id=c,
                transform=Tr(translation=vec3(ts, t), rotation=quat(ts, q)),
            )
            for s, p, c, t, q in transforms
        ]
    )


def string(ts: Typestore, text: str) -> Any:
    return ts.types[STRING](data=text)


def write_ros1(
    path: Path,
    msgs: Sequence[Msg],
    ts: Typestore,
    compression: str | None = None,
    chunk_threshold: int | None = None,
) -> Path:
    """A ROS 1 bag of ``msgs`` (written in the given order; bz2 / lz4 chunk compression)."""
    writer = Writer1(path)
    if compression:
        writer.set_compression(Writer1.CompressionFormat[compression.upper()])
    if chunk_threshold is not None:
        writer.chunk_threshold = chunk_threshold
    with writer:
        conns: dict[tuple[str, str], Any] = {}
        for m in msgs:
            key = (m.topic, m.msgtype)
            if key not in conns:
                conns[key] = writer.add_connection(m.topic, m.msgtype, typestore=ts)
            writer.write(conns[key], m.stamp_ns, ts.serialize_ros1(m.msg, m.msgtype))
    return path


def write_rosbag2(
    path: Path, msgs: Sequence[Msg], ts: Typestore, storage: str = "sqlite3", compression: str | None = None
) -> Path:
    """A rosbag2 directory of ``msgs``; compression None, 'file', 'message' or 'storage' (zstd)."""
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    writer = Writer2(path, version=9, storage_plugin=plugin)
    if compression:
        writer.set_compression(CompressionMode[compression.upper()], CompressionFormat.ZSTD)
    with writer:
        conns: dict[tuple[str, str], Any] = {}
        for m in msgs:
            key = (m.topic, m.msgtype)
            if key not in conns:
                conns[key] = writer.add_connection(m.topic, m.msgtype, typestore=ts)
            writer.write(conns[key], m.stamp_ns, ts.serialize_cdr(m.msg, m.msgtype))
    return path
