"""``calibtool inspect LOG...``: what a log holds and what a calibration would still need.

Fast on large logs: counts, rates and spans come from indexes and metadata; only a bounded sample
of clouds and scans (the first ``cloud_sample`` per topic), the odometry (small), the first message
of other topics (for their frame) and the TF messages are deserialized. Damage found on the way (a log cut
short, an unreadable chunk: ``Log.losses``) is in ``losses`` and in the text's "lost data" section;
a damaged chunk of an indexed file is found when a read reaches it (every chunk holding odometry).
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from dataclasses import replace as _replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from calibtool.errors import LogError, TransformError
from calibtool.io import (
    JOINT_STATE,
    LASER_SCAN,
    ODOMETRY,
    POINTCLOUD2,
    TF_TYPES,
    Log,
    Loss,
    TfBuffer,
    load_odometry,
    open_log,
)
from calibtool.io.pointcloud2 import describe_fields
from calibtool.model import PointCloud, TopicInfo

DEFAULT_BASE_FRAME = "base_link"
DEFAULT_CLOUD_SAMPLE = 5
TOPIC_COLUMNS: tuple[str, ...] = ("topic", "type", "count", "rate Hz", "span s", "frame", "details")
TF_COLUMNS: tuple[str, ...] = ("parent", "child", "kind", "count", "span s")


@dataclass(frozen=True)
class CloudSummary:
    """PointCloud2 layout and size from the first ``sampled`` messages (finite points per frame)."""

    sampled: int
    points_min: int
    points_median: float
    points_max: int
    fields: str
    organized: bool
    height: int
    width: int


@dataclass(frozen=True)
class ScanSummary:
    """LaserScan geometry from the first message, valid beams from the first ``sampled`` ones
    (``cloud_sample`` scans, or a few more when skipped scans come between the decoded ones).

    beams: the first scan's beam count; angle_first_rad / angle_last_rad: its first and last beam
    directions (``angle_min`` and ``angle_min + (beams - 1) * angle_increment``; the last is below
    the first for a negative increment); range limits in metres as the message gives them;
    valid_min / valid_median / valid_max: beams per scan inside the limits (skipped scans count 0);
    intensities: whether the first scan carries one per beam.
    """

    sampled: int
    beams: int
    angle_first_rad: float
    angle_last_rad: float
    angle_increment_rad: float
    range_min_m: float
    range_max_m: float
    time_increment_s: float
    intensities: bool
    valid_min: int
    valid_median: float
    valid_max: int


@dataclass(frozen=True)
class MotionSummary:
    """What an odometry topic says the robot did: path length (m) and summed rotation (rad)."""

    child_frame_id: str
    distance_m: float
    rotation_rad: float


@dataclass(frozen=True)
class TopicSummary:
    """One topic: type, index count, log-time rate and span (s since the epoch), frame."""

    topic: str
    msgtype: str
    count: int
    rate_hz: float | None
    start_s: float | None
    end_s: float | None
    frame_id: str | None
    cloud: CloudSummary | None = None
    scan: ScanSummary | None = None
    motion: MotionSummary | None = None
    joints: tuple[str, ...] = ()


@dataclass(frozen=True)
class TfEdgeSummary:
    """One TF edge ``parent -> child`` (T_parent_child), static or dynamic, with its span (s)."""

    parent: str
    child: str
    is_static: bool
    count: int
    start_s: float
    end_s: float


@dataclass(frozen=True)
class InspectReport:
    """Everything ``inspect`` found; renders itself as JSON-ready data or text tables."""

    paths: tuple[str, ...]
    base_frame: str
    start_s: float | None
    end_s: float | None
    message_count: int
    topics: tuple[TopicSummary, ...]
    tf_edges: tuple[TfEdgeSummary, ...]
    missing: tuple[str, ...]
    warnings: tuple[str, ...] = field(default=())
    #: Damaged regions skipped (a file cut short, an unreadable chunk); their lines are also in
    #: ``warnings``. In ``to_dict`` each is ``Loss.to_dict()``'s mapping.
    losses: tuple[Loss, ...] = field(default=())
    #: One line per loss, times in s since the log's start (as in ``warnings``).
    loss_lines: tuple[str, ...] = field(default=())
    #: Where a solve would measure heights from (``pipeline.floor_frame``): ``z_base_m``,
    #: ``source`` ('tf' or 'assumed'; 'error' when the TF tree contradicts itself) and ``statement``.
    floor: dict[str, Any] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        """Log-time span of the log, s (0 for an empty log)."""
        return (self.end_s - self.start_s) if self.start_s is not None and self.end_s is not None else 0.0

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready data (numbers, strings, lists, dicts)."""
        out = asdict(self)
        out["duration_s"] = self.duration_s
        return out

    def topic_table(self) -> tuple[tuple[str, ...], list[tuple[str, ...]]]:
        """(column names, rows of strings) of the topics, e.g. for a rich Table."""
        rows: list[tuple[str, ...]] = []
        for t in self.topics:
            span = f"{t.end_s - t.start_s:.2f}" if t.start_s is not None and t.end_s is not None else "-"
            rate = f"{t.rate_hz:.2f}" if t.rate_hz is not None else "-"
            rows.append((t.topic, t.msgtype, str(t.count), rate, span, t.frame_id or "-", _details(t)))
        return TOPIC_COLUMNS, rows

    def tf_table(self) -> tuple[tuple[str, ...], list[tuple[str, ...]]]:
        """(column names, rows of strings) of the TF edges."""
        rows: list[tuple[str, ...]] = [
            (
                e.parent,
                e.child,
                "static" if e.is_static else "dynamic",
                str(e.count),
                "-" if e.is_static else f"{e.end_s - e.start_s:.2f}",
            )
            for e in self.tf_edges
        ]
        return TF_COLUMNS, rows

    def to_text(self) -> str:
        """The report as plain text: summary, topic table, TF table, what is missing, warnings."""
        lines = [
            f"log: {', '.join(self.paths)}",
            f"{self.message_count} messages over {self.duration_s:.2f} s",
        ]
        for title, (columns, rows) in (("topics", self.topic_table()), ("TF edges", self.tf_table())):
            lines += ["", f"{title}:", *_format_table(columns, rows)]
        lines += ["", f"missing for a calibration (base frame {self.base_frame}):"]
        lines += [f"  - {m}" for m in self.missing] or ["  nothing"]
        if self.floor:
            lines += ["", f"heights: {self.floor['statement']}"]
        if self.losses:
            lines += ["", "lost data (damaged regions skipped):", *[f"  - {w}" for w in self.loss_lines]]
        others = [w for w in self.warnings if w not in self.loss_lines]
        if others:
            lines += ["", "warnings:", *[f"  - {w}" for w in others]]
        return "\n".join(lines)


