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

Two decoders follow these rules. The compiled one (``_pointcloud2.c``, built at install when a C
compiler is there) reads each point once: finiteness test, compaction and stamp conversion in one
pass. The numpy one below reads the layout field by field; it serves installs without the
compiled decoder and is the reference the tests hold the compiled one to.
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
_ROUND_MAGIC = 1.5 * 2.0**52
_ROUND_MAGIC_BITS = 0x4338000000000000  # the bits of _ROUND_MAGIC as int64
#: Bytes of message copied per block (well inside a core's L2 cache).
BLOCK_BYTES = 1 << 18
#: Decode with the compiled single pass (``_pointcloud2.c``) when it was built; the numpy path
#: below is the fallback and the reference the compiled one is tested against.
COMPILED = True
#: A cloud keeping fewer than this fraction of its points gets arrays of its own size.
SHRINK_BELOW = 0.75
#: Every how many points the time field is sampled to guess whether times are absolute.
TIME_SAMPLE_STEP = 1024
_NO_OUTPUT = bytearray()

try:
    from calibtool.io import _pointcloud2 as _compiled  # type: ignore[attr-defined]
except ImportError:  # not built (no C compiler at install): numpy alone
    _compiled = None


@dataclass(frozen=True)
class _Layout:
    """A compiled point layout: the structured dtype of the fields calibtool reads."""

    dtype: np.dtype
    xyz_block: bool
    compiled: tuple[int, ...]
    has_intensity: bool
    time_fields: tuple[str, ...]
    time_is_float: bool


