"""What to calibrate in a log: sensors, odometry, base frame and initial guesses (zero-config).

Without a config, the sensors are the log's ``PointCloud2`` topics (lidar or rgbd guessed from the
first cloud's field of view, named by :func:`sensor_names`), the odometry is its ``nav_msgs/Odometry``
topic (else the ``odom -> base_link`` chain on ``/tf``), the base frame the odometry's child frame
(or the configured one) and each sensor's initial guess its ``/tf_static`` transform from the base
frame, or a ``/tf`` one that stays constant over the log. A config overrides any of it.

``sensor_msgs/LaserScan`` topics are 2D lasers (``laser2d``): discovered when asked
(``include_laser2d=True``, as ``solve`` does); otherwise they are named in a note, or in the
refusal when the log has no PointCloud2 topic.

A sensor whose driver stamps its data in the base frame itself (a scan with ``frame_id:
base_link``) has no mounting anywhere: it starts from identity with a wide prior
(``UNKNOWN_MOUNT_SIGMA_*``) and its setup proposes a frame of its own (``<name>_link``) for the
outputs, so no joint base_link -> base_link is ever written. A sensor frame several links below the
base starts from the composed transform; its setup names the joint a URDF writer should edit (the
first link below the base) and the fixed rest of the chain below it.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from calibtool.config import CalibConfig, PriorSigma, SensorConfig, TimeOffsetConfig
from calibtool.errors import ConfigError, LogError, TransformError
from calibtool.geometry import T_from_xyz_rpy
from calibtool.io import LASER_SCAN, ODOMETRY, POINTCLOUD2, TF_MESSAGE, Log, TfBuffer
from calibtool.io.decode import is_static_tf_topic
from calibtool.model import PointCloud, SensorType
from calibtool.pipeline.floor_frame import FloorFrame, resolve_floor

# Clouds whose mean viewing direction is this concentrated look through a narrow field of view.
_NARROW_FOV_CONCENTRATION = 0.5
#: Prior sigmas of a sensor stamped in the base frame (no mounting known): a real mounting is
#: within tens of centimetres and degrees of the base origin and axes, not within a few.
UNKNOWN_MOUNT_SIGMA_M = 0.3
UNKNOWN_MOUNT_SIGMA_RAD = float(np.radians(30.0))
#: What ``solve`` calibrates today.


@dataclass(frozen=True)
class SensorSetup:
    """One sensor to calibrate: where its clouds are and where to start (T_base_sensor (4, 4)).

    guess_source: 'tf_static', 'tf' (constant on /tf), 'config' or 'identity' (stamped in the base
    frame). frame_id: the frame the driver stamps. output_frame_id: the frame the outputs name for
    the sensor: frame_id, or a new one (``<name>_link``) when ``driver_frame_is_base``.
    mount_joint: (parent, child) of the joint a URDF writer edits to move the sensor: the first
    link below the base on the way to frame_id (parent the base frame, or the last frame above
    the base the chain passes through); T_mountchild_sensor (4, 4): the fixed rest of the chain,
    from that joint's child to frame_id (identity when the child is frame_id); T_mountparent_base
    (4, 4): the fixed transform from the joint's parent to the base (identity when the parent is
    the base); so the joint is ``T_mountparent_base @ T_base_sensor @ inv(T_mountchild_sensor)``.
    notes: one line each.
    """

    name: str
    topic: str
    type: SensorType
    frame_id: str
    T_base_sensor_init: NDArray[np.float64]
    prior_sigma_translation_m: float
    prior_sigma_rotation_rad: float
    guess_source: str
    time_offset: TimeOffsetConfig = field(default_factory=TimeOffsetConfig)
    output_frame_id: str = ""
    driver_frame_is_base: bool = False
    mount_joint: tuple[str, str] = ("", "")
    T_mountchild_sensor: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))
    notes: tuple[str, ...] = ()
    T_mountparent_base: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))


@dataclass(frozen=True)
class LogSetup:
    """What one log provides: odometry topic, base frame and the sensors.

    odom_tf_frames: (odom frame, base frame) when the odometry comes from the TF tree (odom_topic
    then names the ``/tf`` topic), else None. notes: what discovery decided that a reader of the
    result should know, one line each (TF odometry, LaserScan topics left out).
    """

    odom_topic: str
    joint_state_topic: str | None
    base_frame: str
    sensors: tuple[SensorSetup, ...]
    sensor_configs: tuple[SensorConfig, ...] = ()
    floor: FloorFrame | None = None
    odom_tf_frames: tuple[str, str] | None = None
    notes: tuple[str, ...] = ()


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
        "sensors", "sensor", "optical", "frame", "link", "data", "scan", "scans",
        "base",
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
    what = "scan with a valid range" if log.topics[topic].msgtype == LASER_SCAN else "cloud with valid points"
    raise LogError(
        f"sensor topic {topic} in {', '.join(map(str, log.paths))} has no {what}; "
        "check the topic or remove the sensor from the config"
    )


def _where(log: Log) -> str:
    return ", ".join(map(str, log.paths))


def _laser_listing(log: Log) -> str:
    """``/scan (laser2d, frame base_link), /front/scan (laser2d, frame laser)``: the LaserScan topics."""
    out = []
    for t in log.topics_of_type(LASER_SCAN):
        frame = log.frame_id(t) if log.topics[t].count else None
        out.append(f"{t} (laser2d, frame {frame})" if frame else f"{t} (laser2d)")
    return ", ".join(out)


def _odometry_topic(log: Log, cfg: CalibConfig) -> str | None:
    """The configured or only nav_msgs/Odometry topic; None when the log has none (and none is set)."""
    topics = log.topics_of_type(ODOMETRY)
    wanted = cfg.robot.odometry.topic
    where = _where(log)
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
        return None
    raise LogError(
        f"several nav_msgs/Odometry topics in {where}: {', '.join(topics)}; choose one with "
        "robot.odometry.topic in a config"
    )


def _tf_odometry(log: Log, cfg: CalibConfig, tf: TfBuffer, why: str) -> tuple[str, str]:
    """(odom frame, base frame) of a moving chain on /tf, or LogError saying what is missing."""
    odom, base = cfg.robot.odom_frame, cfg.robot.base_frame
    try:
        moving = len(tf.dynamic_stamps(odom, base)) >= 2
    except TransformError as err:
        raise LogError(
            f"{why} and no TF odometry {odom} -> {base} in {_where(log)} ({err}); calibtool needs wheel "
            "odometry: record /odom (nav_msgs/Odometry) or /tf with odom -> base_link, or set "
            "robot.odom_frame / robot.base_frame"
        ) from err
    if not moving:
        raise LogError(
            f"{why} and the TF chain {odom} -> {base} in {_where(log)} is not on /tf (fewer than 2 "
            "stamps); calibtool needs wheel odometry: record /odom or odom -> base_link on /tf"
        )
    return odom, base


def _odometry_source(log: Log, cfg: CalibConfig, tf: TfBuffer) -> tuple[str | None, tuple[str, str] | None]:
    """(nav_msgs/Odometry topic, None) or (None, (odom frame, base frame)) per robot.odometry.source."""
    source = cfg.robot.odometry.source
    if source == "tf":
        return None, _tf_odometry(log, cfg, tf, "robot.odometry.source is tf")
    topic = _odometry_topic(log, cfg)
    if topic is not None:
        return topic, None
    if source == "topic":
        raise LogError(
            f"no nav_msgs/Odometry topic in {_where(log)}; calibtool needs wheel odometry: record /odom "
            "(or set robot.odometry.topic, or robot.odometry.source: tf for odom -> base_link on /tf)"
        )
    return None, _tf_odometry(log, cfg, tf, "no nav_msgs/Odometry topic")


def _base_frame(log: Log, cfg: CalibConfig, odom_topic: str | None, tf: TfBuffer) -> str:
    wanted = cfg.robot.base_frame
    if wanted in tf.frames() or odom_topic is None:
        return wanted
    first = log.first_message(odom_topic)
    child = str(getattr(first, "child_frame_id", "") or "").lstrip("/")
    if child and child in tf.frames():
        return child
    return wanted


@dataclass(frozen=True)
class _Mount:
    """Where a sensor starts and how its mounting is written (see ``SensorSetup``)."""

    T_base_sensor: NDArray[np.float64]
    source: str
    output_frame_id: str
    mount_joint: tuple[str, str]
    T_mountchild_sensor: NDArray[np.float64]
    notes: tuple[str, ...] = ()
    T_mountparent_base: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))


def _own_frame(name: str, tf: TfBuffer) -> str:
    """A frame name for a sensor stamped in the base frame: ``<name>_link``, not one TF already has."""
    frames = set(tf.frames())
    frame, k = f"{name}_link", 2
    while frame in frames:
        frame, k = f"{name}_link_{k}", k + 1
    return frame


def _mount_joint(
    tf: TfBuffer, base_frame: str, frame_id: str
) -> tuple[tuple[str, str], NDArray[np.float64], NDArray[np.float64]]:
    """The editable joint on the chain base -> frame_id (the first edge after which the chain only
    goes down to its children), the fixed transform from its child to frame_id, and the fixed
    transform from its parent to the base (identity when the parent is the base)."""
    edges = tf.path_edges(base_frame, frame_id)
    path = tf.chain(base_frame, frame_id)
    downward = [e.parent == a and e.child == b for e, a, b in zip(edges, path[:-1], path[1:], strict=True)]
    k = len(edges) - 1
    while k > 0 and downward[k - 1]:
        k -= 1
    joint = (edges[k].parent, edges[k].child)
    T_rest = np.eye(4) if joint[1] == frame_id else tf.lookup_rigid(joint[1], frame_id).T_target_source
    T_above = np.eye(4) if joint[0] == base_frame else tf.lookup_rigid(joint[0], base_frame).T_target_source
    return joint, T_rest, T_above


def _chain_note(sc: SensorConfig, joint: tuple[str, str], base_frame: str, frame_id: str) -> tuple[str, ...]:
    """The note that the outputs write another joint than base -> frame_id (none when they do not)."""
    if joint == (base_frame, frame_id):
        return ()
    return (
        f"sensor {sc.name}: {frame_id} hangs below {base_frame} through the joint {joint[0]} -> {joint[1]}; "
        "the URDF and launch outputs write that joint, the one to edit, and keep the rest of the chain",
    )


def _mount(sc: SensorConfig, frame_id: str, base_frame: str, tf: TfBuffer, where: str) -> _Mount:
    ig = sc.initial_guess
    if frame_id == base_frame:
        own = _own_frame(sc.name, tf)
        note = (
            f"sensor {sc.name}: {sc.topic} is stamped in the base frame {base_frame} itself, so the log "
            f"gives no mounting; the outputs name its frame {own} (joint {base_frame} -> {own})"
        )
        if ig.source == "given":
            T = T_from_xyz_rpy(ig.translation_m or (0, 0, 0), ig.rotation_rpy_rad or (0, 0, 0))
            return _Mount(T, "config", own, (base_frame, own), np.eye(4), (note,))
        return _Mount(np.eye(4), "identity", own, (base_frame, own), np.eye(4), (note,))
    if ig.source == "given":
        if ig.translation_m is None or ig.rotation_rpy_rad is None:
            raise ConfigError(
                f"sensor {sc.name}: initial_guess 'given' needs translation_m and rotation_rpy_rad"
            )
        T = T_from_xyz_rpy(ig.translation_m, ig.rotation_rpy_rad)
        try:
            joint, T_rest, T_above = _mount_joint(tf, base_frame, frame_id)
        except TransformError:
            joint, T_rest, T_above = (base_frame, frame_id), np.eye(4), np.eye(4)
        return _Mount(
            T, "config", frame_id, joint, T_rest, _chain_note(sc, joint, base_frame, frame_id), T_above
        )
    fix = (
        "give sensors[].initial_guess {source: given, translation_m, rotation_rpy_rad} in a config, "
        "or record /tf_static"
    )
    try:
        rigid = tf.lookup_rigid(base_frame, frame_id)
        joint, T_rest, T_above = _mount_joint(tf, base_frame, frame_id)
    except TransformError as err:
        raise LogError(
            f"no fixed tf_static (or constant tf) from {base_frame} to {frame_id} (frame of {sc.topic}) "
            f"in {where}: {err}; {fix}"
        ) from err
    notes: tuple[str, ...] = ()
    if not rigid.static:
        edges = ", ".join(f"{p} -> {c}" for p, c in rigid.dynamic_edges)
        notes = (
            f"sensor {sc.name}: mounting read from /tf ({edges}), constant over the log within "
            f"{1e3 * rigid.spread_m:.2f} mm / {np.degrees(rigid.spread_rad):.3f} deg",
        )
    source = "tf_static" if rigid.static else "tf"
    return _Mount(
        rigid.T_target_source,
        source,
        frame_id,
        joint,
        T_rest,
        notes + _chain_note(sc, joint, base_frame, frame_id),
        T_above,
    )


def _prior(sc: SensorConfig, driver_frame_is_base: bool) -> tuple[float, float]:
    """The sensor's prior sigmas: the configured ones; wide ones for an unknown mounting."""
    if driver_frame_is_base and "prior_sigma" not in sc.model_fields_set:
        return UNKNOWN_MOUNT_SIGMA_M, UNKNOWN_MOUNT_SIGMA_RAD
    return sc.prior_sigma.translation_m, sc.prior_sigma.rotation_rad


