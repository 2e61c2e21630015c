"""Load a Gauge R&R input: a long measurement CSV or a study file (YAML or CSV), told apart by content.

* ``.yaml`` / ``.yml``, or any other non-``.csv`` file that parses as a YAML mapping with
  ``trials``: a YAML study file (:mod:`calibtool.grr.study`);
* otherwise a CSV: with a ``result`` column a CSV study file (``result,part,operator,trial``),
  without one a long measurement CSV (``part,operator,trial,value``, :mod:`calibtool.grr.longcsv`),
  whose reader names any missing column.

The ``tolerance`` (width, USL - LSL) or ``one_sided`` (one specification limit) arguments apply to
every parameter of a long CSV, in its unit; study files carry per-parameter tolerances instead.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from calibtool.errors import GrrError
from calibtool.grr.components import Tolerance
from calibtool.grr.longcsv import read_header, read_long_csv
from calibtool.grr.study import ParameterInput, StudyInput, assemble, parse_study_csv, parse_study_yaml

YAML_SUFFIXES = (".yaml", ".yml")


def cli_tolerance(tolerance: float | None, one_sided: float | None) -> Tolerance | None:
    """The tolerance given as options: a width, a single limit, or none (both is an error)."""
    if tolerance is not None and one_sided is not None:
        raise GrrError("give either a tolerance width (USL - LSL) or a one-sided limit, not both")
    if tolerance is not None:
        return Tolerance(width=float(tolerance))
    return None if one_sided is None else Tolerance(limit=float(one_sided))


def load_long_csv(path: Path, tolerance: Tolerance | None = None) -> StudyInput:
    """A long CSV as a study of its parameter(s) (``value`` without a ``parameter`` column)."""
    by_name = read_long_csv(path)
    params = tuple(ParameterInput(name, "", tuple(rows), tolerance) for name, rows in by_name.items())
    return StudyInput(path=path, kind="long_csv", parameters=params, files=(path,))


def _looks_like_yaml_study(path: Path) -> bool:
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError):
        return False
    return isinstance(data, dict) and "trials" in data


def _refuse_options(kind: str, tolerance: Tolerance | None) -> None:
    if tolerance is not None:
        raise GrrError(
            f"a {kind} study file sets tolerances per parameter; drop the tolerance option and use the "
            "YAML study file's 'tolerance:' mapping (default_translation_m, default_rotation_rad, ...)"
        )


def load_input(path: Path, tolerance: Tolerance | None = None) -> StudyInput:
    """Detect the kind of ``path`` and load it (see the module doc)."""
    path = Path(path)
    if not path.is_file():
        raise GrrError(f"input {path} not found; pass a long CSV (part,operator,trial,value) or a study file")
    if path.suffix.lower() in YAML_SUFFIXES:
        _refuse_options("YAML", tolerance)
        return assemble(parse_study_yaml(path), "study_yaml")
    if path.suffix.lower() != ".csv" and _looks_like_yaml_study(path):
        _refuse_options("YAML", tolerance)
        return assemble(parse_study_yaml(path), "study_yaml")
    if "result" in read_header(path):
        _refuse_options("CSV", tolerance)
        return assemble(parse_study_csv(path), "study_csv")
    return load_long_csv(path, tolerance)
