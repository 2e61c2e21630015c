"""A tolerant ROS 1 bag (v2.0) record scanner for bags whose index is gone (cut short, damaged).

A record is ``header_len u32, header (len name=value fields), data_len u32, data``; the header's
``op`` says what it is: 0x02 message data, 0x03 bag header, 0x04 index data, 0x05 chunk,
0x06 chunk info, 0x07 connection. Chunks hold the connection and message records. The scan walks
the records from the start, reads every chunk (decompressed, its records parsed) and reports a
chunk that fails as ``Damage``, skipped by its own length; a record running past the end of the
file ends the scan unless a plausible chunk record follows (a damaged length field).
"""

from __future__ import annotations

import mmap
import struct
from collections.abc import Iterator
from dataclasses import dataclass

from rosbags.rosbag1.reader import decompressors

from calibtool.io.detect import ROS1_V2_MAGIC
from calibtool.io.loss import Damage
from calibtool.io.source import READ_ERRORS, describe

_U32 = struct.Struct("<I")
_OP_MSG_DATA, _OP_BAG_HEADER, _OP_CHUNK, _OP_CONNECTION = 0x02, 0x03, 0x05, 0x07
_KNOWN_OPS = {0x02, 0x03, 0x04, 0x05, 0x06, 0x07}
_INDEX_OPS = {0x06, 0x07}  # chunk info, connection: outside chunks, only in the index at the end
_CHUNK_OP_FIELD = b"\x04\x00\x00\x00op=\x05"
_MAX_HEADER = 256


@dataclass(frozen=True)
class ConnectionRecord:
    """A connection: id, topic and the fields of its data header (type, md5sum, message_definition)."""

    conn: int
    topic: str
    fields: dict[str, bytes]


@dataclass(frozen=True)
class ChunkScan:
    """An intact chunk: record offset, data offset and size, compression, (conn, time ns, offset)s."""

    pos: int
    datapos: int
    datasize: int
    compression: str
    messages: list[tuple[int, int, int]]


def header_fields(header: memoryview) -> dict[str, bytes]:
    """The ``name=value`` fields of a record header (raises ValueError when malformed)."""
    out = {}
    pos, end = 0, len(header)
    while pos < end:
        if pos + 4 > end:
            raise ValueError("record header field size runs past the header")
        (size,) = _U32.unpack_from(header, pos)
        pos += 4
        if pos + size > end:
            raise ValueError("record header field runs past the header")
        name, sep, value = bytes(header[pos : pos + size]).partition(b"=")
        if not sep:
            raise ValueError("record header field without '='")
        out[name.decode("ascii", "replace")] = value
        pos += size
    return out


def _record(buf: memoryview, pos: int) -> tuple[dict[str, bytes], int, int]:
    """(header fields, data start, data length) of the record at ``pos``; ValueError past ``buf``."""
    if pos + 4 > len(buf):
        raise ValueError(f"record at {pos} runs past its end")
    (header_len,) = _U32.unpack_from(buf, pos)
    data_len_at = pos + 4 + header_len
    if data_len_at + 4 > len(buf):
        raise ValueError(f"record header of {header_len} bytes at {pos} runs past its end")
    fields = header_fields(buf[pos + 4 : data_len_at])
    (data_len,) = _U32.unpack_from(buf, data_len_at)
    if data_len_at + 4 + data_len > len(buf):
        raise ValueError(f"record data of {data_len} bytes at {pos} runs past its end")
    return fields, data_len_at + 4, data_len


def _op(fields: dict[str, bytes]) -> int:
    op = fields.get("op", b"")
    if len(op) != 1:
        raise ValueError("record header without a one-byte op field")
    return op[0]


def _time_ns(value: bytes) -> int:
    sec, nsec = struct.unpack("<II", value)
    return sec * 10**9 + nsec


