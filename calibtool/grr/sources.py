"""Readers of the calibration results a study compares, all to :class:`CalibrationValues`.

* calibtool ``result.json`` (docs/formats.md); ``status: failed`` is refused;
* manual calibrations in the ``calibration.yaml`` layout, and ``LOG.truth.yaml`` truth files (whose
  ``odometry.equivalent`` parameters are added where ``odometry.params`` lacks them);
* URDF files (:mod:`calibtool.grr.urdf`), mapped to sensor names through ``frames``.

Poses are re-expressed through a 4x4 transform so every source yields roll, pitch, yaw on the same
branch (``geometry.xyz_rpy_from_T``). Units stay those of the files: metres, radians, odometry
parameters as named.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from calibtool.errors import GrrError, one_line
from calibtool.geometry import T_from_xyz_rpy, xyz_rpy_from_T
from calibtool.grr.urdf import fixed_frames


@dataclass(frozen=True)
class SensorPose:
    """``T_base_sensor`` of one sensor as translation (3,) m and roll, pitch, yaw (3,) rad."""

    frame_id: str
    translation_m: tuple[float, float, float]
    rotation_rpy_rad: tuple[float, float, float]


@dataclass(frozen=True)
class CalibrationValues:
    """Sensor poses by sensor name and odometry parameters by name, read from ``path``."""

    path: Path
    kind: str
    sensors: dict[str, SensorPose]
    odometry: dict[str, float]
    status: str = "ok"


def _pose_from_T(frame_id: str, T: np.ndarray) -> SensorPose:
    t, rpy = xyz_rpy_from_T(T)
    return SensorPose(
        frame_id, (float(t[0]), float(t[1]), float(t[2])), (float(rpy[0]), float(rpy[1]), float(rpy[2]))
    )


def _vec3(value: Any, what: str, path: Path) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise GrrError(f"{path}: {what} must be a list of 3 numbers, found {value!r}") from err
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise GrrError(f"{path}: {what} must be a list of 3 finite numbers, found {value!r}")
    return arr


def _pose(entry: Any, name: str, base_frame: str, path: Path) -> SensorPose:
    if not isinstance(entry, Mapping):
        raise GrrError(f"{path}: sensors.{name} must be a mapping with translation_m and rotation_rpy_rad")
    parent = entry.get("parent_frame", base_frame)
    if parent != base_frame:
        raise GrrError(
            f"{path}: sensors.{name}.parent_frame is '{parent}', expected '{base_frame}'; "
            "express the pose in the base frame or set base_frame in the study file"
        )
    for key in ("translation_m", "rotation_rpy_rad"):
        if key not in entry:
            raise GrrError(f"{path}: sensors.{name} has no {key}; see docs/formats.md")
    t = _vec3(entry["translation_m"], f"sensors.{name}.translation_m", path)
    rpy = _vec3(entry["rotation_rpy_rad"], f"sensors.{name}.rotation_rpy_rad", path)
    return _pose_from_T(str(entry.get("frame_id", name)), T_from_xyz_rpy(t, rpy))


def _odometry(section: Any, path: Path, truth: bool) -> dict[str, float]:
    if section is None:
        return {}
    if not isinstance(section, Mapping):
        raise GrrError(f"{path}: odometry must be a mapping with model and params")
    params = dict(section.get("params") or {})
    equivalent = section.get("equivalent") if truth else None
    if isinstance(equivalent, Mapping):
        for k, v in (equivalent.get("params") or {}).items():
            params.setdefault(k, v)
    out = {}
    for k, v in params.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise GrrError(f"{path}: odometry parameter {k} must be a finite number, found {v!r}")
        out[str(k)] = float(v)
    return out


def _from_mapping(
    data: Any, path: Path, kind: str, base_frame: str, truth: bool = False
) -> CalibrationValues:
    if not isinstance(data, Mapping):
        raise GrrError(f"{path}: expected a mapping with sensors and odometry (docs/formats.md)")
    file_base = data.get("base_frame", base_frame)
    if file_base != base_frame:
        raise GrrError(
            f"{path}: base_frame is '{file_base}', expected '{base_frame}' (set base_frame in the study)"
        )
    sensors = data.get("sensors") or {}
    if not isinstance(sensors, Mapping):
        raise GrrError(f"{path}: sensors must be a mapping from sensor name to pose")
    poses = {str(n): _pose(e, str(n), base_frame, path) for n, e in sensors.items()}
    status = str(data.get("status", "ok"))
    return CalibrationValues(path, kind, poses, _odometry(data.get("odometry"), path, truth), status)


def read_result_json(path: Path, base_frame: str = "base_link") -> CalibrationValues:
    """A calibtool ``result.json``; refuses ``status: failed``."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise GrrError(one_line(f"{path} is not valid JSON: {err}; pass a calibtool result.json")) from err
    if isinstance(data, Mapping) and data.get("status") == "failed":
        raise GrrError(
            f"{path}: calibration status is 'failed'; rerun it or leave the trial out of the study"
        )
    return _from_mapping(data, path, "result_json", base_frame)