def _refusal(log: Log) -> str:
    """Why a log without PointCloud2 topics cannot be solved, naming its LaserScan topics."""
    where = _where(log)
    lasers = log.topics_of_type(LASER_SCAN)
    if not lasers:
        return (
            f"no sensor_msgs/PointCloud2 or LaserScan topic in {where}; calibtool calibrates sensors from "
            "their point clouds or laser scans"
        )
    plural = "s" if len(lasers) > 1 else ""
    return (
        f"no sensor_msgs/PointCloud2 topic in {where}; found LaserScan topic{plural} {_laser_listing(log)}: "
        "2D lasers were not asked for (include_laser2d=False); ask for them to calibrate the scans "
        "(`calibtool inspect` describes them)"
    )


def sensor_configs(log: Log, cfg: CalibConfig, include_laser2d: bool = False) -> list[SensorConfig]:
    """The configured sensors, or one per PointCloud2 topic of the log (type guessed), and with
    ``include_laser2d`` one per LaserScan topic (laser2d; wide prior when stamped in the base frame).

    Names are given over every sensor together (:func:`sensor_names`).
    """
    if cfg.sensors:
        return list(cfg.sensors)
    clouds = log.topics_of_type(POINTCLOUD2)
    lasers = log.topics_of_type(LASER_SCAN) if include_laser2d else []
    if not clouds and not lasers:
        raise LogError(_refusal(log))
    topics = sorted([*clouds, *lasers])
    first = {t: _first_cloud(log, t) for t in topics if log.topics[t].count >= 2}
    if not first:
        what = "clouds" if not lasers else "clouds or scans"
        raise LogError(f"the sensor topics {', '.join(topics)} hold fewer than 2 {what} each")
    base = cfg.robot.base_frame
    laser_set = set(lasers)

    def naming_frame(t: str) -> str | None:
        frame = first[t].frame_id
        if frame != base:
            return frame
        return "laser" if t in laser_set else None  # never name a sensor after the base frame

    names = sensor_names({t: naming_frame(t) for t in first})
    out = []
    for t, cloud in first.items():
        if t in laser_set:
            prior = (
                PriorSigma(translation_m=UNKNOWN_MOUNT_SIGMA_M, rotation_rad=UNKNOWN_MOUNT_SIGMA_RAD)
                if cloud.frame_id == base
                else PriorSigma()
            )
            out.append(SensorConfig(name=names[t], topic=t, type=SensorType.LASER2D.value, prior_sigma=prior))
        else:
            out.append(SensorConfig(name=names[t], topic=t, type=guess_sensor_type(cloud).value))
    return out


