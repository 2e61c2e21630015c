"""A whole study's result: every parameter's analysis, what was left out and why, and provenance.

:func:`analyze_study` runs :func:`~calibtool.grr.analysis.analyze` on every parameter of a
:class:`~calibtool.grr.study.StudyInput`. A parameter whose values are all equal is listed in
``skipped`` (a study with a single parameter raises instead). :class:`GrrStudyResult` renders itself
to grr.json data (``to_dict``), to summary rows for a CLI table and to a short ``summary_dict``.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from calibtool import __version__
from calibtool.errors import GrrError
from calibtool.grr.analysis import GrrSettings, ParameterAnalysis, analyze
from calibtool.grr.data import ZeroVariationError, build_data
from calibtool.grr.study import UNITS_NOTE, StudyInput
from calibtool.grr.verdict import worst

SCHEMA_VERSION = 1
Progress = Callable[[str, int, int], None]
"""``progress(step, index, total)``, called before each step: ``"analyse <parameter>"`` while
analysing, ``"chart <parameter>"`` while rendering charts; index counts from 0 within the phase."""


@dataclass(frozen=True)
class SummaryRow:
    """One line of the summary table."""

    parameter: str
    unit: str
    pct_study_var_total_grr: float
    pct_tolerance_total_grr: float | None
    ndc: int | None
    verdict: str

    def as_tuple(self) -> tuple[str, float, float | None, int | None, str]:
        """(parameter, %Study Var total GRR, %Tolerance total GRR, ndc, verdict)."""
        return (
            self.parameter,
            self.pct_study_var_total_grr,
            self.pct_tolerance_total_grr,
            self.ndc,
            self.verdict,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain data for ``--json``."""
        return {
            "parameter": self.parameter,
            "unit": self.unit,
            "pct_study_var_total_grr": self.pct_study_var_total_grr,
            "pct_tolerance_total_grr": self.pct_tolerance_total_grr,
            "ndc": self.ndc,
            "verdict": self.verdict,
        }


@dataclass(frozen=True)
class FileInfo:
    """An input file's path, size and SHA-256."""

    path: str
    size_bytes: int
    sha256: str


def file_info(path: Path) -> FileInfo:
    """Size and hash of ``path``."""
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    return FileInfo(str(path), path.stat().st_size, digest)


def _versions() -> dict[str, str]:
    out = {}
    for dist in ("numpy", "scipy", "matplotlib", "pydantic", "pyyaml"):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


@dataclass(frozen=True)
class GrrStudyResult:
    """All analyses of a study; ``out_dir`` is set once a report has been written."""

    input_path: Path
    input_kind: str
    settings: GrrSettings
    parameters: tuple[ParameterAnalysis, ...]
    skipped: tuple[tuple[str, str], ...] = ()
    notes: tuple[str, ...] = ()
    inputs: tuple[FileInfo, ...] = ()
    out_dir: Path | None = None

    def parameter(self, name: str) -> ParameterAnalysis:
        """The analysis of parameter ``name``."""
        for a in self.parameters:
            if a.name == name:
                return a
        raise KeyError(f"no parameter {name}; parameters: {', '.join(a.name for a in self.parameters)}")

    def summary(self) -> list[SummaryRow]:
        """One row per analysed parameter."""
        rows = []
        for a in self.parameters:
            pct_tol = None if a.table.pct_tolerance is None else a.table.pct_tolerance["total_grr"]
            rows.append(
                SummaryRow(
                    a.name,
                    a.unit,
                    a.table.pct_study_var["total_grr"] or 0.0,
                    pct_tol,
                    a.table.ndc,
                    a.verdict.level.value,
                )
            )
        return rows

    def summary_table(self) -> list[tuple[str, float, float | None, int | None, str]]:
        """(parameter, pct_study_var_total_grr, pct_tolerance, ndc, verdict) per parameter."""
        return [r.as_tuple() for r in self.summary()]

    def worst_verdict(self) -> str | None:
        """The worst verdict over the parameters."""
        level = worst([a.verdict.level for a in self.parameters])
        return None if level is None else level.value

    def summary_dict(self) -> dict[str, Any]:
        """A small dict for ``--json`` output."""
        return {
            "out_dir": None if self.out_dir is None else str(self.out_dir),
            "worst_verdict": self.worst_verdict(),
            "parameters": [r.to_dict() for r in self.summary()],
            "skipped": [{"parameter": n, "reason": r} for n, r in self.skipped],
        }

    def _units(self) -> str:
        if self.input_kind.startswith("study"):
            return UNITS_NOTE
        return "as in the input file; variance components in unit squared"

    def to_dict(self) -> dict[str, Any]:
        """The content of grr.json."""
        return {
            "schema_version": SCHEMA_VERSION,
            "settings": self.settings.to_dict(),
            "input": {"path": str(self.input_path), "kind": self.input_kind, "units": self._units()},
            "summary": [r.to_dict() for r in self.summary()],
            "parameters": {a.name: a.to_dict() for a in self.parameters},
            "skipped": {n: r for n, r in self.skipped},
            "notes": list(self.notes),
            "provenance": {
                "calibtool": __version__,
                "dependencies": _versions(),
                "inputs": [vars(f) for f in self.inputs],
            },
        }


def analyze_study(
    study: StudyInput, settings: GrrSettings | None = None, progress: Progress | None = None
) -> GrrStudyResult:
    """Analyse every parameter of ``study`` (see the module doc)."""
    settings = settings or GrrSettings()
    done: list[ParameterAnalysis] = []
    skipped: list[tuple[str, str]] = []
    total = len(study.parameters)
    for i, p in enumerate(study.parameters):
        if progress is not None:
            progress(f"analyse {p.name}", i, total)
        try:
            data = build_data(p.rows, p.name, p.unit, settings.design)
        except ZeroVariationError as err:
            if total == 1:
                raise
            skipped.append((p.name, str(err)))
            continue
        done.append(analyze(data, settings, p.tolerance, p.truth_by_part or None))
    if not done:
        raise GrrError(f"{study.path}: no parameter varies across the trials; nothing to analyse")
    return GrrStudyResult(
        input_path=study.path,
        input_kind=study.kind,
        settings=settings,
        parameters=tuple(done),
        skipped=tuple(skipped),
        notes=study.notes,
        inputs=tuple(file_info(f) for f in study.files),
    )
