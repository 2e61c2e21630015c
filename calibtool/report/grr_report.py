"""Write a Gauge R&R report into a directory: grr.json, grr.md, grr.html and charts/<parameter>.png.

``grr.json`` holds ``schema_version``, ``settings`` (alpha, k, interval method and level, design and
the conventions in words), ``input``, ``summary`` (one row per parameter), ``parameters`` (per name,
layout in :mod:`calibtool.grr.serialize`), ``skipped``, ``notes`` and ``provenance``. Non-finite
numbers are written as null. ``grr.html`` embeds the charts, ``grr.md`` links them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from calibtool.errors import OutputError
from calibtool.grr.result import GrrStudyResult
from calibtool.report.grr_document import to_html, to_markdown
from calibtool.report.grr_sections import chart_path, document

REPORT_FILES = ("grr.json", "grr.md", "grr.html")


def _finite(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def dumps_grr_json(result: GrrStudyResult) -> str:
    """grr.json text of ``result``."""
    return json.dumps(_finite(result.to_dict()), indent=1, allow_nan=False) + "\n"


def write_grr_report(
    result: GrrStudyResult,
    directory: Path,
    charts: bool = True,
    progress: Callable[[str, int, int], None] | None = None,
) -> list[str]:
    """Write every report file into the existing, empty ``directory``; returns their relative paths."""
    written = []
    paths = [chart_path(a.name) for a in result.parameters]
    if len(set(paths)) != len(paths):
        raise OutputError("two parameter names map to the same chart file; rename a sensor")
    if charts:
        from calibtool.report.grr_charts import render_chart

        (directory / "charts").mkdir()
        for i, a in enumerate(result.parameters):
            if progress is not None:
                progress(f"chart {a.name}", i, len(result.parameters))
            render_chart(a, directory / chart_path(a.name))
            written.append(chart_path(a.name))
    blocks = document(result, with_charts=charts)
    try:
        (directory / "grr.json").write_text(dumps_grr_json(result), encoding="utf-8")
        (directory / "grr.md").write_text(to_markdown(blocks), encoding="utf-8")
        html = to_html(blocks, "Gauge R&R study", lambda rel: (directory / rel).read_bytes())
        (directory / "grr.html").write_text(html, encoding="utf-8")
    except OSError as err:
        raise OutputError(f"cannot write the Gauge R&R report into {directory}: {err.strerror}") from err
    return [*REPORT_FILES, *written]