def discover(
    log: Log,
    cfg: CalibConfig,
    sensors: Sequence[SensorConfig] | None = None,
    include_laser2d: bool = False,
) -> LogSetup:
    """Resolve topics, base frame and initial guesses of ``log`` under ``cfg`` (see module doc).

    include_laser2d: also discover LaserScan topics as laser2d sensors and accept configured ones;
    False (what ``solve`` asks) refuses a configured laser2d sensor and leaves the log's LaserScan
    topics out with a note.
    """
    where = _where(log)
    tf = log.load_tf()
    odom_topic, odom_tf = _odometry_source(log, cfg, tf)
    base = _base_frame(log, cfg, odom_topic, tf)
    chosen = list(sensors) if sensors is not None else sensor_configs(log, cfg, include_laser2d)
    if not include_laser2d:
        lasers = [sc for sc in chosen if sc.type == SensorType.LASER2D.value]
        if lasers:
            raise ConfigError(
                f"sensor {lasers[0].name} ({lasers[0].topic}) is a laser2d sensor, but 2D lasers were not "
                "asked for (include_laser2d=False): ask for them, or remove it from sensors"
            )
    notes: list[str] = []
    if odom_tf is not None:
        notes.append(
            f"odometry from TF {odom_tf[0]} -> {odom_tf[1]} on /tf"
            + (
                " (robot.odometry.source: tf)"
                if cfg.robot.odometry.source == "tf"
                else " (no nav_msgs/Odometry topic)"
            )
        )
    left_out = [t for t in log.topics_of_type(LASER_SCAN) if t not in {sc.topic for sc in chosen}]
    if left_out and not include_laser2d:
        notes.append(
            f"LaserScan topic(s) {', '.join(left_out)} (laser2d) left out: 2D lasers were not asked for"
        )
    setups = []
    for sc in chosen:
        if sc.topic not in log.topics:
            known = f"PointCloud2 topics there: {', '.join(log.topics_of_type(POINTCLOUD2)) or 'none'}"
            if include_laser2d:
                known += f"; LaserScan topics there: {', '.join(log.topics_of_type(LASER_SCAN)) or 'none'}"
            raise LogError(f"sensor {sc.name}: topic {sc.topic} not in {where}; {known}")
        frame_id = sc.frame_id or log.frame_id(sc.topic) or ""
        if not frame_id:
            raise LogError(
                f"sensor {sc.name}: messages on {sc.topic} have no frame_id; set sensors[].frame_id"
            )
        mount = _mount(sc, frame_id, base, tf, where)
        in_base = frame_id == base
        sigma_m, sigma_rad = _prior(sc, in_base)
        setups.append(
            SensorSetup(
                name=sc.name,
                topic=sc.topic,
                type=SensorType(sc.type),
                frame_id=frame_id,
                T_base_sensor_init=mount.T_base_sensor,
                prior_sigma_translation_m=sigma_m,
                prior_sigma_rotation_rad=sigma_rad,
                guess_source=mount.source,
                time_offset=sc.time_offset,
                output_frame_id=mount.output_frame_id,
                driver_frame_is_base=in_base,
                mount_joint=mount.mount_joint,
                T_mountchild_sensor=mount.T_mountchild_sensor,
                T_mountparent_base=mount.T_mountparent_base,
                notes=mount.notes,
            )
        )
        notes += mount.notes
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
    if odom_tf is None:
        odom_child = str(getattr(log.first_message(str(odom_topic)), "child_frame_id", "") or "")
        odom_name = str(odom_topic)
    else:
        odom_child = odom_tf[1]
        dynamic = [t for t in log.topics_of_type(TF_MESSAGE) if not is_static_tf_topic(t)]
        odom_name = ", ".join(dynamic) or "/tf"
    floor = resolve_floor(cfg, tf, base, odom_child)
    return LogSetup(odom_name, js, base, tuple(setups), tuple(chosen), floor, odom_tf, tuple(notes))
