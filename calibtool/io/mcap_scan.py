"""A tolerant MCAP record scanner for files without a usable summary (cut short, damaged).

Records are walked from the start (``op u8, length u64, body``). A chunk that fails to decompress,
fails its CRC or holds a record running past its end is reported as ``Damage`` and skipped by
its own length; a record whose length runs past the end of the file is either the end of a file
cut short or a damaged length field, and the scan looks for the next plausible chunk record.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.records import Channel as McapChannel
from mcap.records import Schema

from calibtool.io.loss import Damage
from calibtool.io.source import READ_ERRORS, describe

_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_MSG_HEAD = struct.Struct("<HIQ")  # channel id, sequence, log time
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_DATA_END = 1, 2, 3, 4, 5, 6, 15
_COMPRESSIONS = ("zstd", "lz4", "")


@dataclass(frozen=True)
class Batch:
    """Intact messages: a chunk's (``chunk`` True) or one message record's, as (cid, log ns, data)."""

    offset: int
    length: int
    messages: list[tuple[int, int, memoryview]]
    chunk: bool
    compression: str = ""
    uncompressed_size: int = 0


def decompress(compression: str, data: bytes | memoryview, size: int) -> memoryview:
    """Uncompressed chunk records."""
    if compression == "":
        return memoryview(data)
    if compression == "zstd":
        return memoryview(zstandard.ZstdDecompressor().decompress(data, max_output_size=size))
    if compression == "lz4":
        return memoryview(lz4.frame.decompress(data))
    raise ValueError(f"unsupported chunk compression {compression!r}")


def chunk_body(record: memoryview, check_crc: bool) -> tuple[str, memoryview, int]:
    """(compression, uncompressed records, size) of a whole chunk record (op byte first).

    ``check_crc``: compare the stored CRC of the records (when not 0). ``zlib.crc32`` runs at about
    1 GB/s: some 10 % on top of decompressing a zstd chunk, but a fifth of the zero-copy read of an
    uncompressed one, so the indexed read checks compressed chunks only (the scan checks all).
    """
    _, _, size, crc, clen = _CHUNK_HEAD.unpack_from(record, 9)
    pos = 9 + _CHUNK_HEAD.size
    compression = bytes(record[pos : pos + clen]).decode()
    pos += clen
    (stored,) = _U64.unpack_from(record, pos)
    if pos + 8 + stored > len(record):
        raise ValueError(f"chunk data of {stored} bytes overruns its record")
    data = decompress(compression, record[pos + 8 : pos + 8 + stored], size)
    if len(data) != size:
        raise ValueError(f"chunk holds {len(data)} bytes, its header says {size}")
    if check_crc and crc and zlib.crc32(data) != crc:
        raise ValueError("chunk CRC mismatch")
    return compression, data, size


def chunk_messages(
    buf: memoryview, schemas: dict[int, Schema] | None, channels: dict[int, McapChannel] | None
) -> list[tuple[int, int, memoryview]]:
    """(channel id, log time, data view) of the message records in an uncompressed chunk, in order.

    Schema and channel records met on the way are added to ``schemas`` / ``channels`` if given.
    """
    out = []
    pos, end = 0, len(buf)
    while pos < end:
        op = buf[pos]
        (length,) = _U64.unpack_from(buf, pos + 1)
        body = pos + 9
        pos = body + length
        if pos > end:
            raise ValueError(f"record of {length} bytes overruns its chunk")
        if op == _OP_MESSAGE:
            cid, _, stamp = _MSG_HEAD.unpack_from(buf, body)
            out.append((cid, stamp, buf[body + 22 : pos]))
        elif op == _OP_SCHEMA and schemas is not None:
            schema = Schema.read(_stream(buf[body:pos]))
            schemas[schema.id] = schema
        elif op == _OP_CHANNEL and channels is not None:
            channel = McapChannel.read(_stream(buf[body:pos]))
            channels[channel.id] = channel
    return out


def scan(
    buf: memoryview, schemas: dict[int, Schema], channels: dict[int, McapChannel]
) -> Iterator[Batch | Damage | str]:
    """Walk the records after the magic: Batches, Damages, and the header's profile (a str)."""
    pos, end = 8, len(buf)
    while pos < end:
        if pos + 9 > end:
            yield Damage(pos, end - pos, "file ends inside a record header", cut_short=True)
            return
        op = buf[pos]
        (length,) = _U64.unpack_from(buf, pos + 1)
        nxt = pos + 9 + length
        if nxt > end or not 1 <= op <= _OP_DATA_END:
            resync = find_chunk(buf, pos + 1)
            if nxt > end and resync is None:
                reason = f"record of {length} bytes runs past the end of the file"
                yield Damage(pos, end - pos, reason, cut_short=True)
                return
            skip_to = end if resync is None else resync
            yield Damage(pos, skip_to - pos, f"record op 0x{op:02x} of {length} bytes is not valid here")
            pos = skip_to
            continue
        if op in (_OP_FOOTER, _OP_DATA_END):
            return
        record = buf[pos:nxt]
        item: Batch | Damage | str | None
        try:
            item = _record(op, record, pos, schemas, channels)
        except READ_ERRORS as err:
            item = Damage(pos, nxt - pos, describe(err))
        if item is not None:
            yield item
        pos = nxt


