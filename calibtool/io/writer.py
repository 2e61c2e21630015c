"""Log writing: the one place outside the reader that imports rosbags (used by the simulator).

:class:`LogWriter` turns numpy arrays and :mod:`calibtool.model` records into ROS messages and
writes them with rosbags' own writers:

- ``"mcap"`` and ``"db3"``: a rosbag2 directory (``path/metadata.yaml`` + ``path/<name>.mcap`` or
  ``.db3``), ROS 2 Humble message definitions, CDR; what ``ros2 bag`` and rosbags read.
- ``"bag"``: a ROS 1 (noetic) bag file, ``path`` must end with ``.bag``.

The log is written under a temporary name beside ``path`` and renamed into place when the context
manager exits without error; on error the partial output is removed. An existing ``path`` is refused
unless ``overwrite=True``. Log (receive) times must not decrease: messages are written in time order.
Nothing in the output depends on the wall clock, so equal inputs give equal bytes.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibtool.errors import OutputError, one_line
from calibtool.model import TransformStamped

LogFormat = Literal["mcap", "bag", "db3"]
Compression = Literal["default", "zstd", "lz4", "bz2"] | None

LOG_FORMATS: tuple[str, ...] = ("mcap", "bag", "db3")
_ALLOWED_COMPRESSION: dict[str, tuple[str | None, ...]] = {
    "mcap": ("zstd", None),
    "db3": ("zstd", None),
    "bag": ("lz4", "bz2", None),
}
_DEFAULT_COMPRESSION: dict[str, str] = {"mcap": "zstd", "db3": "zstd", "bag": "lz4"}

# sensor_msgs/PointField datatypes
_FLOAT32 = 7
_UINT32 = 6
_TF2_MSG_DEF = "geometry_msgs/TransformStamped[] transforms"
ROS2_DISTRO_STORE = "ros2_humble"
ROS1_DISTRO_STORE = "ros1_noetic"


def _stamp_parts(stamp_ns: int) -> tuple[int, int]:
    if stamp_ns < 0:
        raise OutputError(f"message stamps must be >= 0 ns since the epoch, got {stamp_ns}")
    return int(stamp_ns // 1_000_000_000), int(stamp_ns % 1_000_000_000)


def rosbag2_payload_name(path: Path, fmt: LogFormat) -> str:
    """Name of the storage file inside a rosbag2 directory ``path`` (``<name>.mcap`` / ``.db3``)."""
    return f"{path.name}.{fmt}"


def _looks_like_log(path: Path) -> bool:
    """True for a file, or a directory that is a rosbag2 log (has ``metadata.yaml``) or is empty."""
    if path.is_file() or path.is_symlink():
        return True
    if path.is_dir():
        return (path / "metadata.yaml").is_file() or not any(path.iterdir())
    return False


def remove_log(path: Path) -> None:
    """Remove an existing log (file, or rosbag2 directory); refuse to delete any other directory."""
    if not path.exists() and not path.is_symlink():
        return
    if not _looks_like_log(path):
        raise OutputError(
            one_line(
                f"{path} is a directory that is not a rosbag2 log (no metadata.yaml); refusing to"
                " delete it to overwrite, pass another output path"
            )
        )
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink()


class LogWriter:
    """Write a ROS log (``mcap``/``db3`` rosbag2 directory or ROS 1 ``bag``) from numpy data.

    Use as a context manager::

        with LogWriter(Path("out/run1"), "mcap") as w:
            w.write_tf([...], static=True)
            w.write_pointcloud("/points", stamp_ns, "lidar", points_xyz)
            w.write_laser_scan("/scan", stamp_ns, "laser", angle_min_rad=..., ranges_m=ranges)

    Args:
        path: the log to create: a directory for ``mcap``/``db3``, a file ending ``.bag`` for ``bag``.
        fmt: ``"mcap"``, ``"db3"`` or ``"bag"``.
        compression: ``"default"`` (zstd chunks for mcap, per-message zstd for db3, lz4 chunks for
            bag), ``"zstd"`` (mcap, db3), ``"lz4"`` / ``"bz2"`` (bag; ROS 1 has no zstd) or None.
        overwrite: replace an existing log at ``path`` (only a file or a rosbag2 directory).
        compression_level: zstd level (1..22) of mcap chunks; None = rosbags' default (3). Higher
            levels make smaller files, slowly (19: about 25 % smaller than 3 on point clouds).
    """

    def __init__(
        self,
        path: Path | str,
        fmt: LogFormat,
        compression: Compression = "default",
        *,
        overwrite: bool = False,
        compression_level: int | None = None,
    ) -> None:
        self.path = Path(path)
        if fmt not in LOG_FORMATS:
            raise OutputError(f"log format must be one of {', '.join(LOG_FORMATS)}, got {fmt!r}")
        self.fmt: LogFormat = fmt
        comp = _DEFAULT_COMPRESSION[fmt] if compression == "default" else compression
        if comp not in _ALLOWED_COMPRESSION[fmt]:
            allowed = ", ".join(str(c) for c in _ALLOWED_COMPRESSION[fmt])
            raise OutputError(
                f"compression {compression!r} is not available for {fmt} logs; use one of {allowed}"
            )
        self.compression: str | None = comp
        if compression_level is not None:
            if fmt != "mcap" or comp != "zstd":
                raise OutputError("compression_level applies to zstd-compressed mcap logs only")
            if not 1 <= compression_level <= 22:
                raise OutputError(f"zstd compression_level must be in 1..22, got {compression_level}")
        self.compression_level = compression_level
        if fmt == "bag" and self.path.suffix != ".bag":
            raise OutputError(f"a ROS 1 log must be a file ending in .bag, got {self.path}")
        if fmt != "bag" and self.path.suffix in (".mcap", ".db3", ".bag"):
            raise OutputError(
                one_line(
                    f"a rosbag2 log is a directory; pass {self.path.with_suffix('')} instead of"
                    f" {self.path} (the {fmt} file is written inside it)"
                )
            )
        self.overwrite = overwrite
        self._check_target()
        self._tmpdir: Path | None = None
        self._writer: Any = None
        self._typestore: Any = None
        self._conns: dict[tuple[str, str], Any] = {}
        self._seq: dict[str, int] = {}
        self._last_log_ns = -1
        self.message_counts: dict[str, int] = {}

    # ------------------------------------------------------------------ lifecycle
    def _check_target(self) -> None:
        exists = self.path.exists() or self.path.is_symlink()
        if exists and not self.overwrite:
            raise OutputError(f"{self.path} exists already; pass overwrite (--force) to replace it")
        if exists and not _looks_like_log(self.path):
            raise OutputError(
                one_line(
                    f"{self.path} is a directory that is not a rosbag2 log (no metadata.yaml); refusing"
                    " to replace it, pass another output path"
                )
            )
        if not self.path.parent.is_dir():
            raise OutputError(f"output directory {self.path.parent} does not exist; create it first")

    @property
    def _tmp_path(self) -> Path:
        assert self._tmpdir is not None
        return self._tmpdir / self.path.name

    def open(self) -> None:
        """Create the temporary output and open rosbags' writer."""
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        try:
            self._tmpdir = Path(
                tempfile.mkdtemp(prefix=f".{self.path.name}.", suffix=".partial", dir=self.path.parent)
            )
        except OSError as err:
            raise OutputError(f"cannot write into {self.path.parent}: {err.strerror}") from err
        try:
            if self.fmt == "bag":
                from rosbags.rosbag1 import Writer as Writer1

                self._typestore = get_typestore(Stores.ROS1_NOETIC)
                # noetic's store lacks tf2_msgs/TFMessage (what tf2_ros publishes on /tf): register it.
                self._typestore.register(get_types_from_msg(_TF2_MSG_DEF, "tf2_msgs/msg/TFMessage"))
                w1 = Writer1(self._tmp_path)
                if self.compression is not None:
                    w1.set_compression(getattr(Writer1.CompressionFormat, self.compression.upper()))
                w1.open()
                self._writer = w1
            else:
                from rosbags.rosbag2 import StoragePlugin
                from rosbags.rosbag2 import Writer as Writer2
                from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

                self._typestore = get_typestore(Stores.ROS2_HUMBLE)
                plugin = StoragePlugin.MCAP if self.fmt == "mcap" else StoragePlugin.SQLITE3
                # version 8: the QoS layout ROS 2 Humble's rosbag2 understands.
                w2 = Writer2(self._tmp_path, version=8, storage_plugin=plugin)
                if self.compression == "zstd":
                    mode = CompressionMode.STORAGE if self.fmt == "mcap" else CompressionMode.MESSAGE
                    w2.set_compression(mode, CompressionFormat.ZSTD)
                w2.open()
                if self.compression_level is not None:
                    _set_mcap_level(w2, self.compression_level)
                self._writer = w2
        except Exception:
            self._discard()
            raise

    def close(self) -> None:
        """Finish the log and move it to ``path`` (replacing an old one when ``overwrite``)."""
        if self._writer is None:
            return
        writer, self._writer = self._writer, None
        try:
            writer.close()
            self._check_target()
            remove_log(self.path)
            self._tmp_path.rename(self.path)
        except OSError as err:
            self._discard()
            raise OutputError(f"cannot write log {self.path}: {err}") from err
        except Exception:
            self._discard()
            raise
        self._discard()

    def abort(self) -> None:
        """Drop the partial output."""
        writer, self._writer = self._writer, None
        if writer is not None:
            try:
                if hasattr(writer, "abort"):
                    writer.abort()
                elif getattr(writer, "bio", None) is not None:
                    writer.bio.close()
            except Exception:
                pass
        self._discard()

    def _discard(self) -> None:
        if self._tmpdir is not None and self._tmpdir.exists():
            shutil.rmtree(self._tmpdir, ignore_errors=True)
        self._tmpdir = None

    def __enter__(self) -> LogWriter:
        self.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    # ------------------------------------------------------------------ plumbing
    @property
    def ros1(self) -> bool:
        """True when writing a ROS 1 bag (headers carry ``seq``)."""
        return self.fmt == "bag"

    def _t(self, name: str) -> Any:
        return self._typestore.types[name]

    def _connection(self, topic: str, msgtype: str, *, latched: bool = False) -> Any:
        key = (topic, msgtype)
        conn = self._conns.get(key)
        if conn is not None:
            return conn
        if any(t == topic for t, _ in self._conns):
            other = next(m for t, m in self._conns if t == topic)
            raise OutputError(f"topic {topic} already carries {other}; cannot also write {msgtype} to it")
        if self.ros1:
            conn = self._writer.add_connection(
                topic, msgtype, typestore=self._typestore, latching=1 if latched else None
            )
        else:
            conn = self._writer.add_connection(
                topic, msgtype, typestore=self._typestore, offered_qos_profiles=[_qos(latched)]
            )
        self._conns[key] = conn
        self.message_counts[topic] = 0
        return conn

    def _header(self, topic: str, stamp_ns: int, frame_id: str) -> Any:
        sec, nsec = _stamp_parts(stamp_ns)
        stamp = self._t("builtin_interfaces/msg/Time")(sec=sec, nanosec=nsec)
        if self.ros1:
            seq = self._seq.get(topic, 0)
            self._seq[topic] = seq + 1
            return self._t("std_msgs/msg/Header")(seq=seq, stamp=stamp, frame_id=frame_id)
        return self._t("std_msgs/msg/Header")(stamp=stamp, frame_id=frame_id)

    def _write(self, topic: str, msg: Any, log_time_ns: int, *, latched: bool = False) -> None:
        if self._writer is None:
            raise OutputError(f"log {self.path} is not open for writing; use LogWriter as a context manager")
        if log_time_ns < self._last_log_ns:
            raise OutputError(
                one_line(
                    f"messages must be written in time order: {topic} at {log_time_ns} ns after a message"
                    f" at {self._last_log_ns} ns"
                )
            )
        msgtype = msg.__msgtype__
        conn = self._connection(topic, msgtype, latched=latched)
        if self.ros1:
            data = self._typestore.serialize_ros1(msg, msgtype)
        else:
            data = self._typestore.serialize_cdr(msg, msgtype)
        self._writer.write(conn, int(log_time_ns), data)
        self._last_log_ns = int(log_time_ns)
        self.message_counts[topic] += 1

    # ------------------------------------------------------------------ messages
    def write_pointcloud(
        self,
        topic: str,
        stamp_ns: int,
        frame_id: str,
        points_xyz: ArrayLike,
        *,
        point_time_offsets_ns: ArrayLike | None = None,
        intensity: ArrayLike | None = None,
        organized_hw: tuple[int, int] | None = None,
        log_time_ns: int | None = None,
    ) -> None:
        """Write a ``sensor_msgs/PointCloud2``.

        points_xyz: (N, 3) float, metres, in ``frame_id``; NaN rows are "no return" (organized only).
        point_time_offsets_ns: (N,) per-point time offsets from ``stamp_ns``, written as field ``t``
            (uint32 ns); intensity: (N,) written as field ``intensity`` (float32).
        organized_hw: (height, width) with height * width == N for an organized cloud (rows of
            ``width`` points, ``is_dense=False``); None = unorganized (height 1, ``is_dense`` True
            when all points are finite).
        log_time_ns: receive time recorded in the log; default ``stamp_ns``.
        """
        pts = np.asarray(points_xyz, dtype=np.float32).reshape(-1, 3)
        n = len(pts)
        names = ["x", "y", "z"]
        dtypes: list[tuple[str, Any]] = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
        cols: dict[str, NDArray[Any]] = {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]}
        kinds = {"x": _FLOAT32, "y": _FLOAT32, "z": _FLOAT32}
        if intensity is not None:
            inten = np.asarray(intensity, dtype=np.float32).reshape(-1)
            _check_len("intensity", inten, n)
            dtypes.append(("intensity", "<f4"))
            names.append("intensity")
            cols["intensity"] = inten
            kinds["intensity"] = _FLOAT32
        if point_time_offsets_ns is not None:
            t_off = np.asarray(point_time_offsets_ns)
            _check_len("point_time_offsets_ns", t_off.reshape(-1), n)
            if t_off.size and (t_off.min() < 0 or t_off.max() > np.iinfo(np.uint32).max):
                raise OutputError("point_time_offsets_ns must lie in [0, 4.29 s] (written as uint32 ns)")
            dtypes.append(("t", "<u4"))
            names.append("t")
            cols["t"] = t_off.reshape(-1).astype(np.uint32)
            kinds["t"] = _UINT32
        rec = np.empty(n, dtype=np.dtype(dtypes))
        for name in names:
            rec[name] = cols[name]
        if organized_hw is None:
            height, width = 1, n
            is_dense = bool(np.isfinite(pts).all())
        else:
            height, width = int(organized_hw[0]), int(organized_hw[1])
            if height * width != n:
                raise OutputError(f"organized_hw {organized_hw} does not match {n} points")
            is_dense = False
        point_field = self._t("sensor_msgs/msg/PointField")
        layout: Mapping[str, Any] = rec.dtype.fields or {}
        fields = [
            point_field(name=name, offset=layout[name][1], datatype=kinds[name], count=1) for name in names
        ]
        msg = self._t("sensor_msgs/msg/PointCloud2")(
            header=self._header(topic, stamp_ns, frame_id),
            height=height,
            width=width,
            fields=fields,
            is_bigendian=False,
            point_step=rec.dtype.itemsize,
            row_step=rec.dtype.itemsize * width,
            data=rec.view(np.uint8).reshape(-1),
            is_dense=is_dense,
        )
        self._write(topic, msg, stamp_ns if log_time_ns is None else log_time_ns)

    def write_laser_scan(
        self,
        topic: str,
        stamp_ns: int,
        frame_id: str,
        *,
        angle_min_rad: float,
        angle_max_rad: float,
        angle_increment_rad: float,
        time_increment_s: float,
        scan_time_s: float,
        range_min_m: float,
        range_max_m: float,
        ranges_m: ArrayLike,
        intensities: ArrayLike | None = None,
        log_time_ns: int | None = None,
    ) -> None:
        """Write a ``sensor_msgs/LaserScan``: beam i at ``angle_min_rad + i * angle_increment_rad``.

        ranges_m: (N,) metres, written as float32 (inf / NaN kept), N = ``round((angle_max_rad -
        angle_min_rad) / angle_increment_rad) + 1``; intensities: (N,) or None (written empty);
        time_increment_s: seconds between beams; scan_time_s: seconds between scans.
        log_time_ns: receive time recorded in the log; default ``stamp_ns``.
        """
        ranges = np.asarray(ranges_m, dtype=np.float32).reshape(-1)
        n = len(ranges)
        if angle_increment_rad == 0 or not np.isfinite(angle_increment_rad):
            raise OutputError(f"angle_increment_rad must be finite and non-zero, got {angle_increment_rad}")
        n_angles = round((angle_max_rad - angle_min_rad) / angle_increment_rad) + 1
        if n_angles != n:
            raise OutputError(
                one_line(
                    f"laser scan angles [{angle_min_rad}, {angle_max_rad}] step {angle_increment_rad} give"
                    f" {n_angles} beams, ranges_m has {n}; give one range per beam"
                )
            )
        inten = np.zeros(0, np.float32) if intensities is None else np.asarray(intensities, np.float32)
        inten = inten.reshape(-1)
        if len(inten) not in (0, n):
            raise OutputError(f"intensities has {len(inten)} values for {n} beams; give one per beam or none")
        msg = self._t("sensor_msgs/msg/LaserScan")(
            header=self._header(topic, stamp_ns, frame_id),
            angle_min=float(angle_min_rad),
            angle_max=float(angle_max_rad),
            angle_increment=float(angle_increment_rad),
            time_increment=float(time_increment_s),
            scan_time=float(scan_time_s),
            range_min=float(range_min_m),
            range_max=float(range_max_m),
            ranges=ranges,
            intensities=inten,
        )
        self._write(topic, msg, stamp_ns if log_time_ns is None else log_time_ns)

    def write_odometry(
        self,
        topic: str,
        stamp_ns: int,
        frame_id: str,
        child_frame_id: str,
        position_xyz: ArrayLike,
        quat_xyzw: ArrayLike,
        linear_xyz: ArrayLike,
        angular_xyz: ArrayLike,
        *,
        pose_cov: ArrayLike | None = None,
        twist_cov: ArrayLike | None = None,
        log_time_ns: int | None = None,
    ) -> None:
        """Write a ``nav_msgs/Odometry``: pose of ``child_frame_id`` in ``frame_id``, twist in child.

        position_xyz (3,) m, quat_xyzw (4,), linear_xyz (3,) m/s, angular_xyz (3,) rad/s;
        pose_cov / twist_cov (6, 6) in ROS order (x y z rotX rotY rotZ), default zeros.
        """
        T = self._t
        p = np.asarray(position_xyz, float).reshape(3)
        q = np.asarray(quat_xyzw, float).reshape(4)
        lin = np.asarray(linear_xyz, float).reshape(3)
        ang = np.asarray(angular_xyz, float).reshape(3)
        pc = np.zeros(36) if pose_cov is None else np.asarray(pose_cov, float).reshape(36)
        tc = np.zeros(36) if twist_cov is None else np.asarray(twist_cov, float).reshape(36)
        vec3 = T("geometry_msgs/msg/Vector3")
        pose = T("geometry_msgs/msg/Pose")(
            position=T("geometry_msgs/msg/Point")(x=p[0], y=p[1], z=p[2]),
            orientation=T("geometry_msgs/msg/Quaternion")(x=q[0], y=q[1], z=q[2], w=q[3]),
        )
        twist = T("geometry_msgs/msg/Twist")(
            linear=vec3(x=lin[0], y=lin[1], z=lin[2]), angular=vec3(x=ang[0], y=ang[1], z=ang[2])
        )
        msg = T("nav_msgs/msg/Odometry")(
            header=self._header(topic, stamp_ns, frame_id),
            child_frame_id=child_frame_id,
            pose=T("geometry_msgs/msg/PoseWithCovariance")(pose=pose, covariance=pc),
            twist=T("geometry_msgs/msg/TwistWithCovariance")(twist=twist, covariance=tc),
        )
        self._write(topic, msg, stamp_ns if log_time_ns is None else log_time_ns)

    def write_joint_state(
        self,
        topic: str,
        stamp_ns: int,
        names: Sequence[str],
        position: ArrayLike,
        velocity: ArrayLike | None = None,
        effort: ArrayLike | None = None,
        *,
        frame_id: str = "",
        log_time_ns: int | None = None,
    ) -> None:
        """Write a ``sensor_msgs/JointState``: position (J,) rad, velocity (J,) rad/s, effort (J,)."""
        pos = np.asarray(position, float).reshape(-1)
        if len(pos) != len(names):
            raise OutputError(
                f"joint_state needs one position per name: {len(names)} names, {len(pos)} positions"
            )
        vel = np.zeros(0) if velocity is None else np.asarray(velocity, float).reshape(-1)
        eff = np.zeros(0) if effort is None else np.asarray(effort, float).reshape(-1)
        msg = self._t("sensor_msgs/msg/JointState")(
            header=self._header(topic, stamp_ns, frame_id),
            name=list(names),
            position=pos,
            velocity=vel,
            effort=eff,
        )
        self._write(topic, msg, stamp_ns if log_time_ns is None else log_time_ns)

    def write_tf(
        self,
        transforms: Sequence[TransformStamped],
        static: bool,
        *,
        log_time_ns: int | None = None,
    ) -> None:
        """Write a ``tf2_msgs/TFMessage`` on ``/tf_static`` (latched) or ``/tf``.

        Each record's ``T_parent_child`` is written as ``header.frame_id = parent_frame``,
        ``child_frame_id = child_frame``. log_time_ns defaults to the latest record stamp.
        """
        if not transforms:
            raise OutputError("write_tf needs at least one transform")
        T = self._t
        topic = "/tf_static" if static else "/tf"
        items = []
        for tr in transforms:
            t = np.asarray(tr.translation_m, float).reshape(3)
            q = np.asarray(tr.quat_xyzw, float).reshape(4)
            items.append(
                T("geometry_msgs/msg/TransformStamped")(
                    header=self._header(topic, tr.stamp_ns, tr.parent_frame),
                    child_frame_id=tr.child_frame,
                    transform=T("geometry_msgs/msg/Transform")(
                        translation=T("geometry_msgs/msg/Vector3")(x=t[0], y=t[1], z=t[2]),
                        rotation=T("geometry_msgs/msg/Quaternion")(x=q[0], y=q[1], z=q[2], w=q[3]),
                    ),
                )
            )
        msg = T("tf2_msgs/msg/TFMessage")(transforms=items)
        when = max(tr.stamp_ns for tr in transforms) if log_time_ns is None else log_time_ns
        self._write(topic, msg, when, latched=static)

    def write_imu(
        self,
        topic: str,
        stamp_ns: int,
        frame_id: str,
        quat_xyzw: ArrayLike,
        angular_velocity_xyz: ArrayLike,
        linear_acceleration_xyz: ArrayLike,
        *,
        log_time_ns: int | None = None,
    ) -> None:
        """Write a ``sensor_msgs/Imu``: orientation (4,) xyzw, rate (3,) rad/s, acceleration (3,) m/s^2.

        Covariances are written as zeros ("unknown" in ROS terms).
        """
        T = self._t
        q = np.asarray(quat_xyzw, float).reshape(4)
        w = np.asarray(angular_velocity_xyz, float).reshape(3)
        a = np.asarray(linear_acceleration_xyz, float).reshape(3)
        vec3 = T("geometry_msgs/msg/Vector3")
        msg = T("sensor_msgs/msg/Imu")(
            header=self._header(topic, stamp_ns, frame_id),
            orientation=T("geometry_msgs/msg/Quaternion")(x=q[0], y=q[1], z=q[2], w=q[3]),
            orientation_covariance=np.zeros(9),
            angular_velocity=vec3(x=w[0], y=w[1], z=w[2]),
            angular_velocity_covariance=np.zeros(9),
            linear_acceleration=vec3(x=a[0], y=a[1], z=a[2]),
            linear_acceleration_covariance=np.zeros(9),
        )
        self._write(topic, msg, stamp_ns if log_time_ns is None else log_time_ns)


def _set_mcap_level(writer: Any, level: int) -> None:
    """Use zstd ``level`` for the chunks of rosbags' McapWriter (its ``compressor`` attribute)."""
    from functools import partial

    storage = getattr(writer, "storage", None)
    if storage is None or not hasattr(storage, "compressor"):
        raise OutputError(
            "this rosbags version does not expose the mcap chunk compressor; drop compression_level"
        )
    try:
        from compression import zstd  # type: ignore[import-not-found]  # Python >= 3.14
    except ImportError:
        from backports import zstd
    storage.compressor = partial(zstd.compress, level=level)


def _check_len(name: str, arr: NDArray[Any], n: int) -> None:
    if len(arr) != n:
        raise OutputError(f"{name} has {len(arr)} values for {n} points; give one per point")


def _qos(latched: bool) -> Any:
    """QoS offered by the recorded publisher: reliable; transient-local depth 1 for latched topics."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    zero = QosTime(0, 0)
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=1 if latched else 10,
        reliability=QosReliability.RELIABLE,
        durability=QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
        deadline=zero,
        lifespan=zero,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=zero,
        avoid_ros_namespace_conventions=False,
    )
