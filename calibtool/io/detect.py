"""Tell which log format a path holds, from its content (magic bytes), not from its name."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from pathlib import Path

from calibtool.io.source import log_error

ROS1_MAGIC = b"#ROSBAG V"
ROS1_V2_MAGIC = b"#ROSBAG V2.0\n"
MCAP_MAGIC = b"\x89MCAP0\r\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"

EXPECTED = "a ROS 1 .bag, a rosbag2 directory, or a .db3 / .mcap file"


class LogKind(enum.Enum):
    """Closed set of log containers calibtool reads."""

    ROS1_BAG = "ROS 1 bag"
    ROSBAG2_DIR = "rosbag2 directory"
    SQLITE3 = "rosbag2 sqlite3 file"
    MCAP = "MCAP file"


@dataclass(frozen=True)
class Detected:
    """A path resolved to the container to open, and what was noticed on the way."""

    kind: LogKind
    path: Path
    warnings: tuple[str, ...] = field(default=())


def kind_from_head(head: bytes) -> LogKind | None:
    """The container kind from a file's first 16 bytes, or None when unknown."""
    if head.startswith(ROS1_MAGIC):
        return LogKind.ROS1_BAG
    if head.startswith(MCAP_MAGIC):
        return LogKind.MCAP
    if head.startswith(SQLITE_MAGIC):
        return LogKind.SQLITE3
    return None


def detect(path: Path) -> Detected:
    """Resolve ``path`` to a log container, or raise a one-line ``LogError`` saying why not.

    A ``metadata.yaml`` path stands for its directory. A directory without ``metadata.yaml``
    that holds exactly one log file is read as that file, with a warning.
    """
    if not path.exists():
        raise log_error(path, EXPECTED, "nothing at that path", "check the path and the working directory")
    if path.is_file() and path.name == "metadata.yaml":
        path = path.parent
    if path.is_dir():
        return _detect_dir(path)
    if not path.is_file():
        raise log_error(path, EXPECTED, "neither a file nor a directory", "pass the log file itself")
    try:
        size = path.stat().st_size
        with path.open("rb") as f:
            head = f.read(16)
    except OSError as err:
        raise log_error(
            path, "a readable file", f"an unreadable file ({err.strerror})", "check permissions"
        ) from err
    if size == 0:
        raise log_error(path, EXPECTED, "an empty file (0 bytes)", "re-copy or re-record the log")
    kind = kind_from_head(head)
    if kind is LogKind.ROS1_BAG and not head.startswith(ROS1_V2_MAGIC):
        version = head[len(ROS1_MAGIC) :].split(b"\n")[0].decode("ascii", "replace")
        raise log_error(
            path,
            "a ROS 1 bag of format version 2.0",
            f"a ROS 1 bag of version {version}",
            "convert it with `rosbag fix` or `rosbag filter in.bag out.bag True` from ROS 1",
        )
    if kind is None:
        if head.startswith(ZSTD_MAGIC):
            raise log_error(
                path,
                EXPECTED,
                "a zstd-compressed file",
                "pass the rosbag2 directory holding it (with metadata.yaml), or decompress it with `zstd -d`",
            )
        raise log_error(
            path, EXPECTED, f"a file of unknown format (starts with {head[:8]!r})", "pass a ROS log"
        )
    return Detected(kind, path)


def _detect_dir(path: Path) -> Detected:
    """A rosbag2 directory, or the single log file inside a directory without metadata.yaml."""
    if (path / "metadata.yaml").is_file():
        return Detected(LogKind.ROSBAG2_DIR, path)
    candidates: list[tuple[Path, LogKind]] = []
    for child in sorted(path.iterdir()):
        if child.is_file():
            with child.open("rb") as f:
                kind = kind_from_head(f.read(16))
            if kind is not None:
                candidates.append((child, kind))
    if len(candidates) == 1:
        only, kind = candidates[0]
        warning = f"{path} has no metadata.yaml; reading its only log file {only.name}"
        return Detected(kind, only, (warning,))
    if not candidates:
        raise log_error(
            path,
            "a rosbag2 directory with metadata.yaml, or a directory holding one log file",
            "a directory without metadata.yaml and without any .bag/.db3/.mcap file",
            "pass the log file or the rosbag2 directory itself",
        )
    names = ", ".join(c.name for c, _ in candidates)
    raise log_error(
        path,
        "a rosbag2 directory with metadata.yaml",
        f"a directory without metadata.yaml holding several log files ({names})",
        "pass the files you mean explicitly; several paths are read as one log merged in time",
    )
