"""ROS 1 bag (format 2.0) source: rosbags' ROS 1 reader for the index, messages read here.

rosbags reads the bag's index (connections, chunk records, the per-connection message index) and
knows bz2 and lz4 chunks. Messages are taken from the file here: the file is memory-mapped, so a
message of an uncompressed chunk is a zero-copy view of the page cache (rosbags copies each chunk
and each message out of it); a compressed chunk is decompressed once and its messages are views
of that. Messages of unsorted chunks come in time order through the index; the pages of a chunk
are released (they stay in the page cache) when the read moves to the next one, so memory stays
at a chunk or two.

A bag whose index is unusable (cut short by a power loss: no index records at the end, or
``index_pos`` 0; a damaged index) is scanned record by record (``ros1_scan``) and its index
rebuilt from the intact chunks; damaged chunks are skipped and listed in ``losses``, as is a chunk
of an indexed bag that turns out damaged when read (its topics, counts and times from the index).
"""

from __future__ import annotations

import heapq
import mmap
import struct
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from rosbags.interfaces import ConnectionExtRosbag1, MessageDefinition, MessageDefinitionFormat
from rosbags.rosbag1 import Reader
from rosbags.rosbag1.reader import Chunk, Connection, IndexData, decompressors
from rosbags.typesys.msg import normalize_msgtype

from calibtool.errors import LogError
from calibtool.io import ros1_scan
from calibtool.io.loss import Loss, LostTopic, ScanLosses
from calibtool.io.source import LOGGER, READ_ERRORS, ROS1, Channel, RawMessage, describe, log_error

_U32 = struct.Struct("<I")
_OP_MSG_DATA = 0x02
_OP_CONNECTION = 0x07
_STORED = decompressors["none"]  # rosbags' "decompressor" of an uncompressed chunk

FIX_REINDEX = "run `rosbag reindex` on a copy of it (ROS 1), or re-copy the file if it was cut short"


