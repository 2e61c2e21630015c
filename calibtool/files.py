"""Reading YAML files and writing files atomically, with one-line errors (no heavy imports)."""

from __future__ import annotations

import os
import shutil
import tempfile
import uuid
from pathlib import Path
from typing import Any

import yaml

from calibtool.errors import CalibtoolError, OutputError, one_line


def load_yaml(path: Path, what: str, error: type[CalibtoolError]) -> Any:
    """Safe-load the YAML in ``path``; ``error`` (one line naming ``what`` and the file) when it
    cannot be read, is not UTF-8 or is not YAML."""
    try:
        return yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as err:
        raise error(one_line(f"{what} {path} is not valid YAML: {err}")) from err
    except UnicodeDecodeError as err:
        raise error(f"{what} {path} is not UTF-8 text; pass a YAML file") from err
    except OSError as err:
        raise error(f"cannot read {what} {path}: {err.strerror or err}") from err


def write_atomic(path: Path | str, data: bytes | str, what: str) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same directory, renamed over it
    (a reader never sees half a file; an existing file is replaced). :class:`OutputError` when it
    cannot be written."""
    p = Path(path)
    raw = data.encode("utf-8") if isinstance(data, str) else data
    tmp: str | None = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".partial", dir=p.parent)
        os.fchmod(fd, 0o644)
        with os.fdopen(fd, "wb") as f:
            f.write(raw)
        os.replace(tmp, p)
        tmp = None
    except OSError as err:
        raise OutputError(f"cannot write {what} {p}: {err.strerror or err}") from err
    finally:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
    return p


def swap_in_dir(tmp: Path, out_dir: Path) -> None:
    """Rename the complete directory ``tmp`` to ``out_dir``; an existing ``out_dir`` is moved aside
    first (and moved back if the rename fails), then removed (a symlink there is unlinked)."""
    if not out_dir.exists():
        os.rename(tmp, out_dir)
        return
    old = out_dir.with_name(f".{out_dir.name}.old-{uuid.uuid4().hex[:8]}")
    os.rename(out_dir, old)
    try:
        os.rename(tmp, out_dir)
    except OSError:
        os.rename(old, out_dir)
        raise
    if old.is_symlink():
        old.unlink()
    else:
        shutil.rmtree(old, ignore_errors=True)
