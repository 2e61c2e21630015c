"""Use case ``calibtool grr report``: load a study, analyse every parameter, write the report directory.

:func:`grr_report` is the whole command: it refuses an existing ``out_dir`` unless ``force`` (and
even then anything but a Gauge R&R report directory), writes into a temporary sibling and renames
it into place only once complete, so a failed or killed run leaves nothing behind.
:func:`grr_analyze` does the same without writing (for scripts and tests).
"""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
from pathlib import Path

from calibtool.errors import GrrError, OutputError
from calibtool.files import swap_in_dir
from calibtool.grr.analysis import GrrSettings
from calibtool.grr.ci import CiMethod
from calibtool.grr.data import Design
from calibtool.grr.inputs import cli_tolerance, load_input
from calibtool.grr.result import GrrStudyResult, Progress, analyze_study

REPORT_MARKER = "grr.json"


def _settings(
    alpha: float, keep_interaction: bool, k: float, ci_method: str, ci_level: float, design: str
) -> GrrSettings:
    try:
        method, kind = CiMethod(ci_method), Design(design)
    except ValueError as err:
        raise GrrError(
            f"unknown option value ({err}); ci_method: {', '.join(m.value for m in CiMethod)}; "
            f"design: {', '.join(d.value for d in Design)}"
        ) from err
    return GrrSettings(
        alpha=alpha, keep_interaction=keep_interaction, k=k, ci_method=method, ci_level=ci_level, design=kind
    )


def grr_analyze(
    input_path: Path,
    *,
    alpha: float = 0.05,
    keep_interaction: bool = False,
    k: float = 6.0,
    tolerance: float | None = None,
    one_sided: float | None = None,
    ci_method: str = "mls",
    ci_level: float = 0.90,
    design: str = "auto",
    progress: Progress | None = None,
) -> GrrStudyResult:
    """Load ``input_path`` (long CSV or study file) and analyse it; nothing is written.

    ``tolerance`` is a width (USL - LSL) and ``one_sided`` a single specification limit, both for
    long CSV input only, in its unit; study files carry per-parameter tolerances.
    """
    settings = _settings(alpha, keep_interaction, k, ci_method, ci_level, design)
    study = load_input(Path(input_path), cli_tolerance(tolerance, one_sided))
    return analyze_study(study, settings, progress)


def check_out_dir(out_dir: Path, force: bool) -> None:
    """Refuse an existing ``out_dir`` without ``force``, and a non-report directory even with it."""
    if not out_dir.exists() and not out_dir.is_symlink():
        return
    if not force:
        raise OutputError(
            f"output directory {out_dir} already exists; choose a new --out or pass --force to replace it"
        )
    if not out_dir.is_dir() or (any(out_dir.iterdir()) and not (out_dir / REPORT_MARKER).is_file()):
        raise OutputError(
            f"{out_dir} is not a Gauge R&R report directory (no {REPORT_MARKER}); not replacing it even "
            "with --force; choose another --out"
        )


def write_report_dir(
    result: GrrStudyResult,
    out_dir: Path,
    *,
    force: bool = False,
    charts: bool = True,
    progress: Progress | None = None,
) -> Path:
    """Write the report of ``result`` to ``out_dir`` atomically; returns ``out_dir``."""
    from calibtool.report.grr_report import write_grr_report

    out_dir = Path(out_dir)
    check_out_dir(out_dir, force)
    parent = out_dir.parent if str(out_dir.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"parent directory {parent} of {out_dir} does not exist; create it first")
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-", dir=parent))
    except OSError as err:
        raise OutputError(f"cannot create a directory in {parent}: {err.strerror}") from err
    try:
        write_grr_report(result, tmp, charts=charts, progress=progress)
        tmp.chmod(0o755)
        swap_in_dir(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir


def grr_report(
    input_path: Path,
    out_dir: Path,
    *,
    alpha: float = 0.05,
    keep_interaction: bool = False,
    k: float = 6.0,
    tolerance: float | None = None,
    one_sided: float | None = None,
    ci_method: str = "mls",
    ci_level: float = 0.90,
    design: str = "auto",
    force: bool = False,
    charts: bool = True,
    progress: Progress | None = None,
) -> GrrStudyResult:
    """Analyse ``input_path`` and write grr.json, grr.md, grr.html and charts to ``out_dir``.

    Returns the result with ``out_dir`` set; ``result.summary_table()`` gives (parameter,
    pct_study_var_total_grr, pct_tolerance, ndc, verdict) rows and ``result.summary_dict()`` a
    ``--json``-friendly dict. Raises GrrError for bad input, OutputError for the directory.
    """
    check_out_dir(Path(out_dir), force)
    result = grr_analyze(
        input_path,
        alpha=alpha,
        keep_interaction=keep_interaction,
        k=k,
        tolerance=tolerance,
        one_sided=one_sided,
        ci_method=ci_method,
        ci_level=ci_level,
        design=design,
        progress=progress,
    )
    written = write_report_dir(result, Path(out_dir), force=force, charts=charts, progress=progress)
    return dataclasses.replace(result, out_dir=written)
