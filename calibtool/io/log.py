"""One reading API over ROS 1 bags, rosbag2 directories and bare ``.db3`` / ``.mcap`` files.

``open_log(paths)`` opens one log made of one or several files / directories (split bags, a robot's
per-sensor bags), merged in log-time order. ``Log.topics`` comes from indexes and metadata only;
``Log.messages`` streams decoded records (``PointCloud``, ``Odometry``, ``JointState``, ``Imu``, and
``list[TransformStamped]`` per TF message; a ``sensor_msgs/LaserScan`` gives a ``PointCloud`` in
its frame, z = 0) one message at a time. What was skipped or repaired on the way is listed in
``Log.warnings`` (and logged on the ``calibtool.io`` logger), counted per topic and reason in
``Log.skipped`` / ``Log.repaired`` for messages that were read but gave no record; what a damaged
file lost (a file cut short, an unreadable chunk) is in ``Log.losses``, one ``Loss`` per region.
"""

from __future__ import annotations

import heapq
import struct
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from rosbags.serde import SerdeError
from rosbags.typesys.msg import normalize_msgtype

from calibtool.errors import LogError
from calibtool.io.decode import (
    DECODED_TYPES,
    LASER_SCAN,
    LEGACY_TF_MESSAGE,
    POINTCLOUD2,
    STAMPED_DECODERS,
    TF_MESSAGE,
    TF_TYPES,
    Record,
    decode_tf,
    header_stamp_ns,
    is_static_tf_topic,
)
from calibtool.io.detect import LogKind, detect
from calibtool.io.laserscan import ScanSkippedError, laserscan_from_msg
from calibtool.io.loss import Loss
from calibtool.io.mcap_source import McapSource
from calibtool.io.pointcloud2_cdr import has_standard_pointcloud2, parse_pointcloud2_cdr
from calibtool.io.ros1 import Ros1BagSource
from calibtool.io.rosbag2_dir import Rosbag2DirSource
from calibtool.io.source import CDR, LOGGER, Channel, Source, describe, normalize_frame
from calibtool.io.sqlite3_source import Sqlite3Source
from calibtool.io.tf_buffer import DEFAULT_TOLERANCE_NS, TfBuffer
from calibtool.io.typestore import build_type_support
from calibtool.model import TopicInfo

PathLike = Path | str
_DESERIALIZE_ERRORS = (SerdeError, struct.error, ValueError, IndexError, KeyError, AssertionError)
_OPENERS: dict[LogKind, Callable[[Path], Source]] = {
    LogKind.ROS1_BAG: Ros1BagSource,
    LogKind.ROSBAG2_DIR: Rosbag2DirSource,
    LogKind.SQLITE3: Sqlite3Source,
    LogKind.MCAP: McapSource,
}


@dataclass(frozen=True)
class _Route:
    """How to turn one channel's raw messages into records."""

    topic: str
    msgtype: str
    deserialize: Callable[[Any, str], Any]
    #: A faster parse of the messages calibtool decodes; None means "let ``deserialize`` decide".
    parse: Callable[[Any], Any | None] | None = None


def open_log(paths: PathLike | Sequence[PathLike]) -> Log:
    """Open a log made of ``paths`` (files and rosbag2 directories, read merged in time order).

    Use as a context manager (``with open_log(p) as log:``) or call ``close()``. Raises a one-line
    ``LogError`` for a missing, empty, truncated or unrecognized input; never modifies inputs.
    """
    items = [paths] if isinstance(paths, (str, Path)) else list(paths)
    if not items:
        raise LogError("no log given: expected at least one .bag, rosbag2 directory, .db3 or .mcap path")
    return Log([Path(p) for p in items])


