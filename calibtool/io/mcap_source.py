"""MCAP file source (bare ``.mcap`` or a rosbag2 mcap storage file), on the ``mcap`` library.

The ``mcap`` library parses the header and the summary (schemas, channels, chunk indexes).
Channels are classified here before any schema is parsed, so a file mixing ROS channels with
JSON / protobuf ones, or holding a service-event schema, stays readable. Counts and time spans
come from the message indexes (exact, 16 bytes per message). The file is memory-mapped: messages
of uncompressed chunks are zero-copy views of the page cache, read in log-time order across
overlapping chunks (``heapq.merge`` over lazily loaded chunks), so memory stays at a few chunks.
"""

from __future__ import annotations

import heapq
import io
import mmap
import struct
from collections import defaultdict
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import lz4.frame
import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.reader import SeekingReader
from mcap.records import Channel as McapChannel
from mcap.records import Chunk, ChunkIndex, Message, Schema
from mcap.stream_reader import StreamReader

from calibtool.errors import LogError
from calibtool.io.detect import MCAP_MAGIC
from calibtool.io.source import CDR, READ_ERRORS, ROS1, Channel, RawMessage, describe, log_error

FIX_MCAP = "rebuild its index with `mcap recover FILE -o fixed.mcap` (mcap CLI), or re-copy the file"
_SCHEMA_FORMATS = {"ros2msg": "msg", "ros2idl": "idl", "omgidl": "idl", "ros1msg": "msg"}
_U64 = struct.Struct("<Q")
_MSG_HEAD = struct.Struct("<HIQ")  # channel id, sequence, log time


@dataclass(frozen=True)
class _Stats:
    count: int
    start_ns: int | None
    end_ns: int | None