def read_calibration_yaml(
    path: Path, base_frame: str = "base_link", truth: bool = False
) -> CalibrationValues:
    """A ``calibration.yaml``-layout file (manual calibration) or, with ``truth``, a ``LOG.truth.yaml``."""
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as err:
        raise GrrError(one_line(f"{path} is not valid YAML: {err}")) from err
    return _from_mapping(data, path, "truth_yaml" if truth else "calibration_yaml", base_frame, truth)


def read_urdf(
    path: Path, frames: Mapping[str, str], base_frame: str = "base_link", strict: bool = True
) -> CalibrationValues:
    """Sensor poses from a URDF; ``frames`` maps sensor name -> link (empty: every fixed link).

    With ``strict`` a mapped link that is not joined to the base by fixed joints is an error;
    without, that sensor is simply absent from this result.
    """
    found = fixed_frames(path, base_frame)
    wanted = dict(frames) if frames else {link: link for link in found}
    missing = [f"'{link}' (sensor {sensor})" for sensor, link in wanted.items() if link not in found]
    if missing and strict:
        raise GrrError(
            f"URDF {path}: frame {', '.join(missing)} is not joined to '{base_frame}' by fixed joints; "
            f"fixed frames there: {', '.join(sorted(found)[:10]) or 'none'}; fix urdf_frames in the study"
        )
    poses = {sensor: _pose_from_T(link, found[link]) for sensor, link in wanted.items() if link in found}
    return CalibrationValues(path, "urdf", poses, {})


def is_urdf(path: Path) -> bool:
    """True for ``.urdf`` / ``.xml`` files or files whose text starts with ``<``."""
    if path.suffix.lower() in (".urdf", ".xml"):
        return True
    try:
        with path.open("rb") as fh:
            return fh.read(64).lstrip().startswith(b"<")
    except OSError:
        return False


def read_calibration(
    path: Path, base_frame: str, frames: Mapping[str, str], strict_frames: bool = True
) -> CalibrationValues:
    """Dispatch on the file kind: ``.json`` result, URDF, else ``calibration.yaml`` layout."""
    if not path.is_file():
        raise GrrError(f"result file {path} not found; fix the path in the study file (relative to it)")
    if path.name.endswith(".xacro"):
        raise GrrError(f"{path} is a xacro file; expand it first: xacro {path.name} > robot.urdf")
    try:
        if path.suffix.lower() == ".json":
            return read_result_json(path, base_frame)
        if is_urdf(path):
            return read_urdf(path, frames, base_frame, strict_frames)
        return read_calibration_yaml(path, base_frame)
    except UnicodeDecodeError as err:
        raise GrrError(f"{path} is not UTF-8 text; pass a result.json, calibration YAML or URDF") from err
    except OSError as err:
        raise GrrError(f"cannot read result file {path}: {err.strerror}") from err
