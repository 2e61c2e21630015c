"""Provenance of a run: tool and dependency versions, inputs with sizes and sha256, seed, command."""

from __future__ import annotations

import hashlib
import importlib.metadata
import platform
from collections.abc import Mapping, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from calibtool import __version__
from calibtool.errors import LogError, one_line

DEPENDENCIES: tuple[str, ...] = (
    "rosbags",
    "mcap",
    "gtsam",
    "open3d",
    "open3d-cpu",
    "kiss-icp",
    "numpy",
    "scipy",
    "pydantic",
    "matplotlib",
    "pyyaml",
)
_HASH_CHUNK_BYTES = 1 << 20


def build_provenance(
    inputs: Sequence[Path | str],
    seed: int | None,
    command: str | Sequence[str],
    extra_versions: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """Provenance of a run: tool and dependency versions, inputs with sizes and sha256, seed, command.

    A directory input (a rosbag2 folder) is listed file by file. ``command`` may be the argv list.
    ``extra_versions`` adds or overrides dependency versions. Raises :class:`LogError` for a missing input.
    """
    import shlex

    deps = dependency_versions()
    deps.update(extra_versions or {})
    records = [rec for p in inputs for rec in _input_records(Path(p))]
    return {
        "calibtool": __version__,
        "dependencies": deps,
        "inputs": records,
        "seed": seed,
        "command": command if isinstance(command, str) else shlex.join(command),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


def dependency_versions() -> dict[str, str | None]:
    """Installed version of each dependency (None if absent; only the installed open3d variant)."""
    out: dict[str, str | None] = {}
    for name in DEPENDENCIES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            if not name.startswith("open3d"):
                out[name] = None
    if "open3d" not in out and "open3d-cpu" not in out:
        out["open3d"] = None
    return out


def _input_records(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        raise LogError(f"input {path} not found; provenance needs every input log to exist")
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    return [
        {"path": str(f.resolve()), "size_bytes": f.stat().st_size, "sha256": sha256_file(f)} for f in files
    ]


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file, read in 1 MiB chunks."""
    h = hashlib.sha256()
    try:
        with path.open("rb") as f:
            for chunk in iter(lambda: f.read(_HASH_CHUNK_BYTES), b""):
                h.update(chunk)
    except OSError as err:
        raise LogError(one_line(f"cannot read input {path} for its hash: {err}")) from err
    return h.hexdigest()
