"""Use case ``calibtool batch``: a manifest's jobs solved on a backend, then the fleet's files.

Layout of the batch directory ``out``::

    runs/<job>/          one run directory per job (as ``calibtool solve`` writes, plus job.json)
    batch.json           every job: status, exit code, time, result path, input files and hashes
    fleet.csv            one row per job: every parameter with its sigma and verdict
    fleet.json           per robot: parameter histories, the latest comparison and the flags
    fleet.html           the same with one figure per robot (unless html is off)

A job finished earlier with the same input key (:func:`calibtool.batch.job.input_key`) is skipped
(``force`` redoes it); a failing job is recorded with its reason and does not stop the others.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Protocol

from calibtool.batch.backends import WorkerLost
from calibtool.batch.drift import NOISE_SIGMAS, fleet_report
from calibtool.batch.fleet import (
    fleet_csv_text,
    grr_study,
    read_result,
    recording,
    write_fleet_json,
    write_grr_study,
)
from calibtool.batch.job import TMP_MARK, JobTask, input_key, read_job_file, run_job
from calibtool.batch.manifest import Job
from calibtool.errors import OutputError
from calibtool.files import write_atomic
from calibtool.result import dumps_json

BATCH_FILE = "batch.json"
RUNS = "runs"
NOT_RESULTS = ("error", "interrupted")


class Backend(Protocol):
    """What :func:`run_batch` needs of a backend (see :mod:`calibtool.batch.backends`)."""

    kind: str
    workers: int
    threads_per_job: int

    def map_unordered(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Any: ...


@dataclass
class Counts:
    """Progress of a batch: jobs ``total``; ``done`` (with or without success), of them ``failed``
    (an error or a failed solve) and ``skipped`` (finished earlier); ``running`` on workers now."""

    total: int
    done: int = 0
    failed: int = 0
    skipped: int = 0
    running: int = 0


@dataclass
class BatchSummary:
    """What a batch did: the batch.json entries in manifest order, counts, the files written."""

    out: Path
    entries: list[dict[str, Any]]
    counts: Counts
    files: list[Path] = field(default_factory=list)
    flagged: list[str] = field(default_factory=list)
    time_s: float = 0.0


def _check_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out} exists and is not a directory; choose another --out")
    if out.is_dir() and any(out.iterdir()) and not (out / BATCH_FILE).is_file() and not (out / RUNS).is_dir():
        raise OutputError(
            f"{out} is not a batch directory (no {BATCH_FILE} or {RUNS}/); not writing into it; "
            "choose another --out"
        )
    try:
        (out / RUNS).mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(
            f"cannot create {out / RUNS}: {err.strerror or err}; choose a writable --out"
        ) from err


def remove_leftovers(runs: Path) -> list[Path]:
    """Remove the hidden temporary / replaced run directories a killed job left in ``runs``."""
    gone = []
    for p in runs.iterdir():
        if p.name.startswith(".") and (TMP_MARK in p.name or ".old-" in p.name) and p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
            gone.append(p)
    return gone


def _entry(job: Job, outcome: dict[str, Any], records: list[dict[str, Any]], skipped: bool) -> dict[str, Any]:
    return {
        "name": job.name,
        "robot": job.robot,
        "recorded": job.recorded_iso,
        "group": job.group,
        "logs": [str(p) for p in job.logs],
        "config": None if job.config is None else str(job.config),
        "source": job.source,
        **{k: outcome.get(k) for k in ("status", "exit_code", "reason", "time_s", "result", "worker", "key")},
        "skipped": skipped,
        "inputs": records,
    }


def _lost(task: JobTask, lost: WorkerLost) -> dict[str, Any]:
    reason = f"no result after {lost.attempts} attempt(s): {lost.reason}; rerun the batch to retry it"
    return {
        "name": task.name,
        "status": "error",
        "exit_code": 1,
        "reason": reason,
        "time_s": None,
        "result": None,
        "worker": None,
        "key": task.key,
    }


def _write_batch_json(out: Path, backend: Backend, entries: list[dict[str, Any]], counts: Counts) -> Path:
    doc = {
        "schema_version": 1,
        "written_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "backend": backend.kind,
        "workers": backend.workers,
        "counts": {k: getattr(counts, k) for k in ("total", "done", "failed", "skipped")},
        "jobs": entries,
    }
    return write_atomic(out / BATCH_FILE, dumps_json(doc), "batch file")


def run_batch(
    jobs: Sequence[Job],
    out: Path,
    backend: Backend,
    *,
    config: Path | None = None,
    em: bool = True,
    html: bool = True,
    run_html: bool = False,
    force: bool = False,
    grr_study_path: Path | None = None,
    noise_sigmas: float = NOISE_SIGMAS,
    progress: Callable[[Counts], None] = lambda c: None,
    command: Sequence[str] = ("calibtool", "batch"),
    cache: Path | None = None,
) -> BatchSummary:
    """Solve every job on ``backend`` (already entered) into ``out``; see the module doc.

    config: the config of jobs whose manifest row names none (None: defaults from the log).
    html: fleet.html; run_html: report.html in every run directory. grr_study_path: also write the
    Gauge R&R study file of the jobs with a group there. cache: a front-end cache directory the
    jobs share (:mod:`calibtool.pipeline.cache`); results do not depend on it. Interrupted
    (Ctrl-C), batch.json is written with the unfinished jobs marked ``interrupted`` and the
    interrupt propagates.
    """
    t0 = time.perf_counter()
    out = Path(out)
    _check_out(out)
    runs = out / RUNS
    remove_leftovers(runs)
    counts = Counts(len(jobs))
    entries: list[dict[str, Any] | None] = [None] * len(jobs)
    inputs: list[list[dict[str, Any]]] = []
    todo: list[tuple[int, JobTask]] = []
    for i, job in enumerate(jobs):
        cfg = job.config or config
        key, records = input_key(job.logs, cfg, em)
        inputs.append(records)
        run_dir = runs / job.name
        previous = None if force else read_job_file(run_dir)
        if previous is not None and previous.get("key") == key:
            # the run directory's own result.json (the batch directory may have been moved)
            previous = {**previous, "result": str(run_dir / "result.json")}
            entries[i] = _entry(job, previous, records, skipped=True)
            counts.done += 1
            counts.skipped += 1
            counts.failed += previous.get("status") not in ("ok", "degenerate")
            continue
        task = JobTask(
            job.name,
            tuple(str(p) for p in job.logs),
            None if cfg is None else str(cfg),
            str(run_dir),
            key,
            em,
            run_html,
            (*command, job.name),
            backend.threads_per_job,
            None if cache is None else str(Path(cache).resolve()),
        )
        todo.append((i, task))
    counts.running = min(backend.workers, len(todo))
    progress(counts)
    try:
        for k, value in backend.map_unordered(run_job, [t for _, t in todo]):
            i, task = todo[k]
            outcome = _lost(task, value) if isinstance(value, WorkerLost) else value.to_dict()
            entries[i] = _entry(jobs[i], outcome, inputs[i], skipped=False)
            counts.done += 1
            counts.failed += outcome["status"] not in ("ok", "degenerate")
            counts.running = min(backend.workers, counts.total - counts.done)
            progress(counts)
    except BaseException:
        for i, e in enumerate(entries):
            if e is None:
                entries[i] = _entry(
                    jobs[i],
                    {"status": "interrupted", "exit_code": 130, "reason": "interrupted"},
                    inputs[i],
                    skipped=False,
                )
        _write_batch_json(out, backend, [e for e in entries if e is not None], counts)
        raise
    done = [e for e in entries if e is not None]
    files = [_write_batch_json(out, backend, done, counts)]
    results = [read_result(e) for e in done]
    for e, res in zip(done, results, strict=True):
        if res is not None:
            e["input_sha256"] = {r["path"]: r.get("sha256") for r in res.provenance.get("inputs", [])}
    files[0] = _write_batch_json(out, backend, done, counts)
    recs = [recording(j, e, r) for j, e, r in zip(jobs, done, results, strict=True)]
    files.append(write_atomic(out / "fleet.csv", fleet_csv_text(jobs, done, recs), "fleet table"))
    report = fleet_report(recs, noise_sigmas)
    files.append(write_fleet_json(out / "fleet.json", report))
    if html:
        from calibtool.batch.html import fleet_html

        files.append(write_atomic(out / "fleet.html", fleet_html(report), "fleet report"))
    if grr_study_path is not None:
        base = next((r.base_frame for r in results if r is not None), "base_link")
        files.append(write_grr_study(grr_study_path, grr_study(jobs, done, grr_study_path, base)))
    return BatchSummary(out, done, counts, files, list(report["flagged"]), time.perf_counter() - t0)