def decoder_kind() -> str:
    """Which PointCloud2 decoder this install uses, in words (for ``calibtool --version``)."""
    if _compiled is not None:
        return "compiled single pass (calibtool.io._pointcloud2)"
    return "numpy (the compiled one was not built: reinstall with a C compiler for faster log reading)"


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
    # for the compiled decoder: byte swap, then (offset, datatype) of x, y, z, intensity, time a, b
    read = [*xyz, by_name[INTENSITY_FIELD] if INTENSITY_FIELD in extra else None]
    read += [by_name[n] for n in time_fields] + [None] * (2 - len(time_fields))
    compiled = (int(order != _NATIVE), *(v for f in read for v in ((f.offset, f.datatype) if f else (0, 0))))
    return _Layout(dtype, block, compiled, INTENSITY_FIELD in extra, time_fields, time_is_float)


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
    absolute or None, intensity (N,) float32 or None, N = number of finite points. The record owns
    its arrays: nothing in it refers to ``data``.
    """
    fields = tuple(fields)
    layout = compile_layout(fields, point_step, bool(is_bigendian))
    buf = np.frombuffer(data, dtype=np.uint8)
    n_raw = height * width
    if n_raw == 0:
        return _empty(topic, frame_id, stamp_ns, height, width, layout, fields)
    points = _view(buf, layout.dtype, height, width, point_step, row_step)
    if _compiled is not None and COMPILED:
        row = points.strides[0] if points.ndim == 2 else width * point_step  # as _view found the rows
        xyz, stamps, intensity = _decode_compiled(
            buf, points, layout, stamp_ns, height, width, point_step, row
        )
        return PointCloud(topic, frame_id, stamp_ns, xyz, stamps, intensity, height, width, n_raw, fields)
    xyz, intensity, times = _gather(points.reshape(-1), layout)
    absolute = _times_are_absolute(times, layout, stamp_ns) if times else False
    if not np.isfinite(xyz).all():
        keep = np.isfinite(xyz[:, 0]) & np.isfinite(xyz[:, 1]) & np.isfinite(xyz[:, 2])
        xyz = xyz.view(_XYZ_VOID).reshape(-1)[keep].view(np.float32).reshape(-1, 3)
        intensity = intensity[keep] if intensity is not None else None
        times = [t[keep] for t in times]
    stamps = _point_stamps(times[0], layout, stamp_ns, absolute) if times else None
    return PointCloud(topic, frame_id, stamp_ns, xyz, stamps, intensity, height, width, n_raw, fields)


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


def _gather(
    points: NDArray[np.void], layout: _Layout
) -> tuple[NDArray[np.float32], NDArray[np.float32] | None, list[NDArray[Any]]]:
    """Contiguous copies of the fields read: (N, 3) float32 xyz, (N,) float32 intensity or None,
    and the time field(s) in their own type (int64 for a ``time_sec`` + ``time_nsec`` pair).

    Every field is a strided read over the whole message, so the copies go block by block
    (``BLOCK_BYTES`` of message each): a block is read from memory once, by the first field
    copied, and the other fields find it in the cache.
    """
    n = len(points)
    xyz = np.empty((n, 3), np.float32)
    pairs: list[tuple[NDArray[Any], NDArray[Any]]] = (
        [(xyz.view(_XYZ_VOID).reshape(-1), points["xyz"])]
        if layout.xyz_block
        else [(xyz[:, k], points[name]) for k, name in enumerate("xyz")]
    )
    intensity = None
    if layout.has_intensity:
        intensity = np.empty(n, np.float32)
        pairs.append((intensity, points[INTENSITY_FIELD]))
    times = []
    for name in layout.time_fields:
        src = points[name]
        dst = np.empty(n, _time_dtype(src, layout))
        times.append(dst)
        pairs.append((dst, src))
    pairs.reverse()  # the narrow fields first: their size-specialized copy loops stream memory faster
    block = max(1, BLOCK_BYTES // points.dtype.itemsize)
    for lo in range(0, n, block):
        for dst, src in pairs:
            dst[lo : lo + block] = src[lo : lo + block]
    return xyz, intensity, times


def _decode_compiled(
    buf: NDArray[np.uint8],
    points: NDArray[np.void],
    layout: _Layout,
    stamp_ns: int,
    height: int,
    width: int,
    point_step: int,
    row_step: int,
) -> tuple[NDArray[np.float32], NDArray[np.int64] | None, NDArray[np.float32] | None]:
    """points_xyz, point_stamps_ns, intensity in one compiled pass over the message.

    Whether times are absolute depends on the largest magnitude over all points: it is guessed
    from every ``TIME_SAMPLE_STEP``-th point of each row (by the numpy path's rules), the pass
    converts with the guess and reports the range over all points, and runs again in the rare case
    it disagrees.
    """
    assert _compiled is not None
    n = height * width
    xyz = np.empty((n, 3), np.float32)
    intensity = np.empty(n, np.float32) if layout.has_intensity else None
    stamps = np.empty(n, np.int64) if layout.time_fields else None
    spec = layout.compiled
    absolute = False
    if layout.time_fields:
        # every TIME_SAMPLE_STEP-th point of each row: a strided view, no copy of the field
        sample = [points[name][..., ::TIME_SAMPLE_STEP] for name in layout.time_fields]
        prepared = [np.array(t, _time_dtype(t, layout)).reshape(-1) for t in sample]
        absolute = _times_are_absolute(prepared, layout, stamp_ns)

    def run(absolute: bool) -> tuple[int, float, int, int]:
        return _compiled.gather(  # type: ignore[no-any-return]
            buf,
            height,
            width,
            point_step,
            row_step,
            *spec,
            stamp_ns,
            absolute,
            xyz,
            intensity if intensity is not None else _NO_OUTPUT,
            stamps if stamps is not None else _NO_OUTPUT,
        )

    kept, hi_s, t_min, t_max = run(absolute)
    if layout.time_fields:
        if not layout.time_is_float:
            hi_s = max(abs(t_min), abs(t_max)) / 1e9
        actual = _is_absolute(hi_s, stamp_ns)
        if actual != absolute:
            kept, *_ = run(actual)
    out = [xyz, stamps, intensity]
    if kept < n:  # the first `kept` rows; a copy of their own when the rest would waste memory
        out = [None if a is None else a[:kept] for a in out]
        if kept < SHRINK_BELOW * n:
            out = [None if a is None else a.copy() for a in out]
    return out[0], out[1], out[2]  # type: ignore[return-value]


def _time_dtype(src: NDArray[Any], layout: _Layout) -> np.dtype:
    """The type time values are gathered in: int64 for a seconds + nanoseconds pair, else their own."""
    return np.dtype(np.int64) if len(layout.time_fields) == 2 else src.dtype.newbyteorder("=")


def _times_are_absolute(times: list[NDArray[Any]], layout: _Layout, stamp_ns: int) -> bool:
    """Whether the cloud's per-point times (all points, valid or not) are absolute.

    Prepares ``times`` in place: a ``time_sec`` + ``time_nsec`` pair becomes one int64 ns array,
    non-finite float times become 0.
    """
    if len(times) == 2:
        sec, nsec = times
        sec *= _NS
        sec += nsec
        del times[1]
    raw = times[0]
    if not layout.time_is_float:
        hi_s = max(abs(int(raw.max())), abs(int(raw.min()))) / 1e9
        return _is_absolute(hi_s, stamp_ns)
    hi_s = float(max(raw.max(), -raw.min()))
    if not np.isfinite(hi_s):
        raw[~np.isfinite(raw)] = 0.0
        hi_s = float(np.abs(raw).max())
    return _is_absolute(hi_s, stamp_ns)


def _point_stamps(raw: NDArray[Any], layout: _Layout, stamp_ns: int, absolute: bool) -> NDArray[np.int64]:
    """(N,) absolute per-point time in ns from time values prepared by ``_times_are_absolute``."""
    if not layout.time_is_float:
        out = raw.astype(np.int64, copy=False)
        if not absolute:
            out += stamp_ns
        return out
    if absolute:
        seconds = raw.astype(np.float64, copy=False)
        whole = np.floor(seconds)
        return whole.astype(np.int64) * _NS + np.rint((seconds - whole) * 1e9).astype(np.int64)
    # rint(seconds * 1e9) + stamp_ns in two passes: adding 1.5 * 2**52 rounds a double of magnitude
    # below 2**51 to an integer (half to even, as rint), which its bits then hold. Offsets are
    # below ABSOLUTE_MIN_S (1e15 ns < 2**51) here.
    scaled = np.multiply(raw, 1e9, dtype=np.float64)
    scaled += _ROUND_MAGIC
    out = scaled.view(np.int64)
    out -= _ROUND_MAGIC_BITS - stamp_ns
    return out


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
    """Decode a deserialized ``sensor_msgs/msg/PointCloud2`` (raises LogError naming the topic).

    ``msg`` is a rosbags message or a ``CdrPointCloud2`` (whose fields are ``PointField``s already).
    """
    fields = msg.fields
    if not (isinstance(fields, tuple) and all(type(f) is PointField for f in fields)):
        fields = tuple(PointField(f.name, int(f.offset), int(f.datatype), int(f.count)) for f in fields)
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
