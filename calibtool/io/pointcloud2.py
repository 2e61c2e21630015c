"""Vectorized ``sensor_msgs/PointCloud2`` decoding into ``PointCloud`` records.

The message buffer is viewed through a numpy structured dtype carrying the fields' offsets and
``itemsize = point_step`` (no per-point Python, no copy until the output arrays are made). This
handles unaligned steps (15-byte x/y/z + r/g/b u8), padding fields, big-endian data, float64
coordinates, and organized clouds with ``row_step`` padding. Non-finite points (organized depth
clouds, ``is_dense=False``) are dropped; ``height``, ``width`` and ``n_raw`` keep the organization.

Per-point time comes from the first field present among ``t``, ``time``, ``timestamp``,
``offset_time``, or the pair ``time_sec`` + ``time_nsec``. Integer fields are nanoseconds, float
fields seconds. A field is taken as absolute time when its largest magnitude exceeds
``ABSOLUTE_MIN_S`` (1e6 s: epoch stamps), or exceeds ``RELATIVE_MAX_S`` (10 s, longer than any
sweep) while lying within ``RELATIVE_MAX_S`` of the header stamp (simulated clocks); otherwise it
is an offset from the header stamp. Either way ``point_stamps_ns`` is absolute int64 ns.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calibtool.errors import LogError
from calibtool.model import PointCloud, PointField

#: PointField datatype code -> numpy type code (sensor_msgs/PointField constants).
DATATYPES: dict[int, str] = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
TIME_FIELDS: tuple[str, ...] = ("t", "time", "timestamp", "offset_time")
SEC_NSEC_FIELDS: tuple[str, str] = ("time_sec", "time_nsec")
INTENSITY_FIELD = "intensity"
ABSOLUTE_MIN_S = 1e6
RELATIVE_MAX_S = 10.0
_NS = 1_000_000_000
_NATIVE = "<" if sys.byteorder == "little" else ">"
_XYZ_VOID = np.dtype("V12")


@dataclass(frozen=True)
class _Layout:
    """A compiled point layout: the structured dtype of the fields calibtool reads."""

    dtype: np.dtype
    xyz_block: bool
    has_intensity: bool
    time_fields: tuple[str, ...]
    time_is_float: bool


def describe_fields(fields: Sequence[PointField]) -> str:
    """``x:f4@0 y:f4@4 ...`` (name, type, byte offset; ``xN`` when count > 1)."""
    parts = []
    for f in fields:
        count = f"x{f.count}" if f.count > 1 else ""
        parts.append(f"{f.name}:{DATATYPES.get(f.datatype, f'?{f.datatype}')}@{f.offset}{count}")
    return " ".join(parts) or "none"


@lru_cache(maxsize=128)
def compile_layout(fields: tuple[PointField, ...], point_step: int, is_bigendian: bool) -> _Layout:
    """Validate a point layout and build the structured dtype over one point (raises LogError).

    The dtype holds x, y, z, and, when they are native f32 at consecutive offsets, an overlapping
    12-byte ``xyz`` field copied in one strided pass; then intensity and the time field(s).
    """
    by_name = _validate(fields, point_step)
    order = ">" if is_bigendian else "<"
    xyz = [by_name[n] for n in "xyz"]
    block = (
        order == _NATIVE
        and all(DATATYPES[f.datatype] == "f4" for f in xyz)
        and xyz[1].offset == xyz[0].offset + 4
        and xyz[2].offset == xyz[0].offset + 8
    )
    extra = _extra_fields(by_name)
    names = ["x", "y", "z", *extra]
    formats: list[object] = [order + DATATYPES[by_name[n].datatype] for n in names]
    offsets = [by_name[n].offset for n in names]
    if block:
        names.append("xyz")
        formats.append("V12")
        offsets.append(xyz[0].offset)
    time_fields = tuple(n for n in extra if n != INTENSITY_FIELD)
    time_is_float = len(time_fields) == 1 and DATATYPES[by_name[time_fields[0]].datatype].startswith("f")
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step})
    return _Layout(dtype, block, INTENSITY_FIELD in extra, time_fields, time_is_float)


def _validate(fields: tuple[PointField, ...], point_step: int) -> dict[str, PointField]:
    """Fields by name (first of duplicates), after checking they fit and x, y, z are floats."""
    if point_step <= 0:
        raise LogError(f"PointCloud2 point_step is {point_step}; expected the size of one point in bytes")
    by_name: dict[str, PointField] = {}
    for f in fields:
        by_name.setdefault(f.name, f)
        code = DATATYPES.get(f.datatype)
        if code is not None and f.offset + np.dtype(code).itemsize * max(f.count, 1) > point_step:
            raise LogError(
                f"PointCloud2 field {f.name!r} ({code} at offset {f.offset}, count {f.count}) does not fit "
                f"in "
                f"point_step {point_step}; fields: {describe_fields(fields)}"
            )
    missing = [n for n in "xyz" if n not in by_name]
    if missing:
        raise LogError(
            f"PointCloud2 lacks field(s) {', '.join(missing)}; fields found: {describe_fields(fields)}; "
            "calibtool needs float x, y, z"
        )
    bad = [by_name[n] for n in "xyz" if DATATYPES.get(by_name[n].datatype) not in ("f4", "f8")]
    if bad:
        raise LogError(f"PointCloud2 x/y/z must be FLOAT32 or FLOAT64; found {describe_fields(bad)}")
    return by_name


def _extra_fields(by_name: dict[str, PointField]) -> list[str]:
    """Names of the intensity and time fields present with a known datatype."""
    known = {n for n, f in by_name.items() if f.datatype in DATATYPES}
    out = [INTENSITY_FIELD] if INTENSITY_FIELD in known else []
    single = next((n for n in TIME_FIELDS if n in known), None)
    if single is not None:
        out.append(single)
    elif all(n in known for n in SEC_NSEC_FIELDS):
        out.extend(SEC_NSEC_FIELDS)
    return out


def decode_pointcloud2(
    data: bytes | memoryview | NDArray[np.uint8],
    *,
    fields: Sequence[PointField],
    height: int,
    width: int,
    point_step: int,
    row_step: int,
    is_bigendian: bool,
    stamp_ns: int,
    frame_id: str = "",
    topic: str = "",
) -> PointCloud:
    """Decode one PointCloud2 buffer (raises LogError for an inconsistent layout or size).

    Returns points_xyz (N, 3) float32 in metres in ``frame_id``, point_stamps_ns (N,) int64
    absolute or None, intensity (N,) float32 or None, N = number of finite points.
    """
    layout = compile_layout(tuple(fields), point_step, bool(is_bigendian))
    buf = np.frombuffer(data, dtype=np.uint8)
    n_raw = height * width
    if n_raw == 0:
        return _empty(topic, frame_id, stamp_ns, height, width, layout, tuple(fields))
    points = _view(buf, layout.dtype, height, width, point_step, row_step).reshape(-1)
    xyz = _xyz(points, layout)
    intensity = points[INTENSITY_FIELD].astype(np.float32) if layout.has_intensity else None
    stamps = _point_stamps(points, layout, stamp_ns) if layout.time_fields else None
    if not np.isfinite(xyz).all():
        keep = np.isfinite(xyz[:, 0]) & np.isfinite(xyz[:, 1]) & np.isfinite(xyz[:, 2])
        xyz = xyz.view(_XYZ_VOID).reshape(-1)[keep].view(np.float32).reshape(-1, 3)
        intensity = intensity[keep] if intensity is not None else None
        stamps = stamps[keep] if stamps is not None else None
    return PointCloud(topic, frame_id, stamp_ns, xyz, stamps, intensity, height, width, n_raw, tuple(fields))


def _view(
    buf: NDArray[np.uint8], dtype: np.dtype, height: int, width: int, point_step: int, row_step: int
) -> NDArray[np.void]:
    """(height * width,) or (height, width) structured view of the points, checking the data size."""
    tight = width * point_step
    if len(buf) == height * tight:
        return np.frombuffer(buf, dtype=dtype, count=height * width)
    if row_step > tight and len(buf) == height * row_step:
        return np.ndarray((height, width), dtype=dtype, buffer=buf, strides=(row_step, point_step))
    raise LogError(
        f"PointCloud2 data has {len(buf)} bytes; expected height*width*point_step = "
        f"{height}*{width}*{point_step} = {height * tight}"
        + (f" or height*row_step = {height * row_step}" if row_step > tight else "")
        + "; the message is malformed (re-record, or fix the publisher)"
    )


def _xyz(points: NDArray[np.void], layout: _Layout) -> NDArray[np.float32]:
    """(N, 3) contiguous float32 coordinates (one strided 12-byte copy for native f32 blocks)."""
    if layout.xyz_block:
        return points["xyz"].copy().view(np.float32).reshape(-1, 3)
    out = np.empty((len(points), 3), dtype=np.float32)
    for k, name in enumerate("xyz"):
        out[:, k] = points[name]
    return out


def _point_stamps(points: NDArray[np.void], layout: _Layout, stamp_ns: int) -> NDArray[np.int64]:
    """(N,) absolute per-point time in ns from the layout's time field(s)."""
    if len(layout.time_fields) == 2:
        sec, nsec = (points[n].astype(np.int64) for n in layout.time_fields)
        return _place(sec * _NS + nsec, stamp_ns)
    raw = points[layout.time_fields[0]]
    if not layout.time_is_float:
        return _place(raw.astype(np.int64), stamp_ns)
    seconds = raw.astype(np.float64)
    hi_s = float(max(seconds.max(), -seconds.min()))
    if not np.isfinite(hi_s):
        seconds = np.where(np.isfinite(seconds), seconds, 0.0)
        hi_s = float(np.abs(seconds).max())
    if _is_absolute(hi_s, stamp_ns):
        whole = np.floor(seconds)
        return whole.astype(np.int64) * _NS + np.rint((seconds - whole) * 1e9).astype(np.int64)
    seconds *= 1e9
    np.rint(seconds, out=seconds)
    out = seconds.astype(np.int64)
    out += stamp_ns
    return out