def inspect_logs(
    paths: Sequence[Path | str] | Path | str,
    *,
    base_frame: str = DEFAULT_BASE_FRAME,
    cloud_sample: int = DEFAULT_CLOUD_SAMPLE,
) -> InspectReport:
    """Summarize the log made of ``paths`` (raises LogError when it cannot be opened)."""
    with open_log(paths) as log:
        tf = log.load_tf()
        warnings: list[str] = []
        topics = tuple(_summarize(log, info, cloud_sample, warnings) for info in log.topics.values())
        missing = _missing(topics, tf, base_frame)
        floor = _floor(log, tf, base_frame)
        warnings = [*log.warnings, *tf.warnings, *warnings]
        losses = tuple(log.losses)  # after the reads above: they find damaged chunks of indexed files
        return InspectReport(
            paths=tuple(str(p) for p in log.paths),
            base_frame=base_frame,
            start_s=_seconds(log.start_ns),
            end_s=_seconds(log.end_ns),
            message_count=log.message_count,
            topics=topics,
            tf_edges=tuple(
                TfEdgeSummary(e.parent, e.child, e.is_static, e.count, e.start_ns / 1e9, e.end_ns / 1e9)
                for e in tf.edges()
            ),
            missing=tuple(missing),
            warnings=tuple(warnings),
            losses=losses,
            loss_lines=tuple(loss.describe(log.start_ns) for loss in losses),
            floor=floor,
        )