def _chunk(
    buf: memoryview, pos: int, fields: dict[str, bytes], start: int, length: int
) -> tuple[ChunkScan, list[ConnectionRecord]]:
    compression = fields.get("compression", b"").decode("ascii", "replace")
    if compression not in decompressors:
        raise ValueError(f"chunk compression {compression!r} is not bz2, lz4 or none")
    (size,) = _U32.unpack_from(fields.get("size", b""), 0)
    raw = buf[start : start + length]
    data = memoryview(raw if compression == "none" else decompressors[compression](bytes(raw)))
    if len(data) != size:
        raise ValueError(f"chunk holds {len(data)} bytes, its header says {size}")
    messages, conns = [], []
    inner = 0
    while inner < len(data):
        rec, dstart, dlen = _record(data, inner)
        op = _op(rec)
        if op == _OP_MSG_DATA:
            (conn,) = _U32.unpack_from(rec["conn"], 0)
            messages.append((conn, _time_ns(rec["time"]), inner))
        elif op == _OP_CONNECTION:
            conns.append(_connection(rec, data[dstart : dstart + dlen]))
        else:
            raise ValueError(f"record op 0x{op:02x} inside a chunk")
        inner = dstart + dlen
    return ChunkScan(pos, start, length, compression, messages), conns


def _connection(fields: dict[str, bytes], data: memoryview) -> ConnectionRecord:
    (conn,) = _U32.unpack_from(fields["conn"], 0)
    return ConnectionRecord(conn, fields["topic"].decode(), header_fields(data))


def scan(mapped: mmap.mmap) -> Iterator[ChunkScan | ConnectionRecord | Damage]:
    """Walk a mapped bag's records after its magic line, in file order."""
    buf = memoryview(mapped)
    pos, end = len(ROS1_V2_MAGIC), len(buf)
    while pos < end:
        try:
            fields, start, length = _record(buf, pos)
            op = _op(fields)
            if op not in _KNOWN_OPS:
                raise ValueError(f"unknown record op 0x{op:02x}")
        except READ_ERRORS as err:
            resync = find_chunk(mapped, pos + 1)
            if resync is None:
                yield Damage(pos, end - pos, describe(err), True, _op_at(buf, pos) in _INDEX_OPS)
                return
            yield Damage(pos, resync - pos, describe(err))
            pos = resync
            continue
        nxt = start + length
        try:
            if op == _OP_CHUNK:
                chunk, conns = _chunk(buf, pos, fields, start, length)
                yield from conns
                yield chunk
            elif op == _OP_CONNECTION:
                yield _connection(fields, buf[start:nxt])
        except READ_ERRORS as err:
            yield Damage(pos, nxt - pos, describe(err))
        pos = nxt


def _op_at(buf: memoryview, pos: int) -> int | None:
    """The op of the record at ``pos`` when its header is whole, else None."""
    try:
        (header_len,) = _U32.unpack_from(buf, pos)
        return (
            _op(header_fields(buf[pos + 4 : pos + 4 + header_len]))
            if pos + 4 + header_len <= len(buf)
            else None
        )
    except READ_ERRORS:
        return None


def find_chunk(mapped: mmap.mmap, start: int) -> int | None:
    """Offset of the first chunk record at or after ``start`` whose header parses, or None."""
    buf = memoryview(mapped)
    at = start
    while True:
        hit = mapped.find(_CHUNK_OP_FIELD, at)
        if hit < 0:
            return None
        for cand in range(max(start, hit - _MAX_HEADER), hit - 3):
            (header_len,) = _U32.unpack_from(buf, cand)
            if not cand + 4 <= hit < cand + 4 + header_len <= min(len(buf), cand + 4 + _MAX_HEADER):
                continue
            try:
                fields = header_fields(buf[cand + 4 : cand + 4 + header_len])
            except ValueError:
                continue
            if fields.get("op") == b"\x05" and "compression" in fields and "size" in fields:
                return cand
        at = hit + 1