def _place(values_ns: NDArray[np.int64], stamp_ns: int) -> NDArray[np.int64]:
    """Integer ns times as absolute: kept when absolute, offset by the header stamp when relative."""
    hi_s = max(abs(int(values_ns.max())), abs(int(values_ns.min()))) / 1e9
    if not _is_absolute(hi_s, stamp_ns):
        values_ns += stamp_ns
    return values_ns


def _is_absolute(hi_s: float, stamp_ns: int) -> bool:
    """Whether per-point times whose largest magnitude is ``hi_s`` seconds are absolute."""
    if hi_s >= ABSOLUTE_MIN_S:
        return True
    stamp_s = stamp_ns / 1e9
    return hi_s > RELATIVE_MAX_S and stamp_s > 0 and abs(hi_s - stamp_s) <= RELATIVE_MAX_S


def _empty(
    topic: str,
    frame_id: str,
    stamp_ns: int,
    height: int,
    width: int,
    layout: _Layout,
    fields: tuple[PointField, ...],
) -> PointCloud:
    stamps = np.zeros(0, np.int64) if layout.time_fields else None
    intensity = np.zeros(0, np.float32) if layout.has_intensity else None
    return PointCloud(
        topic, frame_id, stamp_ns, np.zeros((0, 3), np.float32), stamps, intensity, height, width, 0, fields
    )


def pointcloud_from_msg(msg: Any, topic: str, stamp_ns: int, frame_id: str) -> PointCloud:
    """Decode a deserialized rosbags ``sensor_msgs/msg/PointCloud2`` (raises LogError naming the topic)."""
    fields = tuple(PointField(f.name, int(f.offset), int(f.datatype), int(f.count)) for f in msg.fields)
    try:
        return decode_pointcloud2(
            msg.data,
            fields=fields,
            height=int(msg.height),
            width=int(msg.width),
            point_step=int(msg.point_step),
            row_step=int(msg.row_step),
            is_bigendian=bool(msg.is_bigendian),
            stamp_ns=stamp_ns,
            frame_id=frame_id,
            topic=topic,
        )
    except LogError as err:
        raise LogError(f"{topic} at {stamp_ns / 1e9:.3f} s: {err}") from err