def _floor(log: Log, tf: TfBuffer, base_frame: str) -> dict[str, Any]:
    """How a zero-config solve would place the floor in ``base_frame`` (see ``floor_frame``)."""
    from calibtool.config import config_from_dict
    from calibtool.pipeline.floor_frame import resolve_floor

    odom = log.topics_of_type(ODOMETRY)
    first = log.first_message(odom[0]) if len(odom) == 1 else None
    child = str(getattr(first, "child_frame_id", "") or "")
    cfg = config_from_dict({"robot": {"base_frame": base_frame}})
    try:
        f = resolve_floor(cfg, tf, base_frame, child)
    except LogError as err:
        return {"z_base_m": None, "source": "error", "statement": str(err)}
    return {"z_base_m": f.z_base_m, "source": f.source, "statement": f.statement}


def _seconds(ns: int | None) -> float | None:
    return None if ns is None else ns / 1e9


def _summarize(log: Log, info: TopicInfo, cloud_sample: int, warnings: list[str]) -> TopicSummary:
    """A topic's summary; deserializes only a bounded sample (or the odometry)."""
    rate = None
    if (
        info.count > 1
        and info.start_ns is not None
        and info.end_ns is not None
        and info.end_ns > info.start_ns
    ):
        rate = (info.count - 1) / ((info.end_ns - info.start_ns) / 1e9)
    base = TopicSummary(
        info.topic, info.msgtype, info.count, rate, _seconds(info.start_ns), _seconds(info.end_ns), None
    )
    if info.count == 0:
        return base
    try:
        if info.msgtype == POINTCLOUD2:
            return _with_cloud(log, base, cloud_sample)
        if info.msgtype == LASER_SCAN:
            return _with_scan(log, base, cloud_sample)
        if info.msgtype == ODOMETRY:
            return _with_motion(log, base)
        if info.msgtype == JOINT_STATE:
            first = log.first_message(info.topic)
            return _replace(base, joints=tuple(first.name) if first is not None else ())
        if info.msgtype not in TF_TYPES:
            return _replace(base, frame_id=log.frame_id(info.topic))
    except LogError as err:
        warnings.append(f"cannot summarize {info.topic}: {err}")
    return base


def _with_cloud(log: Log, base: TopicSummary, sample: int) -> TopicSummary:
    clouds: list[PointCloud] = []
    for record in log.messages(topics=[base.topic]):
        if isinstance(record, PointCloud):
            clouds.append(record)
        if len(clouds) >= sample:
            break
    if not clouds:
        return base
    sizes = [len(c.points_xyz) for c in clouds]
    first = clouds[0]
    summary = CloudSummary(
        len(clouds),
        min(sizes),
        float(statistics.median(sizes)),
        max(sizes),
        describe_fields(first.fields),
        first.height > 1,
        first.height,
        first.width,
    )
    return _replace(base, frame_id=first.frame_id, cloud=summary)


def _with_scan(log: Log, base: TopicSummary, sample: int) -> TopicSummary:
    first = log.first_message(base.topic)
    if first is None:
        return base

    def skipped() -> int:
        return sum(log.skipped.get(base.topic, {}).values())

    valid: list[int] = []
    before = skipped()
    for record in log.messages(topics=[base.topic]):
        if isinstance(record, PointCloud):
            valid.append(len(record.points_xyz))
        if len(valid) + skipped() - before >= sample:
            break
    valid += [0] * (skipped() - before)  # scans read that gave no point
    read = len(valid)
    n = len(first.ranges)
    inc = float(first.angle_increment)
    summary = ScanSummary(
        sampled=read,
        beams=n,
        angle_first_rad=float(first.angle_min),
        angle_last_rad=float(first.angle_min) + (n - 1) * inc,
        angle_increment_rad=inc,
        range_min_m=float(first.range_min),
        range_max_m=float(first.range_max),
        time_increment_s=float(first.time_increment),
        intensities=n > 0 and len(first.intensities) == n,
        valid_min=min(valid, default=0),
        valid_median=float(statistics.median(valid)) if valid else 0.0,
        valid_max=max(valid, default=0),
    )
    return _replace(base, frame_id=str(first.header.frame_id).lstrip("/"), scan=summary)


