"""Study files: which calibration result is which part, operator and trial, and the tolerances.

A *part* is a robot or a sensor mounting, an *operator* a calibration method or session
(``active``, ``figure8``, ``manual``, ...), a *trial* one repetition. YAML layout (paths relative to
the study file)::

    schema_version: 1                      # optional
    base_frame: base_link                  # optional, the frame every pose is expressed in
    tolerance:                             # optional; file units: m, rad, odometry's own
      default_translation_m: 0.01          #   every <sensor>.x / .y / .z
      default_rotation_rad: 0.0035         #   every <sensor>.roll / .pitch / .yaw
      lidar.yaw: 0.002                     #   one parameter: a width (USL - LSL) ...
      odometry.linear_scale: {lsl: 0.99, usl: 1.01}   # ... or limits; a single limit is one-sided
    truth: {mountA: sim/mountA.truth.yaml} # optional: LOG.truth.yaml per part, for bias
    urdf_frames: {lidar: velodyne}         # optional: sensor name -> URDF link
    trials:
      - {result: runs/mA_active_1/result.json, part: mountA, operator: active, trial: 1}
      - {result: manual/mountA_2.urdf, part: mountA, operator: manual, trial: 2}

CSV layout: header ``result,part,operator,trial`` and optionally ``truth`` (the part's truth
file); tolerances need the YAML layout.

Result files are calibtool ``result.json``, manual calibrations in the ``calibration.yaml`` layout,
or URDFs (fixed joints from ``base_frame``). URDF links are matched to sensors through
``urdf_frames``, else through the ``frame_id`` of the sensors in the study's other results, else
every fixed link is a sensor named after its link.

Parameters: ``<sensor>.x``, ``.y``, ``.z`` in millimetres, ``<sensor>.roll``, ``.pitch``, ``.yaw`` in
degrees (unwrapped around their circular mean), ``odometry.<param>`` in the file's unit (``_m``
names metres, others as stored). Only parameters present in every result are analysed; the others
are named in the study notes. Tolerances are given in file units and converted alongside.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from pydantic import ConfigDict, Field, ValidationError

from calibtool.errors import GrrError, one_line
from calibtool.geometry import PARAM_NAMES_6DOF, wrap_angle_rad
from calibtool.grr.components import Tolerance
from calibtool.grr.data import Measurement
from calibtool.grr.sources import CalibrationValues, is_urdf, read_calibration, read_calibration_yaml
from calibtool.strict import Strict

M_TO_MM = 1000.0
RAD_TO_DEG = 180.0 / math.pi
TRANSLATION = ("x", "y", "z")
ROTATION = ("roll", "pitch", "yaw")
DEFAULT_KEYS = {"default_translation_m": TRANSLATION, "default_rotation_rad": ROTATION}
UNITS_NOTE = (
    "sensor translations in mm, rotations in degrees (roll, pitch, yaw of T_base_sensor, unwrapped around "
    "their circular mean), odometry parameters in their stored unit; variance components in unit squared"
)


class _StudyModel(Strict):
    """A study file's models: strict, and numbers given where names are expected become text."""

    model_config = ConfigDict(coerce_numbers_to_str=True)


class LimitsModel(_StudyModel):
    """Specification limits; one of them alone is a one-sided tolerance."""

    lsl: float | None = None
    usl: float | None = None


class TrialModel(_StudyModel):
    """One trial: a result file and its part, operator and trial label."""

    result: str
    part: str = Field(min_length=1)
    operator: str = Field(min_length=1)
    trial: str = Field(min_length=1)


class StudyFileModel(_StudyModel):
    """The YAML study file (see the module doc)."""

    schema_version: Literal[1] = 1
    base_frame: str = "base_link"
    tolerance: dict[str, float | LimitsModel] = Field(default_factory=dict)
    truth: dict[str, str] = Field(default_factory=dict)
    urdf_frames: dict[str, str] = Field(default_factory=dict)
    trials: list[TrialModel] = Field(min_length=1)


@dataclass(frozen=True)
class StudyEntry:
    """One trial of a study, its result file resolved."""

    result: Path
    part: str
    operator: str
    trial: str


@dataclass(frozen=True)
class StudyDefinition:
    """A parsed study file; tolerances in file units, keyed as written."""

    path: Path
    entries: tuple[StudyEntry, ...]
    base_frame: str = "base_link"
    tolerance: dict[str, Tolerance] = field(default_factory=dict)
    truth: dict[str, Path] = field(default_factory=dict)
    urdf_frames: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class ParameterInput:
    """Rows of one parameter in its display ``unit``, with its tolerance and truths (same unit)."""

    name: str
    unit: str
    rows: tuple[Measurement, ...]
    tolerance: Tolerance | None = None
    truth_by_part: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class StudyInput:
    """Everything a study analyses: its parameters, the files read and notes on what was left out."""

    path: Path
    kind: str
    parameters: tuple[ParameterInput, ...]
    files: tuple[Path, ...] = ()
    notes: tuple[str, ...] = ()


