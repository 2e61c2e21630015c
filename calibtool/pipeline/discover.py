"""What to calibrate in a log: sensors, odometry, base frame and initial guesses (zero-config).

Without a config, the sensors are the log's ``PointCloud2`` topics (lidar or rgbd guessed from the
first cloud's field of view, named by :func:`sensor_names`), the odometry is its ``nav_msgs/Odometry``
topic, the base frame the odometry's child frame (or the configured one) and each sensor's initial
guess its ``/tf_static`` (or ``/tf``) transform from the base frame. A config overrides any of it.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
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


# -- zero-config sensor names ------------------------------------------------------------------
# A topic is read from its namespaces down to its stream: `/sensors/depth_front/depth/points` is the
# group `sensors`, the device `depth_front` and the stream `depth/points`. The name is the device.

# Words that say what a stream or frame is, not which sensor it comes from.
_GENERIC_WORDS = frozenset(
    {
        "points", "point", "points2", "pointcloud", "pointcloud2", "cloud", "clouds", "pcl", "pc",
        "depth", "registered", "raw", "color", "rgb", "image", "rect", "filtered", "organized",
        "sensors", "sensor", "optical", "frame", "link", "data",
    }
)  # fmt: skip
# Trailing words of a driver's node name (`os_cloud_node`, `zed_node`): a device, if nothing better.
_DRIVER_WORDS = frozenset({"node", "nodelet", "driver"})
# Words that name a kind of device: the name only when no segment names the device itself.
_DEVICE_WORDS = frozenset({"camera", "cam", "lidar", "laser", "scanner", "rgbd", "stereo", "tof"})
# Driver abbreviations a user would not pick: Ouster's driver calls node and frames `os_*`.
_ALIASES = {"os": "ouster"}


@dataclass(frozen=True)
class _Part:
    """One meaningful segment of a topic or frame: its words joined by '_', and how specific it is."""

    name: str
    specific: bool  # False: a device kind (`camera`) or a driver's node (`zed_node`)


def _parts(path: str) -> list[_Part]:
    """The meaningful segments of a topic or frame id, outermost first (generic words dropped)."""
    out = []
    for segment in path.split("/"):
        words = [w for w in re.split(r"[^a-z0-9]+", segment.lower()) if w]
        driver = bool(words) and words[-1] in _DRIVER_WORDS
        while words and (words[-1] in _GENERIC_WORDS or words[-1] in _DRIVER_WORDS):
            words.pop()
        if not words:
            continue
        name = "_".join(words)
        specific = not driver and not all(w in _GENERIC_WORDS | _DEVICE_WORDS for w in words)
        out.append(_Part(_ALIASES.get(name, name), specific))
    return out


def _name_chain(topic: str, frame_id: str | None) -> list[str]:
    """The base name of a sensor, then the parent segments that can tell it from a namesake."""
    for path in (topic, frame_id or ""):
        parts = _parts(path)
        if not parts:
            continue
        chosen = max(range(len(parts)), key=lambda k: (parts[k].specific, k))
        chain = [parts[chosen].name]
        for part in reversed(parts[:chosen]):
            if part.name != chain[-1]:
                chain.append(part.name)
        return chain
    return ["sensor"]


def _identifier(words: Sequence[str]) -> str:
    """``words`` (innermost first) as a name: outermost first, '_'-joined, never a leading digit."""
    name = "_".join(reversed(words))
    return f"sensor_{name}" if name[0].isdigit() else name


def sensor_names(frames: Mapping[str, str | None]) -> dict[str, str]:
    """A short, unique name (a-z, 0-9, '_') per topic, from ``frames``: topic -> its clouds' frame id.

    The name is the topic's most specific segment that is not a generic word (`/kinect/depth/points`
    -> `kinect`, `/velodyne_points` -> `velodyne`); a segment naming only a kind of device or a
    driver's node (`/camera/depth/points` -> `camera`) counts when there is no other; a topic of
    generic words only is named from its frame id (`/points_raw` in `velodyne` -> `velodyne`).
    Namesakes get their next parent segment in front (`front_velodyne`, `rear_velodyne`), then a
    number in topic order. The result depends on the set of topics only, not on their order.
    """
    topics = sorted(frames)
    chains = {t: _name_chain(t, frames[t]) for t in topics}
    depth = dict.fromkeys(topics, 1)
    while True:
        names = {t: _identifier(chains[t][: depth[t]]) for t in topics}
        holders: dict[str, list[str]] = {}
        for t in topics:
            holders.setdefault(names[t], []).append(t)
        grown = False
        for clash in (ts for ts in holders.values() if len(ts) > 1):
            for t in clash:
                if depth[t] < len(chains[t]):
                    depth[t] += 1
                    grown = True
        if not grown:
            break
    taken = {name for name, ts in holders.items() if len(ts) == 1}
    for name, clash in holders.items():
        if len(clash) < 2:
            continue
        k = 1
        for t in clash:
            while f"{name}_{k}" in taken:
                k += 1
            names[t] = f"{name}_{k}"
            taken.add(names[t])
    return names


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
    first = {t: _first_cloud(log, t) for t in sorted(topics) if log.topics[t].count >= 2}
    if not first:
        raise LogError(f"the PointCloud2 topics {', '.join(topics)} hold fewer than 2 clouds each")
    names = sensor_names({t: cloud.frame_id for t, cloud in first.items()})
    return [
        SensorConfig(name=names[t], topic=t, type=guess_sensor_type(cloud).value)
        for t, cloud in first.items()
    ]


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
