"""Long-format measurement CSV: one row per measurement, header ``part,operator,trial,value``.

Column names are matched case-insensitively; other columns are ignored, except an optional
``parameter`` column, which splits the file into one study per parameter name (without it every
row belongs to the parameter ``value``). Blank lines are skipped.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator
from pathlib import Path

from calibtool.errors import GrrError
from calibtool.grr.data import Measurement

LONG_COLUMNS = ("part", "operator", "trial", "value")
DEFAULT_PARAMETER = "value"


def read_header(path: Path) -> list[str]:
    """Lower-cased, stripped column names of the first non-blank line of a CSV file."""
    for row in _rows(path):
        return [c.strip().lower() for c in row[1]]
    raise GrrError(f"{path} is empty; expected a CSV header such as {','.join(LONG_COLUMNS)}")


def _rows(path: Path) -> Iterator[tuple[int, list[str]]]:
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            for line_no, row in enumerate(csv.reader(fh), start=1):
                if row and any(c.strip() for c in row):
                    yield line_no, row
    except UnicodeDecodeError as err:
        raise GrrError(f"{path} is not UTF-8 text; save the CSV as UTF-8") from err
    except csv.Error as err:
        raise GrrError(f"{path} is not a readable CSV file: {err}") from err


def _number(text: str, path: Path, line_no: int) -> float:
    try:
        value = float(text)
    except ValueError as err:
        raise GrrError(
            f"{path} line {line_no}: value '{text}' is not a number; expected a decimal such as 0.25"
        ) from err
    if not math.isfinite(value):
        raise GrrError(f"{path} line {line_no}: value '{text}' is not finite; remove the row or re-measure")
    return value


def read_long_csv(path: Path) -> dict[str, list[Measurement]]:
    """Measurements by parameter name; raises :class:`GrrError` for missing columns and bad cells."""
    rows = _rows(path)
    first = next(rows, None)
    if first is None:
        raise GrrError(f"{path} is empty; expected a CSV header {','.join(LONG_COLUMNS)} and rows")
    header = [c.strip().lower() for c in first[1]]
    missing = [c for c in LONG_COLUMNS if c not in header]
    if missing:
        raise GrrError(
            f"{path}: long CSV needs columns {', '.join(LONG_COLUMNS)}; missing {', '.join(missing)}; "
            f"found {', '.join(header)}; rename the header"
        )
    idx = {c: header.index(c) for c in (*LONG_COLUMNS, "parameter") if c in header}
    out: dict[str, list[Measurement]] = {}
    for line_no, row in rows:
        if len(row) < len(header):
            raise GrrError(
                f"{path} line {line_no}: {len(row)} fields, expected {len(header)} like the header"
            )
        cell = {c: row[i].strip() for c, i in idx.items()}
        empty = [c for c in ("part", "operator", "trial") if not cell[c]]
        if empty:
            raise GrrError(
                f"{path} line {line_no}: empty {', '.join(empty)}; every row needs part, operator, trial"
            )
        name = cell.get("parameter") or DEFAULT_PARAMETER
        value = _number(cell["value"], path, line_no)
        out.setdefault(name, []).append(
            Measurement(cell["part"], cell["operator"], cell["trial"], value, f"{path.name} line {line_no}")
        )
    if not out:
        raise GrrError(f"{path} has a header but no rows; add one row per measurement")
    return out
