"""Direct parse of little-endian CDR ``sensor_msgs/msg/PointCloud2`` messages.

rosbags' generated deserializer builds a message object per field and per ``PointField``; for a
cloud only the scalars, the field list and a view of ``data`` are needed. ``parse_pointcloud2_cdr``
reads exactly those, with rosbags' own checks (encapsulation, string terminators, sequence
lengths, trailing bytes), and returns None for anything it does not handle (big-endian CDR,
malformed buffers) so the caller falls back to rosbags and its error messages. ``data`` is a
zero-copy view of the serialized message.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from functools import cache
from typing import Any

from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from calibtool.model import PointField

_LE_CDR = b"\x00\x01"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")  # sec, nanosec
_SIZE = struct.Struct("<II")  # height, width
_STEPS = struct.Struct("<III")  # point_step, row_step, data length
_FIELD_TAIL = struct.Struct("<IB3xI")  # offset, datatype, (padding), count
_FIELD_TAIL_SIZE = _FIELD_TAIL.size
#: The bytes of the last PointField sequence parsed and its fields (see ``_fields``).
_last_fields: tuple[bytes, tuple[PointField, ...]] = (b"", ())

#: The types whose standard ROS 2 definitions the parser is written for.
_TYPES = (
    "sensor_msgs/msg/PointCloud2",
    "sensor_msgs/msg/PointField",
    "std_msgs/msg/Header",
    "builtin_interfaces/msg/Time",
)


@dataclass(frozen=True)
class CdrStamp:
    sec: int
    nanosec: int


@dataclass(frozen=True)
class CdrHeader:
    stamp: CdrStamp
    frame_id: str


@dataclass(frozen=True)
class CdrPointCloud2:
    """The parts of a ``sensor_msgs/msg/PointCloud2`` calibtool reads (rosbags attribute names)."""

    header: CdrHeader
    height: int
    width: int
    fields: tuple[PointField, ...]
    is_bigendian: bool
    point_step: int
    row_step: int
    data: memoryview
    is_dense: bool


def has_standard_pointcloud2(typestore: Typestore) -> bool:
    """Whether ``typestore`` defines PointCloud2 (and the types in it) as standard ROS 2 does."""
    try:
        return all(typestore.fielddefs[t][1] == _standard_fields(t) for t in _TYPES)
    except KeyError:
        return False


@cache
def _standard_fields(msgtype: str) -> Any:
    return get_typestore(Stores.ROS2_HUMBLE).fielddefs[msgtype][1]


def parse_pointcloud2_cdr(raw: bytes | memoryview) -> CdrPointCloud2 | None:
    """Parse a serialized little-endian CDR PointCloud2; None when rosbags should decide."""
    view = memoryview(raw)
    if view.ndim != 1 or view.itemsize != 1:
        view = view.cast("B")
    if len(view) < 4 or view[:2] != _LE_CDR:
        return None
    try:
        return _parse(view[4:])
    except (struct.error, UnicodeDecodeError, ValueError, IndexError):
        return None


def _parse(buf: memoryview) -> CdrPointCloud2 | None:
    """Parse the CDR body (offsets and alignment relative to its start)."""
    end = len(buf)
    sec, nanosec = _STAMP.unpack_from(buf, 0)
    frame_id, pos = _string(buf, 8)
    pos = (pos + 3) & -4
    height, width = _SIZE.unpack_from(buf, pos)
    fields, pos = _fields(buf, pos + 8)
    is_bigendian = buf[pos] != 0
    pos = (pos + 4) & -4
    point_step, row_step, size = _STEPS.unpack_from(buf, pos)
    pos += 12
    if pos + size + 1 > end:
        return None
    data = buf[pos : pos + size]
    pos += size
    is_dense = buf[pos] != 0
    if end - (pos + 1) > 3:  # rosbags refuses more than alignment padding after the message
        return None
    header = CdrHeader(CdrStamp(sec, nanosec), frame_id)
    return CdrPointCloud2(header, height, width, fields, is_bigendian, point_step, row_step, data, is_dense)


def _fields(buf: memoryview, pos: int) -> tuple[tuple[PointField, ...], int]:
    """The PointField sequence at ``pos`` (4-byte aligned) and the position after it.

    A topic's messages repeat the same field list, so the last one parsed is kept with its bytes:
    when the same bytes are met again (at a 4-byte aligned position, so with the same padding)
    they are not parsed again.
    """
    global _last_fields
    raw, fields = _last_fields
    stop = pos + len(raw)
    if raw and buf[pos:stop] == raw:
        return fields, stop
    (n_fields,) = _U32.unpack_from(buf, pos)
    start, pos = pos, pos + 4
    if pos + n_fields * 16 > len(buf):  # each PointField takes at least 16 bytes
        raise ValueError(f"{n_fields} PointFields cannot fit in the message")
    found = []
    for _ in range(n_fields):
        name, pos = _string(buf, pos)
        pos = (pos + 3) & -4
        offset, datatype, count = _FIELD_TAIL.unpack_from(buf, pos)
        pos += _FIELD_TAIL_SIZE
        found.append(PointField(name, offset, datatype, count))
    fields = tuple(found)
    _last_fields = (bytes(buf[start:pos]), fields)
    return fields, pos


def _string(buf: memoryview, pos: int) -> tuple[str, int]:
    """A CDR string at ``pos`` (length with terminator, bytes, NUL) and the position after it."""
    (length,) = _U32.unpack_from(buf, pos)
    stop = pos + 4 + length
    if length < 1 or stop > len(buf) or buf[stop - 1] != 0:
        raise ValueError(f"invalid CDR string at offset {pos}")
    return bytes(buf[pos + 4 : stop - 1]).decode(), stop