def _record(
    op: int, record: memoryview, pos: int, schemas: dict[int, Schema], channels: dict[int, McapChannel]
) -> Batch | str | None:
    body = record[9:]
    if op == _OP_HEADER:
        (n,) = _U32.unpack_from(body, 0)
        return bytes(body[4 : 4 + n]).decode("utf-8", "replace")
    if op == _OP_SCHEMA:
        schema = Schema.read(_stream(body))
        schemas[schema.id] = schema
    elif op == _OP_CHANNEL:
        channel = McapChannel.read(_stream(body))
        channels[channel.id] = channel
    elif op == _OP_MESSAGE:
        cid, _, stamp = _MSG_HEAD.unpack_from(body, 0)
        return Batch(pos, len(record), [(cid, stamp, body[22:])], chunk=False)
    elif op == _OP_CHUNK:
        compression, data, size = chunk_body(record, check_crc=True)
        msgs = chunk_messages(data, schemas, channels)
        return Batch(pos, len(record), msgs, chunk=True, compression=compression, uncompressed_size=size)
    return None


def find_chunk(buf: memoryview, start: int) -> int | None:
    """Offset of the first plausible chunk record at or after ``start`` (its lengths agree), or None.

    ``buf`` is a view of the whole file (of its map: the search runs in the map, without a copy).
    """
    raw = buf.obj if hasattr(buf.obj, "find") and len(buf) == len(buf.obj) else bytes(buf)  # type: ignore[arg-type]
    best = None
    for name in _COMPRESSIONS:
        needle = _U32.pack(len(name)) + name.encode()
        at = start + 9 + _CHUNK_HEAD.size - 4
        while best is None or at < best:
            hit = raw.find(needle, at)  # type: ignore[union-attr]
            if hit < 0:
                break
            cand = hit - 9 - _CHUNK_HEAD.size + 4
            if _plausible_chunk(buf, cand, len(name)):
                best = cand if best is None else min(best, cand)
                break
            at = hit + 1
    return best


def _plausible_chunk(buf: memoryview, pos: int, clen: int) -> bool:
    if pos < 0 or buf[pos] != _OP_CHUNK or pos + 9 + _CHUNK_HEAD.size + clen + 8 > len(buf):
        return False
    (length,) = _U64.unpack_from(buf, pos + 1)
    start, stop, _, _, _ = _CHUNK_HEAD.unpack_from(buf, pos + 9)
    (stored,) = _U64.unpack_from(buf, pos + 9 + _CHUNK_HEAD.size + clen)
    return start <= stop and length == _CHUNK_HEAD.size + clen + 8 + stored and pos + 9 + length <= len(buf)


def _stream(view: memoryview) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(bytes(view)))
