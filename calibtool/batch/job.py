"""One job of a batch, as a worker runs it: solve, write its run directory atomically, report.

:func:`run_job` is what every backend (process pool, Dask) calls, once per job and one job per
worker at a time. It takes a :class:`JobTask` of plain values (picklable, no open files) and always
returns a :class:`JobOutcome`: a log that cannot be solved is an outcome with the one-line reason
(the ``CalibtoolError`` message), never an exception that would stop the other jobs.

The run directory is rendered into a hidden temporary sibling (``.NAME.tmp-XXXXXXXX``) and renamed
into place when complete, with ``job.json`` (the job's input key and outcome) inside: an
interrupted or killed job leaves no directory that a rerun would take for finished.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import socket
import time
import uuid
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from calibtool import __version__
from calibtool.config import CalibConfig
from calibtool.errors import EXIT_DEGENERATE, EXIT_FAILED, CalibtoolError, OutputError, one_line
from calibtool.files import swap_in_dir

JOB_FILE = "job.json"
TMP_MARK = ".tmp-"
EXIT_INTERNAL = 70


@dataclass(frozen=True)
class JobTask:
    """What a worker needs for one job (plain values only).

    logs: paths of the job's logs, solved together. config: YAML config path or None (defaults
    from the log). run_dir: the run directory to create. key: the input key (:func:`input_key`).
    """

    name: str
    logs: tuple[str, ...]
    config: str | None
    run_dir: str
    key: str
    em: bool = True
    html: bool = False
    command: tuple[str, ...] = ("calibtool", "batch")
    threads: int = 1
    """KISS-ICP threads of the job where its config says 0 (all cores): the cores per worker."""
    cache: str | None = None
    """Front-end cache directory shared by the jobs (:mod:`calibtool.pipeline.cache`), or None."""


@dataclass(frozen=True)
class JobOutcome:
    """How a job ended.

    status: ``ok``, ``degenerate``, ``failed`` (the solve ran and failed; result.json says why),
    ``error`` (no result: the reason is the error's one line), ``skipped`` is never set here (the
    batch sets it for jobs finished earlier with the same key). exit_code: what ``calibtool solve``
    would have exited with. result: path of result.json, None without one. worker: host:pid.
    """

    name: str
    status: str
    exit_code: int
    reason: str
    time_s: float
    result: str | None
    worker: str
    key: str

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _file_entries(path: Path) -> list[tuple[str, int, int]]:
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    out = []
    for f in files:
        st = f.stat()
        out.append((str(f.resolve()), st.st_size, st.st_mtime_ns))
    return out


def input_key(logs: tuple[Path, ...], config: Path | None, em: bool) -> tuple[str, list[dict[str, Any]]]:
    """The key a finished job is recognized by, and the file records it is made of.

    Per file of each log (every file of a rosbag2 directory): resolved path, size and modification
    time in ns, not a hash of the bytes (reading a fleet's logs on every rerun would cost as much
    I/O as the solves' own reading); plus the sha256 of the config file's bytes, the EM setting and
    the calibtool version. A log rewritten in place gets a new mtime; where that cannot be trusted
    (a copy tool that carries old mtimes onto changed bytes), ``--force`` redoes the jobs. The
    sha256 of every input file is in each result's provenance (the solve reads the bytes anyway).
    """
    records = [
        {"path": p, "size_bytes": size, "mtime_ns": mtime}
        for log in logs
        for p, size, mtime in _file_entries(log)
    ]
    cfg_hash = hashlib.sha256(config.read_bytes()).hexdigest() if config is not None else None
    material = {"files": records, "config_sha256": cfg_hash, "em": em, "calibtool": __version__}
    digest = hashlib.sha256(json.dumps(material, sort_keys=True).encode()).hexdigest()
    return digest, records


def read_job_file(run_dir: Path) -> dict[str, Any] | None:
    """The ``job.json`` of a finished run directory, None when absent or unreadable."""
    try:
        data = json.loads((run_dir / JOB_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and (run_dir / "result.json").is_file() else None


def with_threads(cfg: CalibConfig, threads: int) -> CalibConfig:
    """``cfg`` with KISS-ICP's ``max_num_threads`` 0 ("all cores") set to ``threads``: workers
    solving side by side share the cores instead of each taking all (a set value is kept)."""
    kiss = cfg.frontend.kiss
    update = {
        kind: getattr(kiss, kind).model_copy(update={"max_num_threads": threads})
        for kind in ("lidar", "rgbd")
        if getattr(kiss, kind).max_num_threads == 0
    }
    if not update:
        return cfg
    frontend = cfg.frontend.model_copy(update={"kiss": kiss.model_copy(update=update)})
    return cfg.model_copy(update={"frontend": frontend})


def _worker() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def run_job(task: JobTask) -> JobOutcome:
    """Solve ``task`` as ``calibtool solve`` does and write its run directory; never raises a
    ``CalibtoolError`` or an internal error (both become an ``error`` outcome)."""
    t0 = time.perf_counter()
    run_dir = Path(task.run_dir)
    tmp = run_dir.with_name(f".{run_dir.name}{TMP_MARK}{uuid.uuid4().hex[:8]}")

    def outcome(status: str, code: int, reason: str, result: str | None) -> JobOutcome:
        return JobOutcome(
            task.name, status, code, reason, time.perf_counter() - t0, result, _worker(), task.key
        )

    try:
        from calibtool.config import load_config
        from calibtool.pipeline.solve import solve_logs
        from calibtool.report.run_dir import render_into

        cfg = with_threads(load_config(task.config), task.threads)
        result = solve_logs(
            list(task.logs), cfg, em=task.em, command=list(task.command), jobs=1, cache_dir=task.cache
        )
        status = result.status.value
        code = {"degenerate": EXIT_DEGENERATE, "failed": EXIT_FAILED}.get(status, 0)
        reason = "; ".join(result.notes[:1]) if status == "failed" else ""
        done = outcome(status, code, one_line(reason), str(run_dir / "result.json"))
        try:
            run_dir.parent.mkdir(parents=True, exist_ok=True)
            tmp.mkdir()
            render_into(result, tmp, html=task.html, jobs=1)
            (tmp / JOB_FILE).write_text(json.dumps(done.to_dict(), indent=2) + "\n", encoding="utf-8")
            swap_in_dir(tmp, run_dir)
        except OSError as err:
            raise OutputError(one_line(f"cannot write the run directory {run_dir}: {err}")) from err
        return done
    except CalibtoolError as err:
        return outcome("error", err.exit_code, one_line(str(err)), None)
    except Exception as err:  # an internal bug in one job must not stop the others
        return outcome(
            "error", EXIT_INTERNAL, f"internal error: {type(err).__name__}: {one_line(str(err))}", None
        )
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
