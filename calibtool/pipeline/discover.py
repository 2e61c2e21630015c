"""What to calibrate in a log: sensors, odometry, base frame and initial guesses (zero-config).

Without a config, the sensors are the log's ``PointCloud2`` topics (lidar or rgbd guessed from the
first cloud's field of view), the odometry is its ``nav_msgs/Odometry`` topic, the base frame the
odometry's child frame (or the configured one) and each sensor's initial guess its ``/tf_static``
(or ``/tf``) transform from the base frame. A config overrides any of it.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from calibtool.config import CalibConfig, SensorConfig, TimeOffsetConfig
from calibtool.errors import ConfigError, LogError, TransformError
from calibtool.geometry import T_from_xyz_rpy
from calibtool.io import ODOMETRY, POINTCLOUD2, Log, TfBuffer
from calibtool.model import PointCloud, SensorType
from calibtool.pipeline.floor_frame import FloorFrame, resolve_floor

# Clouds whose mean viewing direction is this concentrated look through a narrow field of view.
_NARROW_FOV_CONCENTRATION = 0.5


@dataclass(frozen=True)
class SensorSetup:
    """One sensor to calibrate: where its clouds are and where to start (T_base_sensor (4, 4))."""

    name: str
    topic: str
    type: SensorType
    frame_id: str
    T_base_sensor_init: NDArray[np.float64]
    prior_sigma_translation_m: float
    prior_sigma_rotation_rad: float
    guess_source: str
    time_offset: TimeOffsetConfig = field(default_factory=TimeOffsetConfig)


@dataclass(frozen=True)
class LogSetup:
    """What one log provides: odometry topic, base frame and the sensors."""

    odom_topic: str
    joint_state_topic: str | None
    base_frame: str
    sensors: tuple[SensorSetup, ...]
    sensor_configs: tuple[SensorConfig, ...] = ()
    floor: FloorFrame | None = None


def guess_sensor_type(cloud: PointCloud) -> SensorType:
    """lidar or rgbd from one cloud: RGB-D clouds look through a cone, LiDARs all around.

    The mean of the unit viewing directions has a norm near 0 for a 360-degree sweep and near 1 for
    a narrow field of view, whatever the frame convention (optical z-forward or x-forward).
    """
    P = np.asarray(cloud.points_xyz, float)
    r = np.linalg.norm(P, axis=1)
    P = P[r > 1e-6] / r[r > 1e-6, None]
    if len(P) < 10:
        return SensorType.LIDAR if cloud.height <= 1 else SensorType.RGBD
    concentration = float(np.linalg.norm(P.mean(axis=0)))
    return SensorType.RGBD if concentration > _NARROW_FOV_CONCENTRATION else SensorType.LIDAR


def sensor_name_from_topic(topic: str, taken: set[str]) -> str:
    """A short sensor name from a topic: ``/kinect/depth/points`` -> ``kinect``."""
    parts = [p for p in re.split(r"[^A-Za-z0-9_-]+", topic) if p]
    generic = {"points", "point_cloud", "cloud", "depth", "points_raw", "registered", "pointcloud"}
    specific = [p for p in parts if p.lower() not in generic]
    candidates = ["_".join(specific[:n]) for n in range(1, len(specific) + 1)]
    candidates += ["_".join(parts[:n]) for n in range(1, len(parts) + 1)]
    for name in candidates:
        if name and name not in taken:
            return name
    base = "_".join(parts) or "sensor"
    k = 2
    while f"{base}_{k}" in taken:
        k += 1
    return f"{base}_{k}"


def _first_cloud(log: Log, topic: str) -> PointCloud:
    for rec in log.messages(topics=[topic]):
        if isinstance(rec, PointCloud) and len(rec.points_xyz) > 0:
            return rec
    raise LogError(
        f"sensor topic {topic} in {', '.join(map(str, log.paths))} has no cloud with valid points; "
        "check the topic or remove the sensor from the config"
    )


def _odometry_topic(log: Log, cfg: CalibConfig) -> str:
    topics = log.topics_of_type(ODOMETRY)
    wanted = cfg.robot.odometry.topic
    where = ", ".join(map(str, log.paths))
    if wanted is not None:
        if wanted not in topics:
            raise LogError(
                f"odometry topic {wanted} not in {where}; nav_msgs/Odometry topics there: "
                f"{', '.join(topics) or 'none'}; set robot.odometry.topic"
            )
        return wanted
    if len(topics) == 1:
        return topics[0]
    if not topics:
        raise LogError(
            f"no nav_msgs/Odometry topic in {where}; calibtool needs wheel odometry: record /odom "
            "(or set robot.odometry.topic)"
        )
    raise LogError(
        f"several nav_msgs/Odometry topics in {where}: {', '.join(topics)}; choose one with "
        "robot.odometry.topic in a config"
    )


def _base_frame(log: Log, cfg: CalibConfig, odom_topic: str, tf: TfBuffer) -> str:
    wanted = cfg.robot.base_frame
    if wanted in tf.frames():
        return wanted
    first = log.first_message(odom_topic)
    child = str(getattr(first, "child_frame_id", "") or "").lstrip("/")
    if child and child in tf.frames():
        return child
    return wanted


def _initial_guess(
    sc: SensorConfig, frame_id: str, base_frame: str, tf: TfBuffer, where: str
) -> tuple[NDArray[np.float64], str]:
    ig = sc.initial_guess
    if ig.source == "given":
        if ig.translation_m is None or ig.rotation_rpy_rad is None:
            raise ConfigError(
                f"sensor {sc.name}: initial_guess 'given' needs translation_m and rotation_rpy_rad"
            )
        return T_from_xyz_rpy(ig.translation_m, ig.rotation_rpy_rad), "config"
    try:
        return tf.lookup(base_frame, frame_id), "tf"
    except TransformError as err:
        raise LogError(
            f"no tf_static (or tf) from {base_frame} to {frame_id} (frame of {sc.topic}) in {where}: "
            f"{err}; give sensors[].initial_guess {{source: given, translation_m, rotation_rpy_rad}} "
            "in a config, or record /tf_static"
        ) from err


def sensor_configs(log: Log, cfg: CalibConfig) -> list[SensorConfig]:
    """The configured sensors, or one per PointCloud2 topic of the log (type guessed)."""
    if cfg.sensors:
        return list(cfg.sensors)
    topics = log.topics_of_type(POINTCLOUD2)
    if not topics:
        raise LogError(
            f"no sensor_msgs/PointCloud2 topic in {', '.join(map(str, log.paths))}; calibtool calibrates "
            "3D sensors from their point clouds"
        )
    out: list[SensorConfig] = []
    taken: set[str] = set()
    for topic in sorted(topics):
        if log.topics[topic].count < 2:
            continue
        name = sensor_name_from_topic(topic, taken)
        taken.add(name)
        kind = guess_sensor_type(_first_cloud(log, topic))
        out.append(SensorConfig(name=name, topic=topic, type=kind.value))
    if not out:
        raise LogError(f"the PointCloud2 topics {', '.join(topics)} hold fewer than 2 clouds each")
    return out


def discover(log: Log, cfg: CalibConfig, sensors: Sequence[SensorConfig] | None = None) -> LogSetup:
    """Resolve topics, base frame and initial guesses of ``log`` under ``cfg`` (see module doc)."""
    where = ", ".join(map(str, log.paths))
    odom_topic = _odometry_topic(log, cfg)
    tf = log.load_tf()
    base = _base_frame(log, cfg, odom_topic, tf)
    chosen = list(sensors) if sensors is not None else sensor_configs(log, cfg)
    setups = []
    for sc in chosen:
        if sc.topic not in log.topics:
            clouds = log.topics_of_type(POINTCLOUD2)
            raise LogError(
                f"sensor {sc.name}: topic {sc.topic} not in {where}; PointCloud2 topics there: "
                f"{', '.join(clouds) or 'none'}"
            )
        frame_id = sc.frame_id or log.frame_id(sc.topic) or ""
        if not frame_id:
            raise LogError(f"sensor {sc.name}: clouds on {sc.topic} have no frame_id; set sensors[].frame_id")
        T0, source = _initial_guess(sc, frame_id, base, tf, where)
        setups.append(
            SensorSetup(
                name=sc.name,
                topic=sc.topic,
                type=SensorType(sc.type),
                frame_id=frame_id,
                T_base_sensor_init=T0,
                prior_sigma_translation_m=sc.prior_sigma.translation_m,
                prior_sigma_rotation_rad=sc.prior_sigma.rotation_rad,
                guess_source=source,
                time_offset=sc.time_offset,
            )
        )
    js = cfg.robot.odometry.joint_state_topic
    if cfg.robot.odometry.model == "diff_drive":
        from calibtool.io import JOINT_STATE

        topics = log.topics_of_type(JOINT_STATE)
        if js is None and len(topics) == 1:
            js = topics[0]
        if js is None or js not in topics:
            raise LogError(
                f"odometry model diff_drive needs a sensor_msgs/JointState topic; found "
                f"{', '.join(topics) or 'none'} in {where}; set robot.odometry.joint_state_topic"
            )
    first = log.first_message(odom_topic)
    odom_child = str(getattr(first, "child_frame_id", "") or "")
    floor = resolve_floor(cfg, tf, base, odom_child)
    return LogSetup(odom_topic, js, base, tuple(setups), tuple(chosen), floor)
