"""Front-end cache: one sensor's measurements of one log, kept on disk for the next solve of it.

The plan-next loop solves every log recorded so far again after each new drive; without a cache
each solve runs KISS-ICP and the plane extraction again over the old logs, with the same result. An
entry is keyed by everything :func:`calibtool.pipeline.measure.measure_sensor` reads: the log's
content (sha256 of its files, not its path), its place in the solve (the random generator's seed),
the log's discovered setup, the effective configuration but its ``planning`` section, the guess,
clock shift, deskew extrinsic and deskew odometry bias it is measured with, and the tool's own
source and dependency versions. So a hit returns what measuring again would, to the bit. A log
whose reader lost a region is not stored (its losses come from reading it). An entry that cannot
be read is measured again and replaced.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import json
import os
import pickle
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel

from calibtool import __version__
from calibtool.errors import OutputError, one_line
from calibtool.result.provenance import dependency_versions

CACHE_VERSION = 1
"""Bumped when an entry's layout or the meaning of its key changes."""
SUFFIX = ".frontend.pkl"


def canonical(obj: Any) -> Any:
    """``obj`` as JSON-able data that is the same for equal values in every process.

    Arrays keep dtype, shape and bytes; floats their exact repr; pydantic models and dataclasses
    their fields; sets and dict keys are sorted. (Pickle bytes are not stable: a pydantic model
    pickles a set of field names, whose order depends on the process's hash seed.)
    """
    if isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        digest = hashlib.sha256(a.tobytes()).hexdigest()
        return {"dtype": a.dtype.str, "shape": list(a.shape), "sha256": digest}
    if isinstance(obj, BaseModel):
        return canonical(obj.model_dump(mode="python"))
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        fields = dataclasses.fields(obj)
        return {type(obj).__name__: {f.name: canonical(getattr(obj, f.name)) for f in fields}}
    if isinstance(obj, enum.Enum):
        return canonical(obj.value)
    if isinstance(obj, Mapping):
        return [[str(k), canonical(obj[k])] for k in sorted(obj, key=str)]
    if isinstance(obj, (set, frozenset)):
        return sorted((canonical(v) for v in obj), key=json.dumps)
    if isinstance(obj, (list, tuple)):
        return [canonical(v) for v in obj]
    if isinstance(obj, (bool, int, str)) or obj is None:
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (float, np.floating)):
        return repr(float(obj))
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"no canonical form for {type(obj).__name__}")


@functools.lru_cache(maxsize=1)
def code_digest() -> str:
    """sha256 of calibtool's own source (every .py and .c file of the package) and the versions of
    its dependencies: a cache written by other code is not read."""
    package = Path(__file__).resolve().parents[1]
    h = hashlib.sha256(json.dumps(dependency_versions(), sort_keys=True).encode())
    for f in sorted(p for p in package.rglob("*") if p.suffix in (".py", ".c") and p.is_file()):
        h.update(f.relative_to(package).as_posix().encode())
        h.update(hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()


def log_digest(path: Path, sha256_by_file: Mapping[str, str]) -> list[list[str]]:
    """The content of a log: (file name within it, sha256) per file, the hashes taken from
    ``sha256_by_file`` (by resolved path: the provenance's)."""
    path = Path(path)
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    out = []
    for f in files:
        name = f.relative_to(path).as_posix() if path.is_dir() else f.name
        out.append([name, sha256_by_file[str(f.resolve())]])
    return out


class FrontendCache:
    """Entries under ``root`` (created on the first store), one pickle per (log, sensor, inputs)."""

    def __init__(self, root: Path | str) -> None:
        self.root = Path(root)
        if self.root.exists() and not self.root.is_dir():
            raise OutputError(
                f"front-end cache {self.root} is a file, expected a directory; pass another --cache"
            )
        self.hits = 0
        self.misses = 0

    @staticmethod
    def key(
        digest: Sequence[Sequence[str]],
        log_index: int,
        sensor: str,
        setup: Any,
        cfg: BaseModel,
        guess: np.ndarray | None,
        time_shift_s: float,
        deskew_extrinsic: np.ndarray | None,
        deskew_odometry: Any = None,
    ) -> str:
        """Hex sha256 of everything the sensor's measurement depends on (see the module docstring)."""
        cfg_data = cfg.model_dump(mode="python", exclude={"planning"})
        parts = {
            "cache_version": CACHE_VERSION,
            "calibtool": __version__,
            "code": code_digest(),
            "log": [list(x) for x in digest],
            "log_index": log_index,
            "sensor": sensor,
            "setup": canonical(setup),
            "config": canonical(cfg_data),
            "guess": canonical(None if guess is None else np.asarray(guess, float)),
            "time_shift_s": canonical(float(time_shift_s)),
            "deskew": canonical(None if deskew_extrinsic is None else np.asarray(deskew_extrinsic, float)),
            "deskew_odometry": canonical(deskew_odometry),
        }
        return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()

    def _path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}{SUFFIX}"

    def load(self, key: str) -> Any | None:
        """The stored measurement, or None when there is none or it cannot be read."""
        try:
            with self._path(key).open("rb") as f:
                stored_key, value = pickle.load(f)
        except Exception:  # none yet, or a truncated or foreign entry: measured again and replaced
            stored_key = value = None
        if stored_key != key:
            self.misses += 1
            return None
        self.hits += 1
        return value

    def store(self, key: str, value: Any) -> None:
        """Write the entry atomically (a reader never sees half of one)."""
        p = self._path(key)
        tmp = p.with_name(f".{p.name}.{uuid.uuid4().hex[:8]}.tmp")
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            with tmp.open("wb") as f:
                pickle.dump((key, value), f, protocol=pickle.HIGHEST_PROTOCOL)
            os.replace(tmp, p)
        except OSError as err:
            tmp.unlink(missing_ok=True)
            raise OutputError(
                one_line(f"cannot write the front-end cache {self.root}: {err}; pass a writable --cache DIR")
            ) from err

    def describe(self) -> str:
        total = self.hits + self.misses
        return (
            f"front end: {self.hits} of {total} sensor measurements reused from the cache {self.root} "
            "(same log contents and settings)"
        )