class Log:
    """An opened log; see ``open_log``."""

    def __init__(self, paths: Sequence[Path]) -> None:
        """Open every path (closing those already opened when one fails)."""
        self.paths = tuple(paths)
        self._static_warnings: list[str] = []
        self._sources: list[Source] = []
        self._routes: dict[tuple[int, int], _Route] = {}
        self._bad: Counter[str] = Counter()
        self._first_error: dict[str, str] = {}
        self._zero_stamp: set[str] = set()
        self._skipped: dict[str, Counter[str]] = {}
        self._repaired: dict[str, Counter[str]] = {}
        self._closed_losses: list[Loss] = []
        try:
            self._open_all()
        except BaseException:
            self.close()
            raise
        self.topics: dict[str, TopicInfo] = self._topic_infos()
        for w in self._static_warnings:
            LOGGER.warning(w)
        for loss in self.losses:
            LOGGER.warning(loss.describe(self.start_ns))

    def _open_all(self) -> None:
        seen: set[Path] = set()
        for path in self.paths:
            found = detect(path)
            if found.path.resolve() in seen:
                self._static_warnings.append(f"{path} is given twice; read once")
                continue
            seen.add(found.path.resolve())
            self._static_warnings.extend(found.warnings)
            source = _OPENERS[found.kind](found.path)
            self._sources.append(source)
            self._static_warnings.extend(source.warnings)
            support = build_type_support(source.channels, str(found.path))
            self._static_warnings.extend(support.warnings)
            index = len(self._sources) - 1
            store = support.typestore
            direct_pointcloud2 = has_standard_pointcloud2(store)
            for ch in source.channels:
                msgtype = support.msgtypes.get(ch.key)
                if msgtype is not None:
                    fn = store.deserialize_cdr if ch.encoding == CDR else store.deserialize_ros1
                    direct = ch.encoding == CDR and msgtype == POINTCLOUD2 and direct_pointcloud2
                    parse = parse_pointcloud2_cdr if direct else None
                    self._routes[(index, ch.key)] = _Route(ch.topic, msgtype, fn, parse)

    def _channels(self) -> Iterator[tuple[int, Channel, _Route]]:
        for i, source in enumerate(self._sources):
            for ch in source.channels:
                route = self._routes.get((i, ch.key))
                if route is not None:
                    yield i, ch, route

    def _topic_infos(self) -> dict[str, TopicInfo]:
        """Per-topic type, count and log-time span from the channels (one type per topic)."""
        grouped: dict[str, list[tuple[int, Channel, _Route]]] = {}
        for item in self._channels():
            grouped.setdefault(item[2].topic, []).append(item)
        infos = {}
        for topic in sorted(grouped):
            items = grouped[topic]
            counts = Counter[str]()
            for _, ch, route in items:
                counts[route.msgtype] += ch.count + 1
            msgtype = counts.most_common(1)[0][0]
            for i, ch, route in items:
                if route.msgtype != msgtype:
                    del self._routes[(i, ch.key)]
                    self._static_warnings.append(
                        f"skipped channel {topic} ({route.msgtype}): the topic's other channels "
                        f"carry {msgtype}"
                    )
            kept = [ch for i, ch, route in items if route.msgtype == msgtype]
            starts = [ch.start_ns for ch in kept if ch.start_ns is not None]
            ends = [ch.end_ns for ch in kept if ch.end_ns is not None]
            infos[topic] = TopicInfo(
                topic=topic,
                msgtype=msgtype,
                count=sum(ch.count for ch in kept),
                start_ns=min(starts) if starts else None,
                end_ns=max(ends) if ends else None,
                extra={"connections": len(kept)},
            )
        return infos

    # -- properties ---------------------------------------------------------------------------

    @property
    def warnings(self) -> list[str]:
        """What was skipped or repaired while opening and reading, one line each."""
        out = list(self._static_warnings)
        for topic, n in sorted(self._bad.items()):
            out.append(
                f"topic {topic}: {n} message(s) could not be deserialized and were skipped "
                f"(first: {self._first_error[topic]})"
            )
        for topic in sorted(self._zero_stamp):
            out.append(f"topic {topic}: header stamps are zero; the log time is used instead")
        for topic, counts in sorted(self._skipped.items()):
            reasons = "; ".join(f"{n} with {why}" for why, n in sorted(counts.items()))
            out.append(
                f"topic {topic}: {sum(counts.values())} message(s) gave no data and were skipped ({reasons})"
            )
        for topic, counts in sorted(self._repaired.items()):
            for why, n in sorted(counts.items()):
                out.append(f"topic {topic}: {n} message(s): {why}")
        origin = self.start_ns
        out += [loss.describe(origin) for loss in self.losses]
        return out

    @property
    def skipped(self) -> dict[str, dict[str, int]]:
        """Per topic, per reason: messages read so far that gave no record (a scan without a valid
        range, say); each topic also has a line in ``warnings``."""
        return {t: dict(sorted(c.items())) for t, c in sorted(self._skipped.items())}

    @property
    def repaired(self) -> dict[str, dict[str, int]]:
        """Per topic, per repair: messages read so far that were decoded after a repair (a scan's
        ``range_max`` 0 read as no upper limit, say); each repair also has a line in ``warnings``."""
        return {t: dict(sorted(c.items())) for t, c in sorted(self._repaired.items())}

    @property
    def losses(self) -> list[Loss]:
        """Damaged regions skipped so far, per file, in the order found (see ``calibtool.io.Loss``).

        Regions found when opening (a file cut short, a chunk that does not decompress) are here
        at once; a damaged chunk of an indexed file is added when a read reaches it. Each also
        has its line in ``warnings``. Empty for an intact log; kept after ``close()``.
        """
        return [*self._closed_losses, *(loss for source in self._sources for loss in source.losses)]

    @property
    def start_ns(self) -> int | None:
        """Log time of the first message, ns (None for an empty log)."""
        starts = [t.start_ns for t in self.topics.values() if t.start_ns is not None]
        return min(starts) if starts else None

    @property
    def end_ns(self) -> int | None:
        """Log time of the last message, ns (None for an empty log)."""
        ends = [t.end_ns for t in self.topics.values() if t.end_ns is not None]
        return max(ends) if ends else None

    @property
    def message_count(self) -> int:
        """Number of messages on readable topics."""
        return sum(t.count for t in self.topics.values())

    def topics_of_type(self, msgtype: str) -> list[str]:
        """Topics carrying ``msgtype`` (``pkg/msg/Name`` or ``pkg/Name``), sorted."""
        wanted = set(_expand_types([msgtype]))
        return [t for t, info in self.topics.items() if info.msgtype in wanted]

    # -- reading ------------------------------------------------------------------------------

    def messages(
        self,
        topics: Iterable[str] | None = None,
        types: Iterable[str] | None = None,
        start_ns: int | None = None,
        stop_ns: int | None = None,
    ) -> Iterator[Record]:
        """Decoded records of ``topics`` / ``types`` (default: all decodable), in log-time order.

        Log time ``start_ns <= t < stop_ns``. Ties keep path order, then each file's order. A
        message that cannot be deserialized is skipped and counted in ``warnings``, a LaserScan
        that gives no point too (and in ``skipped``); a malformed PointCloud2 raises LogError
        naming the topic.
        """
        selected = self._select(
            [topics] if isinstance(topics, str) else topics, [types] if isinstance(types, str) else types
        )
        routes = {k: r for k, r in self._routes.items() if r.topic in selected}
        iters = []
        for i, source in enumerate(self._sources):
            keys = [key for (src, key) in routes if src == i]
            if keys:
                iters.append(_tagged(source.messages(keys, start_ns, stop_ns), i))
        for stamp, i, key, data in heapq.merge(*iters, key=lambda m: m[0]):
            route = routes[(i, key)]
            msg = route.parse(data) if route.parse is not None else None
            if msg is None:
                msg = self._deserialize(route, data)
            if msg is None:
                continue
            try:
                record = self._record(route, msg, stamp)
            except (AttributeError, TypeError) as err:  # a damaged definition renamed a field
                self._note_bad(route, err)
                continue
            except ScanSkippedError as skip:
                self._count(self._skipped, route.topic, skip.reason)
                continue
            yield record

    def _select(self, topics: Iterable[str] | None, types: Iterable[str] | None) -> set[str]:
        """Topics to read, validating the caller's choice against the log."""
        wanted_types = set(_expand_types(types)) if types is not None else None
        if topics is None:
            return {
                t
                for t, info in self.topics.items()
                if info.msgtype in DECODED_TYPES and (wanted_types is None or info.msgtype in wanted_types)
            }
        chosen = set()
        for topic in topics:
            info = self.topics.get(topic)
            if info is None:
                raise LogError(self._missing_topic_message(topic, wanted_types))
            if info.msgtype not in DECODED_TYPES:
                raise LogError(
                    f"topic {topic} in {self._name()} carries {info.msgtype}; calibtool decodes "
                    f"{', '.join(DECODED_TYPES)}"
                )
            if wanted_types is None or info.msgtype in wanted_types:
                chosen.add(topic)
        return chosen

    def _missing_topic_message(self, topic: str, wanted_types: set[str] | None) -> str:
        candidates = [
            t
            for t, info in self.topics.items()
            if info.msgtype in (wanted_types if wanted_types is not None else set(DECODED_TYPES))
        ]
        return (
            f"topic {topic} not in {self._name()}; readable topics there: {', '.join(candidates) or 'none'}"
        )

    def _name(self) -> str:
        return ", ".join(str(p) for p in self.paths)

    def _deserialize(self, route: _Route, data: bytes | memoryview) -> Any | None:
        try:
            return route.deserialize(memoryview(data), route.msgtype)
        except _DESERIALIZE_ERRORS as err:
            self._note_bad(route, err)
            return None

    def _note_bad(self, route: _Route, err: BaseException) -> None:
        """Count a message that could not be turned into a record (its first error is kept)."""
        if route.topic not in self._first_error:
            self._first_error[route.topic] = describe(err)
            LOGGER.warning("topic %s: cannot deserialize a message (%s)", route.topic, describe(err))
        self._bad[route.topic] += 1

    def _count(self, table: dict[str, Counter[str]], topic: str, reason: str, n: int = 1) -> None:
        counts = table.setdefault(topic, Counter())
        if reason not in counts:
            LOGGER.warning("topic %s: %s", topic, reason)
        counts[reason] += n

    def _record(self, route: _Route, msg: Any, log_ns: int) -> Record:
        if route.msgtype in TF_TYPES:
            return decode_tf(msg, is_static_tf_topic(route.topic))
        stamp_ns = header_stamp_ns(msg.header)
        if stamp_ns == 0:
            if route.topic not in self._zero_stamp:
                self._zero_stamp.add(route.topic)
                LOGGER.warning("topic %s: header stamps are zero; using log time", route.topic)
            stamp_ns = log_ns
        if route.msgtype == LASER_SCAN:
            notes: Counter[str] = Counter()
            try:
                return laserscan_from_msg(
                    msg, route.topic, stamp_ns, normalize_frame(msg.header.frame_id), notes
                )
            finally:
                for why, n in notes.items():
                    self._count(self._repaired, route.topic, why, n)
        return STAMPED_DECODERS[route.msgtype](msg, route.topic, stamp_ns)

    def first_message(self, topic: str) -> Any | None:
        """The first message of ``topic`` as rosbags deserializes it (any type), or None if empty."""
        if topic not in self.topics:
            raise LogError(self._missing_topic_message(topic, None))
        routes = {k: r for k, r in self._routes.items() if r.topic == topic}
        iters = [_tagged(self._sources[i].messages([key]), i) for (i, key) in routes]
        for _, i, key, data in heapq.merge(*iters, key=lambda m: m[0]):
            msg = self._deserialize(routes[(i, key)], data)
            if msg is not None:
                return msg
        return None

    def frame_id(self, topic: str) -> str | None:
        """``header.frame_id`` of the topic's first message (None: empty topic or no header)."""
        msg = self.first_message(topic)
        header = getattr(msg, "header", None)
        return normalize_frame(header.frame_id) if header is not None else None

    def load_tf(self, tolerance_ns: int = DEFAULT_TOLERANCE_NS) -> TfBuffer:
        """Every TF edge of the log (``tf2_msgs/TFMessage`` and legacy ``tf/tfMessage`` topics)."""
        buffer = TfBuffer(tolerance_ns)
        if self.topics_of_type(TF_MESSAGE) or self.topics_of_type(LEGACY_TF_MESSAGE):
            for record in self.messages(types=TF_TYPES):
                buffer.add_all(record)  # type: ignore[arg-type]
        return buffer

    # -- lifetime -----------------------------------------------------------------------------

    def close(self) -> None:
        """Close every file (idempotent)."""
        sources, self._sources = self._sources, []
        self._closed_losses += [loss for source in sources for loss in source.losses]
        for source in sources:
            source.close()

    def __enter__(self) -> Log:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def _expand_types(types: Iterable[str]) -> list[str]:
    """Canonical type names; asking for TF means both TF message types."""
    out: list[str] = []
    for t in types:
        name = normalize_msgtype(t)
        out.extend(TF_TYPES if name in TF_TYPES else [name])
    return out


def _tagged(it: Iterator[tuple[int, int, Any]], index: int) -> Iterator[tuple[int, int, int, Any]]:
    for stamp, key, data in it:
        yield stamp, index, key, data
