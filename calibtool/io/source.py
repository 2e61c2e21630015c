"""What every log format adapter provides: channels from the index, raw messages in time order.

A *source* is one file or rosbag2 directory. It lists its channels (one per ROS 1 connection,
MCAP channel or rosbag2 topic row) with counts and time spans read from indexes or metadata,
and streams raw serialized messages in log-time order. Decoding happens in ``log.py``.
"""

from __future__ import annotations

import logging
import sqlite3
import struct
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import zstandard
from mcap.exceptions import McapError
from rosbags.rosbag1 import ReaderError as Ros1ReaderError
from rosbags.rosbag2 import ReaderError as Ros2ReaderError

from calibtool.errors import LogError, one_line
from calibtool.io.loss import Loss

LOGGER = logging.getLogger("calibtool.io")
LOGGER.addHandler(logging.NullHandler())

#: Serialization of a channel's messages.
CDR = "cdr"
ROS1 = "ros1"

#: What third-party readers raise on damaged input. ``AssertionError`` is here because rosbags'
#: ROS 1 reader asserts on index records; ``RuntimeError`` is what lz4 raises on bad frames.
READ_ERRORS: tuple[type[BaseException], ...] = (
    Ros1ReaderError,
    Ros2ReaderError,
    McapError,
    zstandard.ZstdError,
    sqlite3.Error,
    struct.error,
    AssertionError,
    OSError,
    EOFError,
    ValueError,
    KeyError,
    IndexError,
    RuntimeError,
    MemoryError,
)

#: A raw message: (log time ns, channel key, serialized bytes).
RawMessage = tuple[int, int, "bytes | memoryview"]


@dataclass(frozen=True)
class Channel:
    """One connection / channel of a log file, before any deserialization.

    key: source-local identifier used to ask the source for this channel's messages.
    msgtype: ROS 2 style type name (``sensor_msgs/msg/PointCloud2``).
    encoding: ``"cdr"`` (ROS 2) or ``"ros1"``.
    definition: the message definition text stored in the file ('' when none).
    definition_format: ``"msg"``, ``"idl"`` or '' when the file carries no definition.
    count: number of messages (from the index). start_ns / end_ns: log time of the first and last
    message, ns, or None when the channel is empty.
    digest: md5 (ROS 1) or RIHS01 hash (ROS 2) as stored, '' when none.
    """

    key: int
    topic: str
    msgtype: str
    encoding: str
    definition: str
    definition_format: str
    count: int
    start_ns: int | None
    end_ns: int | None
    digest: str = ""


class Source(Protocol):
    """One opened log file or rosbag2 directory."""

    path: Path
    kind: str
    channels: list[Channel]
    warnings: list[str]

    @property
    def losses(self) -> list[Loss]:
        """Damaged regions skipped so far (found when opening, or when a damaged chunk is read)."""
        ...

    def messages(
        self, keys: Collection[int], start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[RawMessage]:
        """Raw messages of the channels ``keys`` with ``start_ns <= t < stop_ns``, in log-time order."""
        ...

    def close(self) -> None:
        """Release files and temporary data."""
        ...


def log_error(path: Path | str, expected: str, found: str, fix: str) -> LogError:
    """A one-line ``LogError``: "PATH: expected ..., found ...; fix: ..."."""
    return LogError(one_line(f"{path}: expected {expected}, found {found}; fix: {fix}"))


def describe(err: BaseException) -> str:
    """Short one-line description of a third-party exception for an error message."""
    text = one_line(str(err)) or "no detail"
    if len(text) > 200:
        text = text[:197] + "..."
    return f"{type(err).__name__}: {text}"


def normalize_frame(frame_id: str) -> str:
    """TF frame name without the leading slash ROS 1 tf allowed (``/world`` -> ``world``)."""
    return frame_id.lstrip("/")
