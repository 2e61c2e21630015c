"""Log reading: ROS 1 / ROS 2 logs -> typed numpy records (``calibtool.model``).

The only package that imports rosbags and mcap. Entry point: ``open_log``.
"""

from calibtool.io.collect import (
    ImuTrack,
    JointTrack,
    OdometryTrack,
    load_imu,
    load_joint_states,
    load_odometry,
    load_tf_odometry,
)
from calibtool.io.decode import (
    IMU,
    JOINT_STATE,
    LASER_SCAN,
    ODOMETRY,
    POINTCLOUD2,
    TF_MESSAGE,
    TF_TYPES,
    Record,
)
from calibtool.io.laserscan import ScanSkippedError, laserscan_from_msg
from calibtool.io.log import Log, open_log
from calibtool.io.loss import Loss, LostTopic
from calibtool.io.pointcloud2 import decode_pointcloud2
from calibtool.io.tf_buffer import RigidLookup, TfBuffer, TfEdge

__all__ = [
    "IMU",
    "JOINT_STATE",
    "LASER_SCAN",
    "ODOMETRY",
    "POINTCLOUD2",
    "TF_MESSAGE",
    "TF_TYPES",
    "ImuTrack",
    "JointTrack",
    "Log",
    "Loss",
    "LostTopic",
    "OdometryTrack",
    "Record",
    "RigidLookup",
    "ScanSkippedError",
    "TfBuffer",
    "TfEdge",
    "decode_pointcloud2",
    "laserscan_from_msg",
    "load_imu",
    "load_joint_states",
    "load_odometry",
    "load_tf_odometry",
    "open_log",
]