def _validation_message(err: ValidationError, path: Path) -> str:
    parts = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "<root>"
        parts.append(f"unknown key '{loc}'" if e["type"] == "extra_forbidden" else f"'{loc}': {e['msg']}")
    return one_line(f"invalid study file {path}: " + "; ".join(parts) + " (layout: calibtool.grr.study)")


def _tolerance(key: str, value: float | LimitsModel, path: Path) -> Tolerance:
    if isinstance(value, LimitsModel):
        if value.lsl is not None and value.usl is not None:
            if value.usl <= value.lsl:
                raise GrrError(f"{path}: tolerance {key}: usl {value.usl} must exceed lsl {value.lsl}")
            return Tolerance(width=value.usl - value.lsl)
        limit = value.lsl if value.lsl is not None else value.usl
        if limit is None:
            raise GrrError(f"{path}: tolerance {key} needs lsl, usl or both")
        return Tolerance(limit=limit)
    try:
        return Tolerance(width=float(value))
    except GrrError as err:
        raise GrrError(f"{path}: tolerance {key}: {err}") from err


def parse_study_yaml(path: Path) -> StudyDefinition:
    """Parse and validate a YAML study file."""
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as err:
        raise GrrError(one_line(f"study file {path} is not valid YAML: {err}")) from err
    except UnicodeDecodeError as err:
        raise GrrError(f"study file {path} is not UTF-8 text") from err
    try:
        model = StudyFileModel.model_validate(data if data is not None else {})
    except ValidationError as err:
        raise GrrError(_validation_message(err, path)) from err
    base = path.parent
    entries = tuple(StudyEntry(base / t.result, t.part, t.operator, t.trial) for t in model.trials)
    return StudyDefinition(
        path=path,
        entries=entries,
        base_frame=model.base_frame,
        tolerance={k: _tolerance(k, v, path) for k, v in model.tolerance.items()},
        truth={part: base / p for part, p in model.truth.items()},
        urdf_frames=dict(model.urdf_frames),
    )


def parse_study_csv(path: Path) -> StudyDefinition:
    """Parse a CSV study file (``result,part,operator,trial[,truth]``)."""
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            rows = [r for r in csv.DictReader(fh) if any(str(v or "").strip() for v in r.values())]
    except (UnicodeDecodeError, csv.Error) as err:
        raise GrrError(f"study file {path} is not a readable UTF-8 CSV file: {err}") from err
    entries: list[StudyEntry] = []
    truth: dict[str, Path] = {}
    for n, row in enumerate(rows, start=2):
        cells = {str(k).strip().lower(): (v or "").strip() for k, v in row.items() if k is not None}
        missing = [c for c in ("result", "part", "operator", "trial") if not cells.get(c)]
        if missing:
            raise GrrError(
                f"{path} line {n}: empty or missing {', '.join(missing)}; columns: result,part,operator,trial"
            )
        entries.append(
            StudyEntry(path.parent / cells["result"], cells["part"], cells["operator"], cells["trial"])
        )
        if cells.get("truth"):
            t = path.parent / cells["truth"]
            if truth.setdefault(cells["part"], t) != t:
                raise GrrError(
                    f"{path} line {n}: part {cells['part']} has two truth files; give one per part"
                )
    if not entries:
        raise GrrError(f"study file {path} lists no trials; add rows result,part,operator,trial")
    return StudyDefinition(path=path, entries=tuple(entries), truth=truth)


def parameter_unit(name: str) -> tuple[str, float]:
    """(display unit, factor from file units) of a parameter name."""
    group, _, leaf = name.rpartition(".")
    if group != "odometry" and leaf in TRANSLATION:
        return "mm", M_TO_MM
    if group != "odometry" and leaf in ROTATION:
        return "deg", RAD_TO_DEG
    if leaf.endswith("_m"):
        return "m", 1.0
    if leaf.endswith("_radpm"):
        return "rad/m", 1.0
    return ("rad", 1.0) if leaf.endswith("_rad") else ("1", 1.0)


def flatten(values: CalibrationValues) -> dict[str, float]:
    """Parameter name -> value in file units (m, rad, odometry's own)."""
    out: dict[str, float] = {}
    for sensor, pose in values.sensors.items():
        for leaf, v in zip(PARAM_NAMES_6DOF, (*pose.translation_m, *pose.rotation_rpy_rad), strict=True):
            out[f"{sensor}.{leaf}"] = v
    out.update({f"odometry.{k}": v for k, v in values.odometry.items()})
    return out


