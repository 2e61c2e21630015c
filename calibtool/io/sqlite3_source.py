"""rosbag2 sqlite3 storage file (``.db3``) source, read-only through the standard library.

Read directly rather than through rosbags' ``Sqlite3Reader``, which refuses the whole file when one
row of ``message_definitions`` has an encoding it does not know (rosbag2 writes ``unknown`` for
types it found no definition of). Every schema version is read: topics, optional stored
definitions (schema 4 and later), and messages ordered by (timestamp, id).
"""

from __future__ import annotations

import sqlite3
import struct
from collections.abc import Collection, Iterator
from pathlib import Path
from urllib.request import pathname2url

from calibtool.io.loss import Loss
from calibtool.io.source import CDR, READ_ERRORS, Channel, RawMessage, describe, log_error

FIX_DB = "re-copy the file; a damaged database may be salvaged with `sqlite3 FILE .recover`"
_FORMATS = {"ros2msg": "msg", "ros2idl": "idl"}


class Sqlite3Source:
    """An opened ``.db3``: topics with counts and spans, messages in time order."""

    kind = "rosbag2 sqlite3 file"

    def __init__(self, path: Path, name: str | None = None) -> None:
        """Open ``path`` read-only (``immutable``: never writes, never creates a journal)."""
        self.path = path
        self.name = name or str(path)
        self.warnings: list[str] = []
        self.losses: list[Loss] = []  # sqlite damage is refused whole, never salvaged
        self._check_size()
        wal = path.with_name(path.name + "-wal")
        if wal.is_file() and wal.stat().st_size > 0:
            self.warnings.append(
                f"{self.name} has a non-empty {wal.name} (recording not closed cleanly); messages only in it "
                "are not read"
            )
        try:
            self._db = sqlite3.connect(
                f"file:{pathname2url(str(path.resolve()))}?mode=ro&immutable=1", uri=True
            )
        except READ_ERRORS as err:
            raise log_error(
                self.name, "a rosbag2 sqlite3 database", f"an unreadable file ({describe(err)})", FIX_DB
            ) from err
        try:
            self.channels = self._read_channels()
        except READ_ERRORS as err:
            self._db.close()
            raise log_error(
                self.name, "a rosbag2 sqlite3 database", f"a damaged database ({describe(err)})", FIX_DB
            ) from err
        except BaseException:
            self._db.close()
            raise

    def _check_size(self) -> None:
        """Refuse a file shorter than the page count its header records (a cut-short copy)."""
        with self.path.open("rb") as f:
            head = f.read(100)
        if len(head) < 100:
            raise log_error(self.name, "a rosbag2 sqlite3 database", f"a {len(head)}-byte file", FIX_DB)
        (page_size,) = struct.unpack_from(">H", head, 16)
        page_size = 65536 if page_size == 1 else page_size
        change, pages = struct.unpack_from(">II", head, 24)
        (valid_for,) = struct.unpack_from(">I", head, 92)
        size = self.path.stat().st_size
        if pages and valid_for == change and size < pages * page_size:
            found = (
                f"a truncated database ({size} bytes; its header records {pages} pages of {page_size} bytes)"
            )
            raise log_error(self.name, "a complete rosbag2 sqlite3 database", found, FIX_DB)

    def _tables(self) -> set[str]:
        rows = self._db.execute("SELECT name FROM sqlite_master WHERE type='table'").fetchall()
        return {r[0] for r in rows}

    def _read_channels(self) -> list[Channel]:
        tables = self._tables()
        if not {"messages", "topics"} <= tables:
            raise log_error(
                self.name,
                "a rosbag2 sqlite3 database with tables messages and topics",
                f"an sqlite3 database with tables {sorted(tables) or 'none'}",
                "pass a .db3 written by rosbag2",
            )
        definitions = self._definitions() if "message_definitions" in tables else {}
        columns = {r[1] for r in self._db.execute("PRAGMA table_info(topics)")}
        digest_col = "type_description_hash" if "type_description_hash" in columns else "''"
        topics = self._db.execute(
            f"SELECT id, name, type, serialization_format, {digest_col} FROM topics ORDER BY id"
        ).fetchall()
        stats = {
            r[0]: r[1:]
            for r in self._db.execute(
                "SELECT topic_id, COUNT(*), MIN(timestamp), MAX(timestamp) FROM messages GROUP BY topic_id"
            )
        }
        channels = []
        for tid, topic, msgtype, fmt, digest in topics:
            if fmt != CDR:
                self.warnings.append(
                    f"skipped topic {topic} of {self.name}: serialization {fmt!r} is not cdr"
                )
                continue
            count, start, end = stats.get(tid, (0, None, None))
            dformat, text = definitions.get(msgtype, ("", ""))
            channels.append(Channel(tid, topic, msgtype, CDR, text, dformat, count, start, end, digest or ""))
        return channels

    def _definitions(self) -> dict[str, tuple[str, str]]:
        """Stored definitions by type name: (format 'msg' | 'idl', text); types without one are left out."""
        out = {}
        rows = self._db.execute(
            "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"
        )
        for msgtype, encoding, text in rows:
            fmt = _FORMATS.get(encoding)
            if fmt and text:
                out[msgtype] = (fmt, text)
        return out

    def messages(
        self, keys: Collection[int], start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[RawMessage]:
        """Raw messages of topic ids ``keys`` ordered by (timestamp, row id), streamed by a cursor."""
        ids = sorted(keys)
        if not ids:
            return
        query = (
            f"SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({','.join('?' * len(ids))})"
        )
        args: list[int] = list(ids)
        if start_ns is not None:
            query += " AND timestamp >= ?"
            args.append(start_ns)
        if stop_ns is not None:
            query += " AND timestamp < ?"
            args.append(stop_ns)
        query += " ORDER BY timestamp, id"
        try:
            cursor = self._db.execute(query, args)
            for tid, stamp, data in cursor:
                yield stamp, tid, data
        except READ_ERRORS as err:
            raise log_error(
                self.name, "readable message rows", f"a damaged database ({describe(err)})", FIX_DB
            ) from err

    def close(self) -> None:
        """Close the database connection."""
        self._db.close()