def _with_motion(log: Log, base: TopicSummary) -> TopicSummary:
    track = load_odometry(log, base.topic)
    steps = np.diff(track.positions_xyz, axis=0)
    distance = float(np.linalg.norm(steps, axis=1).sum())
    quats = track.quats_xyzw
    norms = np.linalg.norm(quats, axis=1)
    valid = np.isfinite(norms) & (norms > 1e-9)
    rotation = 0.0
    if valid.sum() > 1:
        rots = Rotation.from_quat(quats[valid] / norms[valid, None])
        rotation = float((rots[:-1].inv() * rots[1:]).magnitude().sum())
    motion = MotionSummary(track.child_frame_id, distance, rotation)
    return _replace(base, frame_id=track.frame_id, motion=motion)


def _missing(topics: Sequence[TopicSummary], tf: TfBuffer, base_frame: str) -> list[str]:
    """What a calibration needs and the log lacks, one line each."""
    missing = []
    types = {t.msgtype for t in topics if t.count}
    tf_odometry = _has_tf_odometry(tf, base_frame)
    if not types & {ODOMETRY, JOINT_STATE} and not tf_odometry:
        missing.append("no nav_msgs/Odometry or sensor_msgs/JointState topic")
    motions = [t.motion for t in topics if t.motion is not None]
    if motions and all(m.distance_m < 0.05 and m.rotation_rad < 0.05 for m in motions):
        missing.append("no motion: the odometry moves less than 5 cm and 0.05 rad")
    clouds = [t for t in topics if t.msgtype == POINTCLOUD2 and t.count]
    lasers = [t.topic for t in topics if t.msgtype == LASER_SCAN and t.count]
    if not clouds and not lasers:
        missing.append("no PointCloud2 or LaserScan topic")
    frames = tf.frames()
    if base_frame not in frames:
        missing.append(f"no {base_frame} frame in TF")
    attached = tf.connected(base_frame, static_only=True) if base_frame in frames else {base_frame}
    for t in clouds:
        if t.frame_id is None:
            continue
        if not t.frame_id:
            missing.append(f"cloud {t.topic} has an empty frame_id")
        elif t.frame_id not in attached:
            missing.append(f"no tf_static for frame {t.frame_id} (cloud frame of {t.topic})")
    return missing


def _has_tf_odometry(tf: TfBuffer, base_frame: str) -> bool:
    """Whether the TF tree moves ``odom -> base_frame`` on /tf (what a solve would take as odometry)."""
    from calibtool.config import RobotConfig

    try:
        return len(tf.dynamic_stamps(RobotConfig().odom_frame, base_frame)) >= 2
    except TransformError:
        return False


def _details(t: TopicSummary) -> str:
    if t.scan is not None:
        s = t.scan
        limits = f"{s.range_min_m:g}-{s.range_max_m:g} m"
        angles = f"{np.degrees(s.angle_first_rad):.1f} to {np.degrees(s.angle_last_rad):.1f} deg"
        valid = f"{s.valid_min}/{s.valid_median:g}/{s.valid_max} valid (min/med/max of {s.sampled})"
        extra = ", intensities" if s.intensities else ""
        return f"{s.beams} beams, {angles}, {limits}, {valid}{extra}"
    if t.cloud is not None:
        c = t.cloud
        shape = f"organized {c.height}x{c.width}" if c.organized else f"{c.width} wide"
        pts = f"{c.points_min}/{c.points_median:g}/{c.points_max} pts (min/med/max of {c.sampled})"
        return f"{pts}, {shape}, fields {c.fields}"
    if t.motion is not None:
        m = t.motion
        return f"{m.child_frame_id}: {m.distance_m:.2f} m, {m.rotation_rad:.2f} rad"
    if t.joints:
        return "joints " + ", ".join(t.joints)
    return ""


def _format_table(columns: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    widths = [max(len(c), *(len(r[i]) for r in rows)) if rows else len(c) for i, c in enumerate(columns)]
    out = ["  " + "  ".join(c.ljust(w) for c, w in zip(columns, widths, strict=True)).rstrip()]
    out += ["  " + "  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    return out
