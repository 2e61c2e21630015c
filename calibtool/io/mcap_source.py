"""MCAP file source (bare ``.mcap`` or a rosbag2 mcap storage file), on the ``mcap`` library.

The ``mcap`` library parses the header and the summary (schemas, channels, chunk indexes).
Channels are classified here before any schema is parsed, so a file mixing ROS channels with
JSON / protobuf ones, or holding a service-event schema, stays readable. Counts and time spans
come from the message indexes (exact, 16 bytes per message). A file without a usable summary (cut
short by a power loss: no footer) is scanned record by record (``mcap_scan``); the chunks found
become its index, damaged ones are skipped and listed in ``losses``, as is an indexed chunk that
turns out damaged when read (its topics and counts then come from the index). The file is
memory-mapped: messages of uncompressed chunks are zero-copy views of the page cache, read in
log-time order across overlapping chunks (``heapq.merge`` over lazily loaded chunks), so memory
stays at a few chunks.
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

import numpy as np
from mcap.reader import SeekingReader
from mcap.records import Channel as McapChannel
from mcap.records import ChunkIndex, Schema

from calibtool.errors import LogError
from calibtool.io import mcap_scan
from calibtool.io.detect import MCAP_MAGIC
from calibtool.io.loss import Loss, LostTopic, ScanLosses
from calibtool.io.mcap_scan import Damage
from calibtool.io.source import CDR, LOGGER, READ_ERRORS, ROS1, Channel, RawMessage, describe, log_error

FIX_MCAP = "rebuild its index with `mcap recover FILE -o fixed.mcap` (mcap CLI), or re-copy the file"
_SCHEMA_FORMATS = {"ros2msg": "msg", "ros2idl": "idl", "omgidl": "idl", "ros1msg": "msg"}
_U32 = struct.Struct("<I")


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
        self.losses: list[Loss] = []
        self._lost_at: set[int] = set()
        self._chunks: list[ChunkIndex] = []
        self._indexed = False
        self._topics: dict[int, str] = {}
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
        complete = f.read(8) == MCAP_MAGIC
        self.profile = ""
        schemas: dict[int, Schema] = {}
        channels: dict[int, McapChannel] = {}
        if complete:
            try:
                f.seek(0)
                reader = SeekingReader(f)
                self.profile = reader.get_header().profile
                summary = reader.get_summary()
                self._chunks = list(summary.chunk_indexes) if summary else []
                schemas = dict(summary.schemas) if summary else {}
                channels = dict(summary.channels) if summary else {}
                if self._chunks and all(c.message_index_offsets for c in self._chunks) and channels:
                    self._indexed = True
                    self.channels = self._classify(schemas, channels, self._index_stats())
                    return
            except READ_ERRORS as err:
                why = f"summary or index unreadable ({describe(err)})"
                self.warnings.append(f"{self.name}: {why}; read by scanning its records")
                schemas, channels = {}, {}
        else:
            self.warnings.append(f"{self.name}: no footer (cut short); read by scanning its records")
        self.channels = self._classify(schemas, channels, self._scan(schemas, channels))

    def _classify(
        self, schemas: dict[int, Schema], channels: dict[int, McapChannel], stats: dict[int, _Stats]
    ) -> list[Channel]:
        """ROS channels as ``Channel``s; others are skipped with a warning (or refused if all are)."""
        self._topics = {cid: ch.topic for cid, ch in channels.items()}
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
        """Counts and spans by reading every record (files without a usable summary or index).

        Damaged regions become ``self.losses``. When every message is in a chunk, the chunks read
        become the index (``self._chunks``), so later reads go through the indexed path.
        """
        count: dict[int, int] = defaultdict(int)
        lo: dict[int, int] = {}
        hi: dict[int, int] = {}
        tracker = ScanLosses(self.name)
        chunks: list[ChunkIndex] = []
        loose = False
        for item in mcap_scan.scan(self._bytes(0, len(self._map or b"")), schemas, channels):
            if isinstance(item, str):
                self.profile = item
                continue
            if isinstance(item, Damage):
                tracker.damaged(item.offset, item.length, item.reason, item.cut_short)
                continue
            if not item.messages:
                continue
            stamps = [m[1] for m in item.messages]
            cids = {m[0] for m in item.messages}
            tracker.intact(min(stamps), max(stamps), cids)
            for cid, stamp, _ in item.messages:
                count[cid] += 1
                lo[cid] = min(lo.get(cid, 2**63), stamp)
                hi[cid] = max(hi.get(cid, -1), stamp)
            if item.chunk:
                chunks.append(_chunk_index(item, min(stamps), max(stamps), cids))
            else:
                loose = True
        self.losses = tracker.finish(lambda cid: channels[cid].topic if cid in channels else f"channel {cid}")
        self._lost_at = {loss.offset for loss in self.losses}
        if self.losses and not count:
            raise log_error(
                self.name,
                "an MCAP file with readable messages",
                f"no intact message ({self.losses[0].reason} at byte {self.losses[0].offset})",
                FIX_MCAP,
            )
        self._chunks = [] if loose else chunks
        self._indexed = bool(self._chunks)
        return {cid: _Stats(n, lo[cid], hi[cid]) for cid, n in count.items()}

    def _linear(self, keys: Collection[int]) -> Iterator[tuple[int, int, bytes | memoryview]]:
        """(channel id, log time, data) of intact records in file order (time order is checked)."""
        last = -1
        for item in mcap_scan.scan(self._bytes(0, len(self._map or b"")), {}, {}):
            if not isinstance(item, mcap_scan.Batch):
                continue  # damage was recorded in self.losses when the file was opened
            for cid, stamp, data in item.messages:
                if cid not in keys:
                    continue
                if stamp < last:
                    raise log_error(
                        self.name,
                        "an indexed MCAP or one written in time order",
                        "an unindexed MCAP with messages out of time order",
                        FIX_MCAP,
                    )
                last = stamp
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
                for cid, stamp, data in self._linear(wanted):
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
        """A chunk's messages sorted by log time, loaded only when the merge reaches its start time.

        A damaged chunk yields nothing and is recorded in ``self.losses`` (once).
        """
        yield ci.message_start_time, -1, b""
        record = self._bytes(ci.chunk_start_offset, ci.chunk_length)
        try:
            if len(record) != ci.chunk_length or record[0] != 0x06:
                raise ValueError(f"no chunk record at offset {ci.chunk_start_offset}")
            _, data, _ = mcap_scan.chunk_body(record, check_crc=ci.compression != "")
            messages = mcap_scan.chunk_messages(data, None, None)
        except READ_ERRORS as err:
            self._lose_chunk(ci, describe(err))
            return
        msgs = [
            (stamp, cid, payload) for cid, stamp, payload in messages if cid in wanted and lo <= stamp < hi
        ]
        msgs.sort(key=lambda m: m[0])
        yield from msgs
        self._release(ci.chunk_start_offset, ci.chunk_length)

    def _lose_chunk(self, ci: ChunkIndex, reason: str) -> None:
        """Record an indexed chunk found damaged while reading: its topics and counts from the index."""
        if ci.chunk_start_offset in self._lost_at:
            return
        self._lost_at.add(ci.chunk_start_offset)
        counts = self._chunk_counts(ci)
        lost = [
            LostTopic(self._topics.get(cid, f"channel {cid}"), None if counts is None else counts[cid])
            for cid in ci.message_index_offsets
        ]
        topics = tuple(sorted(lost, key=lambda t: t.topic))
        loss = Loss(
            self.name,
            ci.chunk_start_offset,
            ci.chunk_length,
            reason,
            topics,
            ci.message_start_time,
            ci.message_end_time,
            exact=counts is not None,
        )
        self.losses.append(loss)
        LOGGER.warning(loss.describe())

    def _chunk_counts(self, ci: ChunkIndex) -> dict[int, int] | None:
        """Messages per channel of a chunk from its message index (None when that is unreadable)."""
        if not ci.message_index_length:
            return None
        block_start = ci.chunk_start_offset + ci.chunk_length
        block = self._bytes(block_start, ci.message_index_length)
        out = {}
        for cid, offset in ci.message_index_offsets.items():
            pos = offset - block_start + 11
            if pos < 0 or pos + 4 > len(block):
                return None
            out[cid] = _U32.unpack_from(block, pos)[0] // 16
        return out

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


def _chunk_index(item: mcap_scan.Batch, first_ns: int, last_ns: int, cids: set[int]) -> ChunkIndex:
    """An index entry for a chunk found by scanning (no message index: channels map to 0)."""
    return ChunkIndex(
        message_start_time=first_ns,
        message_end_time=last_ns,
        chunk_start_offset=item.offset,
        chunk_length=item.length,
        message_index_offsets=dict.fromkeys(sorted(cids), 0),
        message_index_length=0,
        compression=item.compression,
        compressed_size=0,
        uncompressed_size=item.uncompressed_size,
    )
