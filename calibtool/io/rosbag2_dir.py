"""rosbag2 directory source: ``metadata.yaml`` plus one or more storage files (split bags).

Storage files are opened by content (sqlite3 or MCAP), each with its own channel list, and their
messages merged in log-time order (ties in file order). zstd FILE compression is undone into a
temporary directory (streamed, removed on close); zstd MESSAGE compression per message. A
``metadata.yaml`` naming files that are not there is tolerated when the directory still holds the
data: the files present are read, with a warning.
"""

from __future__ import annotations

import dataclasses
import heapq
import tempfile
from collections.abc import Collection, Iterator
from pathlib import Path, PurePath

import yaml
import zstandard

from calibtool.io.detect import ZSTD_MAGIC, LogKind, kind_from_head
from calibtool.io.loss import Loss
from calibtool.io.mcap_source import McapSource
from calibtool.io.source import READ_ERRORS, Channel, RawMessage, Source, describe, log_error
from calibtool.io.sqlite3_source import Sqlite3Source

_KEY_SHIFT = 32
_EXPECTED = "a rosbag2 directory (metadata.yaml and its .db3/.mcap files)"
#: The safe loader, in C when PyYAML was built with libyaml (the pure-Python one costs ms per open).
_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class Rosbag2DirSource:
    """An opened rosbag2 directory: the union of its storage files' channels."""

    kind = "rosbag2 directory"

    def __init__(self, path: Path) -> None:
        """Open the directory's storage files (raises LogError when none can be read)."""
        self.path = path
        self.warnings: list[str] = []
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        self._storages: list[Source] = []
        meta = self._metadata()
        mode = str(meta.get("compression_mode") or "").lower()
        fmt = str(meta.get("compression_format") or "").lower()
        if mode in ("none",):
            mode = ""
        if mode and fmt != "zstd":
            raise log_error(
                path, "zstd compression", f"compression {fmt!r} ({mode})", "convert the bag to zstd or none"
            )
        self._message_zstd = mode == "message"
        try:
            for file in self._files(meta):
                self._storages.append(self._open_storage(file))
        except BaseException:
            self.close()
            raise
        self.channels = [_rekey(ch, i) for i, storage in enumerate(self._storages) for ch in storage.channels]
        for storage in self._storages:
            self.warnings.extend(storage.warnings)

    @property
    def losses(self) -> list[Loss]:
        """Damaged regions skipped in the storage files (they grow as damaged chunks are read)."""
        return [loss for storage in self._storages for loss in storage.losses]

    def _metadata(self) -> dict[str, object]:
        """The ``rosbag2_bagfile_information`` mapping, or {} (with a warning) when unreadable."""
        meta_path = self.path / "metadata.yaml"
        try:
            doc = yaml.load(meta_path.read_text(), Loader=_SAFE_LOADER)
            info = doc["rosbag2_bagfile_information"]
            if not isinstance(info, dict):
                raise TypeError("rosbag2_bagfile_information is not a mapping")
        except (OSError, yaml.YAMLError, KeyError, TypeError) as err:
            self.warnings.append(f"{meta_path} is unreadable ({describe(err)}); looking for storage files")
            return {}
        return info

    def _files(self, meta: dict[str, object]) -> list[Path]:
        """Storage files to read: those metadata.yaml names, or what the directory holds."""
        names = meta.get("relative_file_paths") or []
        named = [self.path / PurePath(str(n)).name for n in names] if isinstance(names, list) else []
        present = [p for p in named if p.is_file()]
        missing = [p.name for p in named if not p.is_file()]
        if named and not missing:
            return named
        if present:
            self.warnings.append(
                f"{self.path}/metadata.yaml lists missing file(s) {', '.join(missing)}; reading the "
                f"{len(present)} present"
            )
            return present
        candidates = [p for p in sorted(self.path.iterdir()) if p.is_file() and _is_storage(p)]
        if len(candidates) == 1:
            said = f"lists {', '.join(missing)}, which is missing" if missing else "names no storage file"
            self.warnings.append(f"{self.path}/metadata.yaml {said}; reading {candidates[0].name} instead")
            return candidates
        found = ", ".join(p.name for p in candidates) or "no .db3/.mcap file"
        raise log_error(
            self.path,
            _EXPECTED,
            f"metadata.yaml naming {', '.join(missing) or 'no files'} and the directory holding {found}",
            "restore the files or fix relative_file_paths in metadata.yaml",
        )

    def _open_storage(self, file: Path) -> Source:
        name = f"{self.path}/{file.name}"
        if _head(file).startswith(ZSTD_MAGIC):
            file = self._decompress(file)
        kind = kind_from_head(_head(file))
        if kind is LogKind.SQLITE3:
            return Sqlite3Source(file, name)
        if kind is LogKind.MCAP:
            return McapSource(file, name)
        raise log_error(name, "a sqlite3 or MCAP storage file", "a file of another format", "re-copy the bag")

    def _decompress(self, file: Path) -> Path:
        """Stream-decompress a zstd FILE-compressed storage file into a temporary directory."""
        if self._tmp is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="calibtool-")
        out = Path(self._tmp.name) / file.with_suffix("").name
        try:
            with file.open("rb") as src, out.open("wb") as dst:
                zstandard.ZstdDecompressor().copy_stream(src, dst)
        except READ_ERRORS as err:
            raise log_error(
                file,
                "a zstd-compressed storage file",
                f"damaged zstd data ({describe(err)})",
                "re-copy the bag",
            ) from err
        return out

    def messages(
        self, keys: Collection[int], start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[RawMessage]:
        """Raw messages of channels ``keys`` from every storage file, merged in log-time order."""
        per_file: dict[int, list[int]] = {}
        for key in keys:
            per_file.setdefault(key >> _KEY_SHIFT, []).append(key & ((1 << _KEY_SHIFT) - 1))
        iters = [
            _shifted(self._storages[i].messages(local, start_ns, stop_ns), i)
            for i, local in sorted(per_file.items())
        ]
        merged = heapq.merge(*iters, key=lambda m: m[0])
        if not self._message_zstd:
            yield from merged
            return
        dctx = zstandard.ZstdDecompressor()
        for stamp, key, data in merged:
            try:
                raw = dctx.decompressobj().decompress(data)
            except zstandard.ZstdError as err:
                raise log_error(
                    self.path,
                    "zstd-compressed messages",
                    f"damaged data ({describe(err)})",
                    "re-copy the bag",
                ) from err
            yield stamp, key, raw

    def close(self) -> None:
        """Close the storage files and remove decompressed copies."""
        for storage in self._storages:
            storage.close()
        self._storages = []
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None


def _head(path: Path) -> bytes:
    with path.open("rb") as f:
        return f.read(16)


def _is_storage(path: Path) -> bool:
    head = _head(path)
    return kind_from_head(head) in (LogKind.SQLITE3, LogKind.MCAP) or head.startswith(ZSTD_MAGIC)


def _rekey(ch: Channel, index: int) -> Channel:
    return dataclasses.replace(ch, key=(index << _KEY_SHIFT) | ch.key)


def _shifted(it: Iterator[RawMessage], index: int) -> Iterator[RawMessage]:
    base = index << _KEY_SHIFT
    for stamp, key, data in it:
        yield stamp, base | key, data
