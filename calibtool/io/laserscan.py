"""``sensor_msgs/LaserScan`` -> ``PointCloud`` in the scan frame (z = 0), one message at a time.

The message's contract (sensor_msgs/LaserScan.msg): beam i of ``ranges`` points at ``angle_min + i *
angle_increment`` rad, counter-clockwise about +z from +x, and was measured at ``header.stamp + i *
time_increment``. Ranges outside ``[range_min, range_max]``, NaN and +-Inf are no measurement.

How the corner cases of real drivers are read:

- the beam count is that of ``ranges`` (``angle_max`` is not used to count beams); it may change
  from one message to the next: each message is decoded on its own;
- a negative ``angle_increment`` (a scanner sweeping clockwise, or a driver flipping the scan) is
  used as given: beam i is still at ``angle_min + i * angle_increment``;
- ``range_max`` that is not a finite number above ``range_min`` (0 from drivers that leave it unset,
  NaN, below ``range_min``) sets no upper limit; a ``range_min`` that is not finite and >= 0 sets no
  lower one beyond 0. Each such repair is counted with its reason (``Log.warnings``);
- ``intensities`` are kept when there is one per beam; empty means none; another length is dropped
  (counted);
- ``time_increment`` 0 or not finite gives no per-beam stamps (``point_stamps_ns`` None);
- a message that yields no point is skipped by the reader and counted with its reason
  (:class:`ScanSkippedError`): no beam, ``angle_increment`` 0 or not finite, every range invalid.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np

from calibtool.errors import LogError
from calibtool.model import PointCloud

# Reasons a scan is skipped or repaired; the reader counts messages per reason.
NO_BEAMS = "no beam (ranges is empty)"
ZERO_INCREMENT = "angle_increment is 0 or not finite: beam directions unknown"
NO_VALID_RANGE = "every range is NaN, Inf or outside [range_min, range_max]"
NO_UPPER_LIMIT = "range_max is not a finite number above range_min: no upper range limit applied"
NO_LOWER_LIMIT = "range_min is not a finite number >= 0: lower range limit 0 applied"
INTENSITIES_DROPPED = "intensities do not have one value per beam: dropped"


class ScanSkippedError(LogError):
    """A ``sensor_msgs/LaserScan`` that gives no point; ``reason`` is one of this module's reasons."""

    def __init__(self, topic: str, reason: str) -> None:
        """A scan of ``topic`` skipped for ``reason``."""
        super().__init__(f"scan on {topic} skipped: {reason}")
        self.topic = topic
        self.reason = reason


def _range_limits(msg: Any, notes: Counter[str] | None) -> tuple[float, float]:
    """``(lo, hi)`` metres, the valid-range interval of the message after the repairs above."""
    lo = float(msg.range_min)
    hi = float(msg.range_max)
    if not (np.isfinite(lo) and lo >= 0.0):
        lo = 0.0
        if notes is not None:
            notes[NO_LOWER_LIMIT] += 1
    if not (np.isfinite(hi) and hi > lo):
        hi = np.inf
        if notes is not None:
            notes[NO_UPPER_LIMIT] += 1
    return lo, hi


def laserscan_from_msg(
    msg: Any, topic: str, stamp_ns: int, frame_id: str, notes: Counter[str] | None = None
) -> PointCloud:
    """A deserialized LaserScan -> ``PointCloud`` of its valid beams (see the module doc).

    points_xyz (N, 3) float32 m in ``frame_id`` with z = 0, in beam order; point_stamps_ns (N,)
    int64 ``stamp_ns + i * time_increment`` of each kept beam i (None when time_increment is 0);
    intensity (N,) float32 or None; height 1, width and n_raw the beam count. ``notes`` (optional)
    counts the repairs made. Raises :class:`ScanSkippedError` when the message gives no point.
    """
    ranges = np.asarray(msg.ranges, dtype=np.float64).reshape(-1)
    n = len(ranges)
    if n == 0:
        raise ScanSkippedError(topic, NO_BEAMS)
    increment = float(msg.angle_increment)
    angle_min = float(msg.angle_min)
    if not (np.isfinite(increment) and increment != 0.0 and np.isfinite(angle_min)):
        raise ScanSkippedError(topic, ZERO_INCREMENT)
    lo, hi = _range_limits(msg, notes)
    with np.errstate(invalid="ignore"):
        keep = np.isfinite(ranges) & (ranges >= lo) & (ranges <= hi)
    if not keep.any():
        raise ScanSkippedError(topic, NO_VALID_RANGE)
    beams = np.flatnonzero(keep)
    angles = angle_min + beams * increment
    r = ranges[beams]
    points = np.zeros((len(beams), 3), dtype=np.float32)
    points[:, 0] = r * np.cos(angles)
    points[:, 1] = r * np.sin(angles)

    raw_intensity = np.asarray(msg.intensities, dtype=np.float32).reshape(-1)
    intensity = None
    if len(raw_intensity) == n:
        intensity = raw_intensity[beams].copy()
    elif len(raw_intensity) and notes is not None:
        notes[INTENSITIES_DROPPED] += 1

    dt = float(msg.time_increment)
    stamps = None
    if np.isfinite(dt) and dt != 0.0:
        stamps = stamp_ns + np.round(beams * (dt * 1e9)).astype(np.int64)
    return PointCloud(
        topic=topic,
        frame_id=frame_id,
        stamp_ns=stamp_ns,
        points_xyz=points,
        point_stamps_ns=stamps,
        intensity=intensity,
        height=1,
        width=n,
        n_raw=n,
    )
