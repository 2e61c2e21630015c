"""ROS 1 bag (format 2.0) source, on rosbags' own ROS 1 reader.

rosbags reads uncompressed, bz2 and lz4 chunks, and orders messages of unsorted chunks through
the per-connection index, one decompressed chunk at a time.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator
from pathlib import Path

from rosbags.rosbag1 import Reader

from calibtool.io.source import READ_ERRORS, ROS1, Channel, RawMessage, describe, log_error

FIX_REINDEX = "run `rosbag reindex` on a copy of it (ROS 1), or re-copy the file if it was cut short"


class Ros1BagSource:
    """An opened ROS 1 bag: connections from its index, messages in time order."""

    kind = "ROS 1 bag"

    def __init__(self, path: Path) -> None:
        """Open ``path`` and read its index (raises LogError when it is not a readable bag)."""
        self.path = path
        self.warnings: list[str] = []
        self._reader = Reader(path)
        try:
            self._reader.open()
        except READ_ERRORS as err:
            raise log_error(
                path, "an indexed ROS 1 bag v2.0", f"a damaged bag ({describe(err)})", FIX_REINDEX
            ) from err
        try:
            self.channels = self._channels()
        except BaseException:
            self._reader.close()
            raise
        self._conns = {c.id: c for c in self._reader.connections}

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
        it = self._reader.messages(connections=conns, start=start_ns, stop=stop_ns)
        while True:
            try:
                conn, stamp, data = next(it)
            except StopIteration:
                return
            except READ_ERRORS as err:
                raise log_error(
                    self.path, "readable ROS 1 chunks", f"a damaged chunk ({describe(err)})", FIX_REINDEX
                ) from err
            yield stamp, conn.id, data

    def close(self) -> None:
        """Close the bag file."""
        self._reader.close()