def _read_results(study: StudyDefinition) -> list[CalibrationValues]:
    others = {
        e.result: read_calibration(e.result, study.base_frame, {})
        for e in study.entries
        if not (e.result.is_file() and is_urdf(e.result))
    }
    frames = dict(study.urdf_frames)
    strict = bool(frames)
    if not frames:
        frames = {n: p.frame_id for v in others.values() for n, p in v.sensors.items()}
    return [
        others.get(e.result) or read_calibration(e.result, study.base_frame, frames, strict)
        for e in study.entries
    ]


def _ordered_names(flat: list[dict[str, float]]) -> tuple[list[str], list[str]]:
    order = list(dict.fromkeys(k for f in flat for k in f))
    common = [k for k in order if all(k in f for f in flat)]
    return common, [k for k in order if k not in common]


def _tolerance_for(name: str, study: StudyDefinition) -> Tolerance | None:
    if name in study.tolerance:
        return study.tolerance[name]
    group, _, leaf = name.rpartition(".")
    for key, leaves in DEFAULT_KEYS.items():
        if group != "odometry" and leaf in leaves and key in study.tolerance:
            return study.tolerance[key]
    return None


def _check_tolerance_keys(study: StudyDefinition, names: Iterable[str]) -> None:
    unknown = sorted(set(study.tolerance) - set(names) - set(DEFAULT_KEYS))
    if unknown:
        raise GrrError(
            f"{study.path}: tolerance key(s) {', '.join(unknown)} match no parameter of the study; "
            f"parameters: {', '.join(sorted(names)[:12])}; default keys: {', '.join(DEFAULT_KEYS)}"
        )


def _truths(study: StudyDefinition, parts: set[str]) -> dict[str, dict[str, float]]:
    unknown = sorted(set(study.truth) - parts)
    if unknown:
        raise GrrError(
            f"{study.path}: truth given for unknown part(s) {', '.join(unknown)}; "
            f"parts of the study: {', '.join(sorted(parts))}"
        )
    out = {}
    for part, path in study.truth.items():
        if not path.is_file():
            raise GrrError(f"truth file {path} (part {part}) not found; fix the path in {study.path.name}")
        out[part] = flatten(read_calibration_yaml(path, study.base_frame, truth=True))
    return out


def _unwrap(values: np.ndarray, truths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angles (rad) moved by whole turns to within half a turn of the values' circular mean."""
    ref = math.atan2(float(np.mean(np.sin(values))), float(np.mean(np.cos(values))))
    return wrap_angle_rad(values, ref), wrap_angle_rad(truths, ref)


def _parameter(
    name: str, study: StudyDefinition, flat: list[dict[str, float]], truths: Mapping[str, Mapping[str, float]]
) -> ParameterInput:
    unit, factor = parameter_unit(name)
    values = np.array([f[name] for f in flat])
    truth_parts = [p for p in truths if name in truths[p]]
    truth_values = np.array([truths[p][name] for p in truth_parts])
    if unit == "deg":
        values, truth_values = _unwrap(values, truth_values)
    rows = tuple(
        Measurement(e.part, e.operator, e.trial, float(v * factor), str(e.result))
        for e, v in zip(study.entries, values, strict=True)
    )
    tol = _tolerance_for(name, study)
    return ParameterInput(
        name=name,
        unit=unit,
        rows=rows,
        tolerance=None if tol is None else tol.scaled(factor),
        truth_by_part={p: float(t * factor) for p, t in zip(truth_parts, truth_values, strict=True)},
    )


def assemble(study: StudyDefinition, kind: str) -> StudyInput:
    """Read every result and truth file of ``study`` and lay out its parameters."""
    results = _read_results(study)
    flat = [flatten(v) for v in results]
    common, dropped = _ordered_names(flat)
    if not common:
        raise GrrError(f"{study.path}: the results share no parameter; check sensor names and urdf_frames")
    _check_tolerance_keys(study, common + dropped)
    truths = _truths(study, {e.part for e in study.entries})
    notes = tuple(
        f"{name} is in {sum(name in f for f in flat)} of {len(flat)} results; left out" for name in dropped
    ) + tuple(f"{r.path} has status '{r.status}'" for r in results if r.status not in ("ok", "failed"))
    files = (study.path, *dict.fromkeys(e.result for e in study.entries), *study.truth.values())
    return StudyInput(
        path=study.path,
        kind=kind,
        parameters=tuple(_parameter(n, study, flat, truths) for n in common),
        files=files,
        notes=notes,
    )
