"""What a damaged log lost: one ``Loss`` per unreadable region (a bad chunk, a file cut short).

Sources read around damage instead of refusing the whole file: a chunk that fails to decompress,
fails its CRC or holds a record running past its end is skipped, and a file cut short is read up to
the last intact chunk. Each skipped region becomes a ``Loss``. ``Log.losses`` lists them for a
caller to put in its own notes; ``Log.warnings`` has one line per loss (``Loss.describe``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from calibtool.errors import one_line


@dataclass(frozen=True)
class LostTopic:
    """Messages of one topic in a lost region: ``messages`` is exact (from the file's index) or None."""

    topic: str
    messages: int | None


@dataclass(frozen=True)
class Loss:
    """One unreadable region of a log file and what it held.

    file: the file as named in messages (a rosbag2 storage file is ``DIR/NAME.mcap``).
    offset: byte offset of the first unreadable record. length: bytes skipped (to the next intact
    record, or to the end of the file when it was cut short).
    reason: why it is unreadable, one line (``zstd: ...``, ``CRC mismatch``, ``file ends inside ...``).
    topics: the topics whose messages were lost, sorted, each with its count when ``exact``.
    after_ns / before_ns: every lost message has ``after_ns <= log time <= before_ns`` (ns since the
    epoch). With an index (``exact``) they are the damaged chunk's own first/last time; without,
    they are the last intact message time before the region and the first after it, and None where
    no intact message bounds that side (the region starts the file, or the file ends in it).
    exact: True when topics and counts come from the file's index; False when the index is gone
    and ``topics`` are those recorded in the intact chunks on either side of the region (a topic
    listed may have had no message in it; counts are None).
    """

    file: str
    offset: int
    length: int
    reason: str
    topics: tuple[LostTopic, ...]
    after_ns: int | None
    before_ns: int | None
    exact: bool
    cut_short: bool = False

    @property
    def messages(self) -> int | None:
        """Lost messages over all topics (None when not known)."""
        counts = [t.messages for t in self.topics]
        return sum(c for c in counts if c is not None) if counts and None not in counts else None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready data: the fields above, ``topics`` as ``[{"topic", "messages"}]``."""
        return {
            "file": self.file,
            "offset": self.offset,
            "length": self.length,
            "reason": self.reason,
            "topics": [{"topic": t.topic, "messages": t.messages} for t in self.topics],
            "after_ns": self.after_ns,
            "before_ns": self.before_ns,
            "exact": self.exact,
            "cut_short": self.cut_short,
        }

    def describe(self, origin_ns: int | None = None) -> str:
        """One line: where, why, which topics, and when (s after ``origin_ns``, or since the epoch)."""
        what = "cut short" if self.cut_short else f"{self.length} bytes unreadable"
        names = ", ".join(
            t.topic if t.messages is None else f"{t.topic} ({t.messages} msgs)" for t in self.topics
        )
        lost = f"lost {names}" if names else "lost messages of unknown topics"
        return one_line(
            f"{self.file}: {what} at byte {self.offset} ({self.reason}); {lost} {self.span(origin_ns)}"
        )

    def span(self, origin_ns: int | None = None) -> str:
        """``between 12.3 s and 13.1 s`` / ``after 12.3 s`` / ``before 1.0 s`` / ``at unknown times``."""
        origin = origin_ns or 0

        def sec(ns: int) -> str:
            return f"{(ns - origin) / 1e9:.3f} s"

        if self.after_ns is not None and self.before_ns is not None:
            return f"between {sec(self.after_ns)} and {sec(self.before_ns)}"
        if self.after_ns is not None:
            return f"after {sec(self.after_ns)}"
        if self.before_ns is not None:
            return f"before {sec(self.before_ns)}"
        return "at unknown times"


@dataclass
class _Pending:
    offset: int
    length: int
    reason: str
    cut_short: bool
    after_ns: int | None
    channels: set[int] = field(default_factory=set)
    before_ns: int | None = None


class ScanLosses:
    """Losses met while scanning a file without its index, bounded by the intact chunks around them.

    Feed it the scan in file order: ``intact`` for each readable chunk, ``damaged`` for each
    skipped region; ``finish`` names the channels once every channel record has been seen.
    """

    def __init__(self, file: str) -> None:
        """Start a scan of ``file`` (its name in messages)."""
        self.file = file
        self._done: list[_Pending] = []
        self._open: list[_Pending] = []
        self._last_ns: int | None = None
        self._last_channels: set[int] = set()

    def intact(self, first_ns: int, last_ns: int, channels: Iterable[int]) -> None:
        """A readable chunk with messages at ``first_ns..last_ns`` on ``channels``."""
        chans = set(channels)
        for p in self._open:
            p.before_ns = first_ns
            p.channels |= chans
        self._done += self._open
        self._open = []
        self._last_ns = last_ns if self._last_ns is None else max(self._last_ns, last_ns)
        self._last_channels = chans

    def damaged(self, offset: int, length: int, reason: str, cut_short: bool = False) -> None:
        """A skipped region of ``length`` bytes at ``offset``."""
        self._open.append(
            _Pending(offset, length, reason, cut_short, self._last_ns, set(self._last_channels))
        )

    def finish(self, topic_of: Callable[[int], str]) -> list[Loss]:
        """The losses, with channel ids turned into topic names by ``topic_of``."""
        out = []
        for p in [*self._done, *self._open]:
            topics = tuple(LostTopic(t, None) for t in sorted({topic_of(c) for c in p.channels}))
            out.append(
                Loss(
                    self.file,
                    p.offset,
                    p.length,
                    p.reason,
                    topics,
                    p.after_ns,
                    p.before_ns,
                    False,
                    p.cut_short,
                )
            )
        return out


@dataclass(frozen=True)
class Damage:
    """What a scan of a damaged file found: ``length`` unreadable bytes at ``offset``;
    ``cut_short`` when the file ends inside them; ``index_only`` when it ends in a ROS 1 bag's
    index section (connection / chunk info records), where no message is lost."""

    offset: int
    length: int
    reason: str
    cut_short: bool = False
    index_only: bool = False