class McapSource:
    """An opened MCAP file: ROS channels with exact counts, messages in log-time order."""

    kind = "MCAP file"

    def __init__(self, path: Path, name: str | None = None) -> None:
        """Open ``path``, read its summary and message indexes (raises LogError when unreadable)."""
        self.path = path
        self.name = name or str(path)
        self.warnings: list[str] = []
        self._file: BinaryIO = path.open("rb")
        self._map: mmap.mmap | None = None
        try:
            self._map = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ)
            if hasattr(self._map, "madvise"):
                self._map.madvise(mmap.MADV_SEQUENTIAL)  # read-ahead for logs not yet in the page cache
            self._open()
        except READ_ERRORS as err:
            self.close()
            raise log_error(
                self.name, "a complete MCAP file", f"a damaged file ({describe(err)})", FIX_MCAP
            ) from err
        except BaseException:
            self.close()
            raise

    def _open(self) -> None:
        f = self._file
        if f.read(8) != MCAP_MAGIC:
            raise log_error(self.name, "an MCAP file", "a file without MCAP magic", "pass an .mcap file")
        f.seek(-8, io.SEEK_END)
        if f.read(8) != MCAP_MAGIC:
            raise log_error(self.name, "a complete MCAP file", "a truncated file (no footer)", FIX_MCAP)
        f.seek(0)
        reader = SeekingReader(f)
        self.profile = reader.get_header().profile
        summary = reader.get_summary()
        self._chunks: list[ChunkIndex] = list(summary.chunk_indexes) if summary else []
        schemas: dict[int, Schema] = dict(summary.schemas) if summary else {}
        channels: dict[int, McapChannel] = dict(summary.channels) if summary else {}
        indexed = bool(self._chunks) and all(c.message_index_offsets for c in self._chunks)
        if indexed and channels:
            stats = self._index_stats()
        else:
            stats = self._scan(schemas, channels)
            self._chunks = [] if not indexed else self._chunks
        self._indexed = bool(self._chunks) and indexed
        self.channels = self._classify(schemas, channels, stats)

    def _classify(
        self, schemas: dict[int, Schema], channels: dict[int, McapChannel], stats: dict[int, _Stats]
    ) -> list[Channel]:
        """ROS channels as ``Channel``s; others are skipped with a warning (or refused if all are)."""
        out, foreign = [], []
        for cid in sorted(channels):
            mch = channels[cid]
            schema = schemas.get(mch.schema_id)
            encoding = {"cdr": CDR, "ros1": ROS1}.get(mch.message_encoding)
            if encoding is None:
                foreign.append(mch)
                continue
            fmt = _SCHEMA_FORMATS.get(schema.encoding, "") if schema else ""
            text = schema.data.decode("utf-8", "replace") if schema and fmt else ""
            msgtype = schema.name if schema else ""
            st = stats.get(cid, _Stats(0, None, None))
            out.append(
                Channel(cid, mch.topic, msgtype, encoding, text, fmt, st.count, st.start_ns, st.end_ns)
            )
        if foreign and not out:
            encodings = ", ".join(sorted({c.message_encoding or "''" for c in foreign}))
            raise LogError(
                f"no ROS message channels in {self.name} (profile {self.profile!r}, encodings {encodings}); "
                "calibtool reads ROS 1/ROS 2 logs"
            )
        if foreign:
            listed = ", ".join(f"{c.topic} ({c.message_encoding})" for c in foreign)
            self.warnings.append(f"skipped {len(foreign)} non-ROS channel(s) of {self.name}: {listed}")
        return out

    def _index_stats(self) -> dict[int, _Stats]:
        """Exact per-channel count and log-time span from the message index records."""
        count: dict[int, int] = defaultdict(int)
        lo: dict[int, int] = {}
        hi: dict[int, int] = {}
        for ci in self._chunks:
            block_start = ci.chunk_start_offset + ci.chunk_length
            block = self._bytes(block_start, ci.message_index_length)
            for cid, offset in ci.message_index_offsets.items():
                pos = offset - block_start
                if pos < 0 or pos + 15 > len(block):
                    raise ValueError(f"message index of channel {cid} lies outside its block")
                (length,) = struct.unpack_from("<I", block, pos + 11)
                if pos + 15 + length > len(block):
                    raise ValueError(f"message index of channel {cid} overruns its block")
                times = np.frombuffer(block, dtype="<u8", count=length // 8, offset=pos + 15)[0::2]
                if len(times):
                    count[cid] += len(times)
                    lo[cid] = min(lo.get(cid, 2**63), int(times.min()))
                    hi[cid] = max(hi.get(cid, -1), int(times.max()))
        return {cid: _Stats(n, lo[cid], hi[cid]) for cid, n in count.items()}

    def _scan(self, schemas: dict[int, Schema], channels: dict[int, McapChannel]) -> dict[int, _Stats]:
        """Counts and spans by reading every record (files without message indexes)."""
        count: dict[int, int] = defaultdict(int)
        lo: dict[int, int] = {}
        hi: dict[int, int] = {}
        for cid, stamp, _ in self._linear(None, schemas, channels, check_order=False):
            count[cid] += 1
            lo[cid] = min(lo.get(cid, 2**63), stamp)
            hi[cid] = max(hi.get(cid, -1), stamp)
        return {cid: _Stats(n, lo[cid], hi[cid]) for cid, n in count.items()}

    def _linear(
        self,
        keys: Collection[int] | None,
        schemas: dict[int, Schema],
        channels: dict[int, McapChannel],
        check_order: bool,
    ) -> Iterator[tuple[int, int, bytes | memoryview]]:
        """(channel id, log time, data) in file order, each chunk sorted; collects schemas/channels."""
        self._file.seek(0)
        last = -1
        for record in StreamReader(self._file, skip_magic=False, emit_chunks=True).records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, McapChannel):
                channels[record.id] = record
            elif isinstance(record, (Message, Chunk)):
                batch = (
                    [(record.channel_id, record.log_time, record.data)]
                    if isinstance(record, Message)
                    else _chunk_messages(
                        _decompress(record.compression, record.data, record.uncompressed_size),
                        schemas,
                        channels,
                    )
                )
                for cid, stamp, data in batch:
                    if keys is not None and cid not in keys:
                        continue
                    if check_order and stamp < last:
                        raise log_error(
                            self.name,
                            "an indexed MCAP or one written in time order",
                            "an unindexed MCAP with messages out of time order",
                            FIX_MCAP,
                        )
                    last = max(last, stamp)
                    yield cid, stamp, data

    def messages(
        self, keys: Collection[int], start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[RawMessage]:
        """Raw messages of channels ``keys`` in log-time order (ties in file order)."""
        wanted = set(keys)
        if not wanted:
            return
        lo = -1 if start_ns is None else start_ns
        hi = 2**64 if stop_ns is None else stop_ns
        try:
            if not self._indexed:
                for cid, stamp, data in self._linear(wanted, {}, {}, check_order=True):
                    if lo <= stamp < hi:
                        yield stamp, cid, data
                return
            sources = [
                self._chunk_source(ci, wanted, lo, hi)
                for ci in self._chunks
                if ci.message_end_time >= lo
                and ci.message_start_time < hi
                and any(cid in wanted for cid in ci.message_index_offsets)
            ]
            for stamp, cid, data in heapq.merge(*sources, key=lambda m: m[0]):
                if cid >= 0:
                    yield stamp, cid, data
        except READ_ERRORS as err:
            raise log_error(
                self.name, "readable MCAP chunks", f"a damaged chunk ({describe(err)})", FIX_MCAP
            ) from err

    def _chunk_source(self, ci: ChunkIndex, wanted: set[int], lo: int, hi: int) -> Iterator[RawMessage]:
        """A chunk's messages sorted by log time, loaded only when the merge reaches its start time."""
        yield ci.message_start_time, -1, b""
        record = self._bytes(ci.chunk_start_offset, ci.chunk_length)
        if len(record) != ci.chunk_length or record[0] != 0x06:
            raise ValueError(f"no chunk record at offset {ci.chunk_start_offset}")
        pos = 9 + 8 + 8 + 8 + 4
        (clen,) = struct.unpack_from("<I", record, pos)
        compression = bytes(record[pos + 4 : pos + 4 + clen]).decode()
        pos += 4 + clen
        (size,) = _U64.unpack_from(record, pos)
        data = _decompress(compression, record[pos + 8 : pos + 8 + size], ci.uncompressed_size)
        msgs = [
            (stamp, cid, payload)
            for cid, stamp, payload in _chunk_messages(data, None, None)
            if cid in wanted and lo <= stamp < hi
        ]
        msgs.sort(key=lambda m: m[0])
        yield from msgs
        self._release(ci.chunk_start_offset, ci.chunk_length)

    def _bytes(self, start: int, length: int) -> memoryview:
        """A zero-copy view of ``length`` bytes at ``start`` (shorter at the end of the file)."""
        if self._map is None:
            raise LogError(f"{self.name} is closed; read its messages inside the `with open_log(...)` block")
        return memoryview(self._map)[start : start + length]

    def _release(self, start: int, length: int) -> None:
        """Unmap a read chunk's pages (they stay in the page cache) so resident memory stays bounded."""
        if self._map is not None and hasattr(self._map, "madvise"):
            first = start - start % mmap.PAGESIZE
            self._map.madvise(mmap.MADV_DONTNEED, first, min(start + length, len(self._map)) - first)

    def close(self) -> None:
        """Close the file. The mapping itself is released when the last message view into it is gone."""
        self._file.close()
        self._map = None


def _decompress(compression: str, data: bytes | memoryview, size: int) -> memoryview:
    """Uncompressed chunk records."""
    if compression == "":
        return memoryview(data)
    if compression == "zstd":
        return memoryview(zstandard.ZstdDecompressor().decompress(data, max_output_size=size))
    if compression == "lz4":
        return memoryview(lz4.frame.decompress(data))
    raise ValueError(f"unsupported chunk compression {compression!r}")


def _chunk_messages(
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
        if op == 0x05:
            cid, _, stamp = _MSG_HEAD.unpack_from(buf, body)
            out.append((cid, stamp, buf[body + 22 : pos]))
        elif op == 0x03 and schemas is not None:
            schema = Schema.read(_stream(buf[body:pos]))
            schemas[schema.id] = schema
        elif op == 0x04 and channels is not None:
            channel = McapChannel.read(_stream(buf[body:pos]))
            channels[channel.id] = channel
    return out


def _stream(view: memoryview) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(bytes(view)))