class Ros1BagSource:
    """An opened ROS 1 bag: connections from its index, messages in time order."""

    kind = "ROS 1 bag"

    def __init__(self, path: Path) -> None:
        """Open ``path`` and read its index, or scan its records when the index is unusable.

        Raises LogError when it is not a bag or no intact message is left in it.
        """
        self.path = path
        self.warnings: list[str] = []
        self.losses: list[Loss] = []
        self._lost_at: set[int] = set()
        self._file: BinaryIO | None = None
        self._map: mmap.mmap | None = None
        self._closed = False
        try:
            self._file = path.open("rb")
            self._map = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ)
        except (OSError, ValueError):  # not mappable (a pipe, an empty file): rosbags reads it
            self._map = None
        self._reader: Reader | _ScannedIndex = Reader(path)
        try:
            self._reader.open()
        except READ_ERRORS as err:
            if self._map is None:
                self.close()
                raise log_error(
                    path, "an indexed ROS 1 bag v2.0", f"a damaged bag ({describe(err)})", FIX_REINDEX
                ) from err
            self.warnings.append(f"{path}: index unusable ({describe(err)}); read by scanning its records")
            try:
                self._reader = self._scan(describe(err))
            except BaseException:
                self.close()
                raise
        try:
            self.channels = self._channels()
        except BaseException:
            self.close()
            raise
        self._conns = {c.id: c for c in self._reader.connections}

    def _scan(self, why: str) -> _ScannedIndex:
        """An index rebuilt from the chunk and connection records; damaged regions become losses."""
        assert self._map is not None  # only mapped bags are scanned
        tracker = ScanLosses(str(self.path))
        conns: dict[int, ros1_scan.ConnectionRecord] = {}
        index = _ScannedIndex()
        for item in ros1_scan.scan(self._map):
            if isinstance(item, ros1_scan.ConnectionRecord):
                conns.setdefault(item.conn, item)
            elif isinstance(item, ros1_scan.Damage) and item.index_only:
                self.warnings.append(
                    f"{self.path}: its index is cut short at byte {item.offset}; no chunk lost"
                )
            elif isinstance(item, ros1_scan.Damage):
                tracker.damaged(item.offset, item.length, item.reason, item.cut_short)
            elif item.messages:
                tracker.intact(
                    min(m[1] for m in item.messages),
                    max(m[1] for m in item.messages),
                    {m[0] for m in item.messages},
                )
                index.chunks[item.pos] = Chunk(item.datasize, item.datapos, decompressors[item.compression])
                for conn, stamp, offset in item.messages:
                    index.indexes.setdefault(conn, []).append(IndexData(stamp, item.pos, offset))
        self.losses = tracker.finish(
            lambda c: conns[c].topic if c in conns else f"connection {c} (its connection record is lost)"
        )
        self._lost_at = {loss.offset for loss in self.losses}
        unknown = sorted(set(index.indexes) - set(conns))
        for c in unknown:
            n = len(index.indexes.pop(c))
            self.warnings.append(f"{self.path}: {n} message(s) of connection {c} skipped: its record is lost")
        if not index.indexes:
            found = (
                f"no intact message ({self.losses[0].reason})" if self.losses else f"a damaged bag ({why})"
            )
            raise log_error(self.path, "a ROS 1 bag v2.0 with readable messages", found, FIX_REINDEX)
        for c in sorted(index.indexes):
            index.indexes[c].sort()
            index.connections.append(_connection(conns[c], len(index.indexes[c])))
        return index

    def _channels(self) -> list[Channel]:
        out = []
        for conn in self._reader.connections:
            index = self._reader.indexes.get(conn.id, [])
            out.append(
                Channel(
                    key=conn.id,
                    topic=conn.topic,
                    msgtype=conn.msgtype,
                    encoding=ROS1,
                    definition=conn.msgdef.data,
                    definition_format="msg",
                    count=len(index),
                    start_ns=index[0].time if index else None,
                    end_ns=index[-1].time if index else None,
                    digest=conn.digest,
                )
            )
        return out

    def messages(
        self, keys: Collection[int], start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[RawMessage]:
        """Raw messages of connections ``keys`` in time order (ties in connection order)."""
        conns = [self._conns[k] for k in sorted(keys)]
        if not conns:
            return
        self._check_open()
        it: Iterator[tuple[int, int, bytes | memoryview]] = (
            self._mapped_messages([c.id for c in conns], start_ns, stop_ns)
            if self._map is not None
            else self._rosbags_messages(conns, start_ns, stop_ns)
        )
        while True:
            try:
                conn, stamp, data = next(it)
            except StopIteration:
                return
            except READ_ERRORS as err:
                raise log_error(
                    self.path, "readable ROS 1 chunks", f"a damaged chunk ({describe(err)})", FIX_REINDEX
                ) from err
            yield stamp, conn, data

    def _rosbags_messages(
        self, conns: list[Connection], start_ns: int | None, stop_ns: int | None
    ) -> Iterator[tuple[int, int, bytes]]:
        for conn, stamp, data in self._reader.messages(connections=conns, start=start_ns, stop=stop_ns):
            yield conn.id, stamp, data

    def _mapped_messages(
        self, ids: list[int], start_ns: int | None, stop_ns: int | None
    ) -> Iterator[tuple[int, int, memoryview]]:
        """(connection id, stamp, data view) in index order, as rosbags' ``Reader.messages``."""
        current: tuple[int, memoryview] | None = None
        bad: set[int] = set()
        for entry in heapq.merge(*(self._reader.indexes[i] for i in ids)):
            if start_ns is not None and entry.time < start_ns:
                continue
            if stop_ns is not None and entry.time >= stop_ns:
                break
            if entry.chunk_pos in bad:
                continue
            try:
                if current is None or current[0] != entry.chunk_pos:
                    if current is not None:
                        self._release(current[0])
                    current = None
                    current = (entry.chunk_pos, self._chunk_data(entry.chunk_pos))
                conn, data = _message_record(current[1], entry.offset)
            except READ_ERRORS as err:
                bad.add(entry.chunk_pos)
                self._lose_chunk(entry.chunk_pos, describe(err))
                continue
            yield conn, entry.time, data
        if current is not None:
            self._release(current[0])

    def _chunk_data(self, chunk_pos: int) -> memoryview:
        """The uncompressed records of the chunk at ``chunk_pos`` (a view of the map if stored plain)."""
        self._check_open()
        assert self._map is not None  # mapped sources only come here
        chunk = self._reader.chunks[chunk_pos]
        if chunk.datapos + chunk.datasize > len(self._map):
            raise ValueError(f"chunk at offset {chunk_pos} runs past the end of the file")
        raw = memoryview(self._map)[chunk.datapos : chunk.datapos + chunk.datasize]
        if chunk.decompressor is _STORED:
            return raw
        return memoryview(chunk.decompressor(bytes(raw)))

    def _lose_chunk(self, chunk_pos: int, reason: str) -> None:
        """Record a chunk found damaged while reading: its topics, counts and times from the index."""
        if chunk_pos in self._lost_at:
            return
        self._lost_at.add(chunk_pos)
        counts: dict[int, int] = {}
        times: list[int] = []
        for conn, entries in self._reader.indexes.items():
            for e in entries:
                if e.chunk_pos == chunk_pos:
                    counts[conn] = counts.get(conn, 0) + 1
                    times.append(e.time)
        topics = sorted(
            (LostTopic(self._conns[c].topic, n) for c, n in counts.items()), key=lambda t: t.topic
        )
        chunk = self._reader.chunks[chunk_pos]
        loss = Loss(
            str(self.path),
            chunk_pos,
            chunk.datapos + chunk.datasize - chunk_pos,
            reason,
            tuple(topics),
            min(times) if times else None,
            max(times) if times else None,
            exact=True,
        )
        self.losses.append(loss)
        LOGGER.warning(loss.describe())

    def _release(self, chunk_pos: int) -> None:
        """Unmap a read chunk's pages (they stay in the page cache) so resident memory stays bounded."""
        chunk = self._reader.chunks.get(chunk_pos)
        if self._map is None or chunk is None or not hasattr(self._map, "madvise"):
            return
        first = chunk.datapos - chunk.datapos % mmap.PAGESIZE
        end = min(chunk.datapos + chunk.datasize, len(self._map))
        self._map.madvise(mmap.MADV_DONTNEED, first, end - first)

    def _check_open(self) -> None:
        if self._closed:
            raise LogError(f"{self.path} is closed; read its messages inside the `with open_log(...)` block")

    def close(self) -> None:
        """Close the bag file. The mapping itself is released when the last message view into it is gone."""
        self._closed = True
        if isinstance(self._reader, Reader) and self._reader.bio is not None:
            self._reader.close()
        if self._file is not None:
            self._file.close()
        self._map = None


@dataclass
class _ScannedIndex:
    """What rosbags' Reader holds after ``open()``, rebuilt by scanning a bag without a usable index."""

    connections: list[Connection] = field(default_factory=list)
    indexes: dict[int, list[IndexData]] = field(default_factory=dict)
    chunks: dict[int, Chunk] = field(default_factory=dict)

    def messages(
        self, connections: Collection[Connection], start: int | None, stop: int | None
    ) -> Iterator[tuple[Connection, int, bytes]]:
        """Unused: scanned bags are always mapped (``Ros1BagSource._mapped_messages``)."""
        raise LogError("a scanned ROS 1 bag is read through its map")


def _connection(record: ros1_scan.ConnectionRecord, count: int) -> Connection:
    """A rosbags ``Connection`` from a connection record found by scanning."""
    f = record.fields
    latching = f.get("latching", b"").decode()
    return Connection(
        record.conn,
        record.topic,
        normalize_msgtype(f.get("type", b"").decode()),
        MessageDefinition(MessageDefinitionFormat.MSG, f.get("message_definition", b"").decode()),
        f.get("md5sum", b"").decode(),
        count,
        ConnectionExtRosbag1(
            f["callerid"].decode() if "callerid" in f else None, int(latching) if latching else None
        ),
        None,
    )


def _message_record(chunk: memoryview, offset: int) -> tuple[int, memoryview]:
    """(connection id, data view) of the message record at ``offset`` of an uncompressed chunk.

    Connection records met first are skipped, as rosbags does; anything else raises ValueError.
    """
    pos = offset
    end = len(chunk)
    while True:
        if pos + 4 > end:
            raise ValueError(f"record at chunk offset {pos} runs past its chunk")
        (header_len,) = _U32.unpack_from(chunk, pos)
        header_end = pos + 4 + header_len
        if header_end + 4 > end:
            raise ValueError(f"record header at chunk offset {pos} runs past its chunk")
        op, conn = _header_op_conn(chunk[pos + 4 : header_end])
        (data_len,) = _U32.unpack_from(chunk, header_end)
        data_start = header_end + 4
        if data_start + data_len > end:
            raise ValueError(f"record data at chunk offset {pos} runs past its chunk")
        if op == _OP_CONNECTION:
            pos = data_start + data_len
            continue
        if op != _OP_MSG_DATA or conn is None:
            raise ValueError(f"expected message data at chunk offset {offset}, found record op {op}")
        return conn, chunk[data_start : data_start + data_len]


def _header_op_conn(header: memoryview) -> tuple[int | None, int | None]:
    """The ``op`` and ``conn`` fields of a ROS 1 record header (``len name=value`` fields)."""
    op = conn = None
    pos, end = 0, len(header)
    while pos + 4 <= end:
        (field_len,) = _U32.unpack_from(header, pos)
        field = header[pos + 4 : pos + 4 + field_len]
        pos += 4 + field_len
        if field_len == 4 and field[:3] == b"op=":
            op = field[3]
        elif field_len == 9 and field[:5] == b"conn=":
            (conn,) = _U32.unpack_from(field, 5)
    return op, conn
