"""The fleet's files from the jobs' results: ``fleet.csv``, ``fleet.json`` and the Gauge R&R study.

Each finished job's ``result.json`` is read with :func:`calibtool.result.load_result` (the one
checked reader) and reduced to a :class:`~calibtool.batch.drift.Recording`: every parameter with
its value, sigma, verdict and the tolerance its solve was held to (the run's effective config,
``solver.observability.tolerances``, mapped to parameters as the solver maps them).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from calibtool.batch.drift import Recording, Sample
from calibtool.batch.manifest import Job
from calibtool.files import write_atomic
from calibtool.result import CalibrationResult, dumps_json, load_result
from calibtool.solver.settings import Tolerances


def parameter_tolerance(
    tolerances: Mapping[str, Any], owner: str, name: str, odometry_model: str
) -> float | None:
    """The tolerance (SI) of parameter ``owner.name`` under the config's ``tolerances`` mapping
    (keys of ``solver.observability.tolerances``); None when the mapping lacks it."""
    value = tolerances.get(Tolerances.key_of(owner, name, odometry_model))
    return float(value) if isinstance(value, (int, float)) else None


def result_samples(result: CalibrationResult) -> dict[str, Sample]:
    """Every parameter of ``result`` by label, with the tolerance of its effective config."""
    cfg = result.effective_config
    tol = (
        cfg.get("solver", {}).get("observability", {}).get("tolerances", {}) if isinstance(cfg, dict) else {}
    )
    model = result.odometry.model if result.odometry is not None else ""
    return {
        p.label: Sample(
            p.value,
            p.sigma,
            None if p.verdict is None else p.verdict.value,
            parameter_tolerance(tol, p.owner, p.name, model),
            p.unit,
        )
        for p in result.parameters()
    }


def recording(job: Job, outcome: Mapping[str, Any], result: CalibrationResult | None) -> Recording:
    """The drift record of one job from its outcome (``batch.json`` entry) and its result, if any."""
    params = result_samples(result) if result is not None else {}
    path = outcome.get("result")
    run = str(Path(path).parent) if path else None
    return Recording(
        job.name, job.robot, job.recorded, str(outcome["status"]), str(outcome.get("reason", "")), run, params
    )


def read_result(outcome: Mapping[str, Any]) -> CalibrationResult | None:
    """The result.json an outcome names (checked reading), None when it names none."""
    path = outcome.get("result")
    return load_result(path) if path and Path(path).is_file() else None


def fleet_csv_text(
    jobs: Sequence[Job], outcomes: Sequence[Mapping[str, Any]], recs: Sequence[Recording]
) -> str:
    """``fleet.csv``: one row per job; per parameter label its value, sigma and verdict (SI units)."""
    labels: dict[str, None] = {}
    for r in recs:
        labels.update(dict.fromkeys(r.params))
    head = ["job", "robot", "recorded", "group", "status", "exit_code", "reason"]
    for label in labels:
        head += [label, f"{label}.sigma", f"{label}.verdict"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(head)
    for job, o, r in zip(jobs, outcomes, recs, strict=True):
        row: list[Any] = [
            job.name,
            job.robot,
            job.recorded_iso,
            job.group or "",
            o["status"],
            o["exit_code"],
            o.get("reason", ""),
        ]
        for label in labels:
            s = r.params.get(label)
            row += (
                ["", "", ""]
                if s is None
                else [repr(s.value), "" if s.sigma is None else repr(s.sigma), s.verdict or ""]
            )
        w.writerow(row)
    return buf.getvalue()


def write_fleet_json(path: Path, report: Mapping[str, Any]) -> Path:
    """``fleet.json`` as strict JSON (atomic)."""
    return write_atomic(path, dumps_json(report), "fleet report")


def grr_study(
    jobs: Iterable[Job],
    outcomes: Iterable[Mapping[str, Any]],
    study_path: Path,
    base_frame: str = "base_link",
) -> dict[str, Any]:
    """The Gauge R&R study file (``calibtool grr report`` YAML layout) of the jobs with a ``group``:
    part = robot, operator = group, trial = the job's rank by ``recorded`` within (robot, group).
    Jobs without a result (or with a failed solve) are left out; result paths are relative to the
    study file when they can be."""
    cells: dict[tuple[str, str], list[tuple[Job, str]]] = {}
    for job, o in zip(jobs, outcomes, strict=True):
        if job.group is None or o.get("status") not in ("ok", "degenerate") or not o.get("result"):
            continue
        cells.setdefault((job.robot, job.group), []).append((job, str(o["result"])))
    trials = []
    base = study_path.resolve().parent
    for (robot, group), items in sorted(cells.items()):
        for k, (_job, result) in enumerate(sorted(items, key=lambda jr: jr[0].recorded), start=1):
            p = Path(result).resolve()
            rel = p.relative_to(base) if p.is_relative_to(base) else p
            trials.append({"result": str(rel), "part": robot, "operator": group, "trial": str(k)})
    return {"schema_version": 1, "base_frame": base_frame, "trials": trials}


def write_grr_study(path: Path, study: Mapping[str, Any]) -> Path:
    """The study file as YAML (atomic)."""
    header = "# Gauge R&R study written by calibtool batch: part = robot, operator = group\n"
    text = header + yaml.safe_dump(dict(study), sort_keys=False, default_flow_style=None)
    return write_atomic(path, text, "Gauge R&R study")
